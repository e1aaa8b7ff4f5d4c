"""``lerobot-dough play``: start the gamified web UI and record its episodes (docs/game.md)."""

from __future__ import annotations

from lerobot_dough.teleoperators.dough_game.play import PlayConfig, play
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(PlayConfig, play, argv)


if __name__ == "__main__":
    main()
