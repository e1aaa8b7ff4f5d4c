"""``lerobot-dough train``: fast IQL training on a small offline dataset (docs/policy.md).

It takes lerobot-train's habits too (``--policy.type=iql``, its config files: ``training/train_args.py``).
"""

from __future__ import annotations

from lerobot_dough.training.fast_train import FastTrainConfig, train
from lerobot_dough.training.train_args import normalize_args
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(FastTrainConfig, train, argv, rewrite_args=normalize_args)


if __name__ == "__main__":
    main()
