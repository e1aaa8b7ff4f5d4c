"""``lerobot-dough import-arrays``: a dough LeRobot dataset from offline-RL arrays (docs/dataset.md, "Bring your own data")."""

from __future__ import annotations

from lerobot_dough.dataset.arrays import ImportArraysConfig, import_arrays
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(ImportArraysConfig, import_arrays, argv)


if __name__ == "__main__":
    main()
