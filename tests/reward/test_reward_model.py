"""``dough_iou`` in LeRobot's reward-model registry: ``compute_reward`` is the dough IoU reward."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import lerobot_dough.reward.reward_model  # noqa: F401  (registers dough_iou)
from lerobot_dough.constants import OBS_GOAL, OBS_IMAGE, POLICY_IMAGE_SIZE, TABLE_ROW_FRACTION
from lerobot_dough.reward import compute_reward, make_goal


def _frames(n: int, h: int, w: int) -> np.ndarray:
    """Blue curtain, a green block standing on the table row at a different x in each frame."""
    table = int(TABLE_ROW_FRACTION * h)
    frames = np.zeros((n, h, w, 3), dtype=np.uint8)
    frames[..., 2] = 160
    for i in range(n):
        x0 = int((0.15 + 0.2 * i) * w)
        frames[i, table - h // 6 : table, x0 : x0 + w // 4] = (40, 200, 60)
    return frames


def test_lerobots_factory_makes_it_and_it_computes_the_iou() -> None:
    from lerobot.rewards import get_reward_model_class, make_reward_model, make_reward_model_config

    from lerobot_dough.reward.reward_model import DoughIoURewardModel

    assert get_reward_model_class("dough_iou") is DoughIoURewardModel
    frames = _frames(3, 48, 64)
    goals = np.stack([make_goal("block"), make_goal("dent"), make_goal("block", x_offset=0.2)])
    expected = [compute_reward(f, g).iou for f, g in zip(frames, goals, strict=True)]
    assert len(set(expected)) == 3 and max(expected) > 0.2  # distinct, real overlaps

    model = make_reward_model(make_reward_model_config("dough_iou", device="cpu"))
    as_lerobot_gives_them = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    rewards = model.compute_reward({OBS_IMAGE: as_lerobot_gives_them, OBS_GOAL: torch.from_numpy(goals)})
    assert rewards.shape == (3,) and rewards.dtype == torch.float32
    np.testing.assert_allclose(rewards.numpy(), expected, atol=1e-6)

    # One goal for a batch without a goal column, any camera key and size (the stock recorder's).
    key = "observation.images.front"
    one = make_reward_model(make_reward_model_config("dough_iou", device="cpu", image_key=key, goal="dent"))
    display = _frames(2, 480, 640)
    np.testing.assert_allclose(
        one.compute_reward({key: torch.from_numpy(display)}).numpy(),
        [compute_reward(f, make_goal("dent")).iou for f in display],
        atol=1e-6,
    )
    assert one.compute_reward(
        {key: torch.from_numpy(_frames(1, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE))}
    ).shape == (1,)


def test_a_batch_without_goal_or_image_is_named() -> None:
    from lerobot.rewards import make_reward_model, make_reward_model_config

    model = make_reward_model(make_reward_model_config("dough_iou", device="cpu"))
    with pytest.raises(KeyError, match=r"no 'observation\.goal' column"):
        model.compute_reward({OBS_IMAGE: torch.zeros(1, 3, 8, 8)})
    with pytest.raises(KeyError, match=r"no image 'observation\.image'"):
        model.compute_reward({OBS_GOAL: torch.zeros(1, 128)})
    from lerobot_dough.reward.reward_model import DoughIoUConfig

    with pytest.raises(ValueError, match="goal='heart': choose one of block"):
        DoughIoUConfig(goal="heart")
