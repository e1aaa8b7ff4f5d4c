"""Relative <-> absolute actions and rewards: the inverse (hypothesis), the LeRobot processor steps."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from lerobot.lerobot_types import TransitionKey
from lerobot.processor import ProcessorStepRegistry
from lerobot.processor.converters import create_transition

from lerobot_dough.actions import absolute_reward, relative_reward, to_absolute_action, to_relative_action
from lerobot_dough.constants import OBS_IOU, OBS_STATE
from lerobot_dough.policies.iql.processor_iql import (
    AbsoluteActionProcessorStep,
    RelativeActionProcessorStep,
    RelativeRewardProcessorStep,
)

unit = st.floats(0.0, 1.0, width=32)
gamma = st.sampled_from([-1.0, 0.0, 1.0])
vec = st.tuples(unit, unit, gamma, unit).map(lambda t: np.array(t, dtype=np.float32))
batch = st.integers(1, 6).flatmap(
    lambda n: st.tuples(st.lists(vec, min_size=n, max_size=n), st.lists(vec, min_size=n, max_size=n))
)
# Sub-pixel grid values (multiples of 2^-16): a - s is exact in float32, so the round trip is bit-exact.
grid = st.integers(0, 2**16).map(lambda k: k / 2**16)
grid_vec = st.tuples(grid, grid, gamma, grid).map(lambda t: np.array(t, dtype=np.float32))


@settings(max_examples=60, deadline=None)
@given(batch)
def test_inverse_numpy_and_torch(pair: tuple[list[np.ndarray], list[np.ndarray]]) -> None:
    a, s = np.stack(pair[0]), np.stack(pair[1])
    rel = to_relative_action(a, s)
    assert rel.dtype == np.float32
    assert set(np.unique(rel[:, 2])) <= {-1.0, 0.0, 1.0}
    assert np.all(np.abs(rel) <= 1.0)
    back = to_absolute_action(rel, s)
    np.testing.assert_array_equal(back[:, 2], a[:, 2])  # orientation: exact
    np.testing.assert_allclose(back, a, rtol=0, atol=float(np.finfo(np.float32).eps))  # within one ulp of 1
    # torch agrees with numpy, and the inverse works the other way round too.
    rel_t = to_relative_action(torch.from_numpy(a), torch.from_numpy(s))
    np.testing.assert_array_equal(rel_t.numpy(), rel)
    np.testing.assert_array_equal(to_relative_action(to_absolute_action(rel, s), s)[:, 2], rel[:, 2])


@settings(max_examples=60, deadline=None)
@given(grid_vec, grid_vec)
def test_bit_exact_on_subpixel_grid(a: np.ndarray, s: np.ndarray) -> None:
    np.testing.assert_array_equal(to_absolute_action(to_relative_action(a, s), s), a)


def test_cyclic_gamma_table() -> None:
    s = np.array([[0, 0, g, 0] for g in (-1, 0, 1) for _ in range(3)], dtype=np.float32)
    a = np.array([[0, 0, g, 0] for _ in range(3) for g in (-1, 0, 1)], dtype=np.float32)
    rel = to_relative_action(a, s)[:, 2]
    # state -1 -> targets -1, 0, 1 are steps 0, +1, -1 (1 is one step "down" from -1 in Z_3) and so on.
    np.testing.assert_array_equal(rel, [0, 1, -1, -1, 0, 1, 1, -1, 0])


def test_continuous_policy_gamma_is_rounded_and_time_axis_state() -> None:
    s = torch.tensor([[[0.5, 0.5, 1.0, 0.2], [0.9, 0.9, -1.0, 0.9]]])  # (B, 2, 4): s_t and s_{t+1}
    rel = torch.tensor([[0.1, -0.2, 0.8, 0.3]])
    out = to_absolute_action(rel, s)
    torch.testing.assert_close(out, torch.tensor([[0.6, 0.3, -1.0, 0.5]]))


def test_relative_reward_inverse_and_terminal_zero() -> None:
    reward = np.array([0.3, 0.5, 0.5], dtype=np.float32)
    iou = np.array([0.1, 0.3, 0.5], dtype=np.float32)
    rel = relative_reward(reward, iou)
    np.testing.assert_allclose(rel, [0.2, 0.2, 0.0], atol=1e-7)
    np.testing.assert_allclose(absolute_reward(rel, iou), reward, atol=1e-7)
    rel_t = relative_reward(torch.from_numpy(reward), torch.from_numpy(np.stack([iou, reward], -1)))
    np.testing.assert_allclose(rel_t.numpy(), rel, atol=1e-7)


def test_processor_steps_round_trip_and_registry() -> None:
    assert ProcessorStepRegistry.get("dough_relative_action") is RelativeActionProcessorStep
    pre = RelativeActionProcessorStep()
    post = AbsoluteActionProcessorStep(relative_step=pre)
    reward_step = RelativeRewardProcessorStep()
    state = torch.tensor([[0.2, 0.8, -1.0, 0.0], [0.5, 0.5, 0.0, 1.0]])
    action = torch.tensor([[0.4, 0.6, 1.0, 1.0], [0.5, 0.1, -1.0, 0.25]])
    obs = {OBS_STATE: state, OBS_IOU: torch.tensor([0.1, 0.4])}
    tr = create_transition(observation=obs, action=action, reward=torch.tensor([0.3, 0.35]))
    tr = reward_step(pre(tr))
    torch.testing.assert_close(
        tr[TransitionKey.ACTION], torch.tensor([[0.2, -0.2, -1.0, 1.0], [0.0, -0.4, -1.0, -0.75]])
    )
    torch.testing.assert_close(tr[TransitionKey.REWARD], torch.tensor([0.2, -0.05]))
    out = post(create_transition(action=tr[TransitionKey.ACTION]))
    torch.testing.assert_close(out[TransitionKey.ACTION], action)
    assert pre.get_config() == {"enabled": True}
