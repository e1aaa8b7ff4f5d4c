"""The action rule (``as_action``), relative <-> absolute actions and rewards (hypothesis), the processor steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from lerobot.lerobot_types import TransitionKey
from lerobot.processor import ProcessorStepRegistry
from lerobot.processor.converters import create_transition

from lerobot_dough.actions import (
    RANGE_TOLERANCE,
    InvalidActionError,
    action_to_dict,
    as_action,
    to_absolute_action,
    to_relative_action,
)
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
    assert pre.get_config() == {"enabled": True, "image_size": None}
    assert post.get_config() == {"enabled": True}  # the pair's one rule: the state is added back


@pytest.mark.parametrize(
    ("value", "kwargs", "message"),
    [
        ([0.5, 0.5, 0.0], {}, r"action: expected 4 values <x, y, gamma, d>, got shape \(3,\)"),
        (np.zeros((2, 4)), {}, r"expected 4 values .* got shape \(2, 4\)"),
        ([0.5, "left", 0.0, 0.5], {}, r"action: values must be numbers"),
        ({"x": 0.5, "y": "top", "gamma": 0, "d": 0.5}, {}, r"values must be numbers"),
        ([0.5, 0.5, 0.0, float("nan")], {}, r"\['d'\] NaN or infinite"),
        ([float("inf"), 0.5, 0.0, 0.5], {}, r"\['x'\] NaN or infinite"),
        ([0.5, 0.5, 1.6, 0.5], {}, r"gamma=1\.6 does not round to one of \[-1, 0, 1\]"),
        ([0.5, 0.5, -2.0, 0.5], {}, r"gamma=-2\.0 does not round"),
        ({"x": 0.5, "y": 0.5, "gamma": 0}, {}, r"missing key\(s\) \['d'\], unknown key\(s\) \[\]"),
        (
            {"x": 0.5, "y": 0.5, "gamma": 0, "d": 0.5, "z": 1.0},
            {},
            r"missing key\(s\) \[\], unknown key\(s\) \['z'\]",
        ),
        ([1.0 + 1e-5, 0.5, 0.0, 0.5], {"in_range": True}, r"outside the absolute range"),
        ([0.5, -1e-5, 0.0, 0.5], {"in_range": True}, r"outside the absolute range"),
        ([0.5, 0.5, 0.0, 2.0], {"in_range": True, "name": "observation.state"}, r"^observation\.state: "),
    ],
)
def test_as_action_names_each_problem(value: object, kwargs: dict, message: str) -> None:
    with pytest.raises(InvalidActionError, match=message):
        as_action(value, **kwargs)


def test_as_action_error_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="gamma"):
        as_action([0.5, 0.5, 7.0, 0.5])


@pytest.mark.parametrize(
    ("raw", "rounded"), [(0.9999, 1.0), (-0.6, -1.0), (0.4, 0.0), (-0.49, 0.0), (1.4, 1.0)]
)
def test_as_action_rounds_gamma(raw: float, rounded: float) -> None:
    out = as_action(np.array([0.2, 0.3, raw, 0.4], dtype=np.float32))
    assert out.dtype == np.float64 and out.shape == (4,)
    assert out[2] == rounded
    np.testing.assert_allclose(out[[0, 1, 3]], [0.2, 0.3, 0.4], rtol=1e-7)  # float32 inputs


def test_as_action_range_is_checked_only_on_request_and_clipped_within_tolerance() -> None:
    outside = [1.5, -0.5, 0.0, 2.0]
    np.testing.assert_array_equal(as_action(outside), outside)  # the cell or robot clamps and reports
    slack = RANGE_TOLERANCE / 2
    clipped = as_action([1.0 + slack, -slack, 1.0, -slack], in_range=True)
    np.testing.assert_array_equal(clipped, [1.0, 0.0, 1.0, 0.0])
    inside = [0.25, 0.75, -1.0, 0.5]
    np.testing.assert_array_equal(as_action(inside, in_range=True), inside)


def test_as_action_reads_mappings_in_vector_order_and_does_not_alias_its_input() -> None:
    action = {"d": 0.4, "gamma": 1, "y": 0.3, "x": 0.2}
    np.testing.assert_array_equal(as_action(action), [0.2, 0.3, 1.0, 0.4])
    assert action_to_dict(as_action(action)) == {"x": 0.2, "y": 0.3, "gamma": 1.0, "d": 0.4}
    source = np.array([0.2, 0.3, 0.9, 0.4])
    as_action(source)
    assert source[2] == 0.9  # rounding happens on a copy
