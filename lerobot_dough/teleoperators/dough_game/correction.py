"""Correction mode (thesis 8.1, DAgger-style): a trained policy proposes each next action.

A proposer maps the current policy inputs (dough dataset keys: policy-size image, absolute state, goal) to an
absolute action <x, y, gamma, d>. Any callable works (tests, scripted experts); :class:`PolicyProposer` wraps a
LeRobot policy checkpoint with its saved pre/post-processors, exactly as ``lerobot-eval`` runs it.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    ACTION_DIM,
    OBS_IMAGE,
    OBS_STATE,
)

logger = logging.getLogger(__name__)


class PolicyProposer:
    """A LeRobot ``PreTrainedPolicy`` checkpoint (folder with config.json, weights, processor configs)."""

    def __init__(self, path: str | Path, device: str = "cpu"):
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        from lerobot.utils.import_utils import register_third_party_plugins

        register_third_party_plugins()  # so that e.g. "iql" is a known policy type
        path = Path(path)
        if not (path / "config.json").is_file():
            raise FileNotFoundError(f"{path} is not a policy checkpoint (no config.json)")
        self._torch = torch
        cfg = PreTrainedConfig.from_pretrained(path)
        cfg.device = device
        self.policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
        self.policy.eval()
        self.preprocessor, self.postprocessor = make_pre_post_processors(cfg, pretrained_path=str(path))
        self.device = device
        # The IQL post-processor hands out relative actions unless trained with output_to="absolute".
        self.relative = getattr(cfg, "output_to", "absolute") == "relative"
        logger.info("correction mode: %s policy from %s", cfg.type, path)

    def __call__(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        torch = self._torch
        batch = {}
        for key, value in inputs.items():
            t = torch.from_numpy(np.ascontiguousarray(value))
            if key == OBS_IMAGE:  # HWC uint8 -> 1 x C x H x W float in [0, 1], as LeRobot feeds images
                t = t.permute(2, 0, 1).float().div(255.0)
            batch[key] = t.float().unsqueeze(0).to(self.device)
        self.policy.reset()  # one decision per state: no action queue across player corrections
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        out = np.asarray(action.detach().cpu().numpy(), dtype=np.float32).reshape(-1)
        if out.shape != (ACTION_DIM,):
            raise ValueError(
                f"the policy returned {out.shape} values; correction mode needs <x, y, gamma, d>"
            )
        return relative_to_absolute(out, inputs[OBS_STATE]) if self.relative else out


def relative_to_absolute(relative: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The relative action of docs/design.md made absolute (the dataset package's one mapping), kept in range."""
    from lerobot_dough.actions import to_absolute_action

    rel = np.asarray(relative, dtype=np.float32).reshape(ACTION_DIM)
    st = np.asarray(state, dtype=np.float32).reshape(ACTION_DIM)
    return np.clip(to_absolute_action(rel, st), ABS_ACTION_LOW, ABS_ACTION_HIGH).astype(np.float32)
