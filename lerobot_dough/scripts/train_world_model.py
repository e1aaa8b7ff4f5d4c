"""``lerobot-dough train-world-model``: train the dynamics U-Net U_theta and the re-projection diffusion model U_psi (docs/augment.md)."""

from __future__ import annotations

from lerobot_dough.augment.train_models import TrainWorldModelConfig, train_world_models
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(TrainWorldModelConfig, train_world_models, argv)


if __name__ == "__main__":
    main()
