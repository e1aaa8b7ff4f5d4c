"""``lerobot-dough convert-world-model``: rewrite an older models folder's pickled checkpoints as safetensors + JSON.

``world_model.pt`` / ``diffusion.pt`` (written by older versions of ``train-world-model``) get their
``.safetensors`` + ``.json`` pair next to them (``augment/checkpoints.py``); the ``.pt`` files are left in place.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from lerobot_dough.augment.checkpoints import CONFIG_SUFFIX, convert_checkpoints
from lerobot_dough.utils.cli import run_command
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)


@dataclass
class ConvertWorldModelConfig:
    #: A train-world-model output folder holding world_model.pt and/or diffusion.pt.
    models_dir: str = ""


def convert_world_model(cfg: ConvertWorldModelConfig) -> None:
    if not cfg.models_dir:
        raise DoughUserError("--models_dir is required: the folder with world_model.pt / diffusion.pt.")
    written = convert_checkpoints(cfg.models_dir)
    if not written:
        raise DoughUserError(f"no world_model.pt or diffusion.pt in {cfg.models_dir}: nothing to convert.")
    for path in written:
        logger.info("wrote %s and %s", path, path.with_suffix(CONFIG_SUFFIX))


def main(argv: list[str] | None = None) -> None:
    run_command(ConvertWorldModelConfig, convert_world_model, argv)


if __name__ == "__main__":
    main()
