"""``lerobot-dough collect``: record scripted demonstrations in the simulated cell (docs/dataset.md)."""

from __future__ import annotations

from lerobot_dough.dataset.collect import CollectConfig, collect
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(CollectConfig, collect, argv)


if __name__ == "__main__":
    main()
