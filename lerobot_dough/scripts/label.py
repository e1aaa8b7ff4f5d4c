"""``lerobot-dough label``: a dough dataset (goal, reward, done, policy image) from any LeRobot dataset of the
cell, e.g. one ``lerobot-record`` wrote (docs/dataset.md, "Data from LeRobot's own tools")."""

from __future__ import annotations

from lerobot_dough.dataset.labelling import LabelConfig, label
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(LabelConfig, label, argv)


if __name__ == "__main__":
    main()
