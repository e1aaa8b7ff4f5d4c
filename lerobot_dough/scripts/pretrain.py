"""``lerobot-dough pretrain``: contrastive pre-training of the IQL encoder (docs/policy.md)."""

from __future__ import annotations

from lerobot_dough.training.pretrain import PretrainConfig, pretrain
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(PretrainConfig, pretrain, argv)


if __name__ == "__main__":
    main()
