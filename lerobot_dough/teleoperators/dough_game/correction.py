"""Correction mode (thesis 8.1, DAgger-style): a trained policy proposes each next action.

A proposer maps the current policy inputs (dough dataset keys: policy-size image, absolute state, goal) to an
absolute action <x, y, gamma, d>; the game clamps it to the workspace before showing it. Any callable works
(tests, scripted experts, ``lerobot_dough.planning.proposer``); :class:`PolicyProposer` runs a LeRobot policy
checkpoint through ``lerobot_dough.policies.runner.PolicyRunner``, which loads it and makes its output absolute.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_dough.policies.runner import PolicyRunner


class PolicyProposer:
    """A LeRobot ``PreTrainedPolicy`` checkpoint (folder with config.json, weights, processor configs)."""

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        self.runner = PolicyRunner.from_checkpoint(path, device=device)

    def __call__(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        # One decision per state: the player may have corrected the last proposal, so no action queue carries on.
        self.runner.reset()
        return self.runner.act(inputs)
