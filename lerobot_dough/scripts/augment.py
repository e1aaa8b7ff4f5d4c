"""``lerobot-dough augment``: turn a dough dataset into an augmented one with f_crop or f_model (docs/augment.md)."""

from __future__ import annotations

from lerobot_dough.augment.generate import AugmentConfig, augment
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(AugmentConfig, augment, argv)


if __name__ == "__main__":
    main()
