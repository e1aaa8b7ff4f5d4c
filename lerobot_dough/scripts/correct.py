"""``lerobot-dough correct``: one correction round (simulated or played in the game) joined to D_src as a new
dataset (docs/rounds.md)."""

from __future__ import annotations

from lerobot_dough.experiment.rounds import CorrectConfig, run_round
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(CorrectConfig, run_round, argv)


if __name__ == "__main__":
    main()
