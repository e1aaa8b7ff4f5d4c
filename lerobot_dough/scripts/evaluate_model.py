"""``lerobot-dough evaluate-model``: thesis Table 6.1: IoU of predicted against true test trajectories (docs/augment.md)."""

from __future__ import annotations

from lerobot_dough.augment.evaluate_model import EvaluateModelConfig, evaluate_model
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(EvaluateModelConfig, evaluate_model, argv)


if __name__ == "__main__":
    main()
