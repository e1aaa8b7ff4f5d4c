"""Normalisation statistics of small datasets must not turn unseen values into ~1e8 (and NaN actions)."""

from __future__ import annotations

import torch

from lerobot_dough.constants import OBS_GOAL, OBS_STATE
from lerobot_dough.policies.iql.processor_iql import STATE_STD_FLOOR, safe_stats


def test_constant_features_get_a_std_floor_and_the_goal_stays_in_image_units() -> None:
    stats = {
        OBS_STATE: {"mean": torch.tensor([0.5, 0.5, 0.0, 1.0]), "std": torch.tensor([0.2, 0.1, 0.0, 0.0])},
        OBS_GOAL: {"mean": torch.full((8,), 0.1), "std": torch.zeros(8)},
    }
    safe = safe_stats(stats)
    assert torch.all(safe[OBS_STATE]["std"] >= STATE_STD_FLOOR)  # the gripper state: 5 % of its range
    assert torch.equal(safe[OBS_STATE]["std"][:2], stats[OBS_STATE]["std"][:2])
    # gamma = 1 where the data only ever had 0: a bounded input, not 1e8.
    z = (torch.tensor([0.5, 0.5, 1.0, 1.0]) - safe[OBS_STATE]["mean"]) / safe[OBS_STATE]["std"]
    assert z.abs().max() <= 1.0 / STATE_STD_FLOOR
    assert torch.equal(safe[OBS_GOAL]["mean"], torch.zeros(8))
    assert torch.equal(safe[OBS_GOAL]["std"], torch.ones(8))
    assert safe_stats(None) is None
