"""``lerobot-dough compare``: paired differences of two evaluation folders on the same seeds and start states
(docs/experiment.md)."""

from __future__ import annotations

from lerobot_dough.experiment.paired import CompareConfig, compare
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(CompareConfig, compare, argv)


if __name__ == "__main__":
    main()
