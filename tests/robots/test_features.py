"""The dough robots' feature keys: LeRobot's ``.pos`` suffix, and the plain names of older recordings still read."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.actions import InvalidActionError
from lerobot_dough.robots.features import (
    ACTION_KEYS,
    STATE_KEYS,
    dough_action_features,
    dough_observation_features,
    robot_action_dict,
    state_from_observation,
    vector_from_robot_dict,
)


def test_keys_carry_the_position_suffix_lerobot_rollout_keeps() -> None:
    assert ACTION_KEYS == STATE_KEYS == ("x.pos", "y.pos", "gamma.pos", "d.pos")
    assert list(dough_action_features()) == list(ACTION_KEYS)
    features = dough_observation_features()
    assert all(k.endswith(".pos") for k, v in features.items() if v is float) and features["front"] == (
        480,
        640,
        3,
    )


def test_both_key_sets_give_the_same_vector() -> None:
    vector = np.array([0.2, 0.3, 1.0, 0.4])
    new = robot_action_dict(vector)
    old = {"x": 0.2, "y": 0.3, "gamma": 1.0, "d": 0.4}
    assert new == {"x.pos": 0.2, "y.pos": 0.3, "gamma.pos": 1.0, "d.pos": 0.4}
    np.testing.assert_array_equal(vector_from_robot_dict(new), vector)
    np.testing.assert_array_equal(vector_from_robot_dict(old), vector)
    np.testing.assert_array_equal(state_from_observation({**new, "front": None}), vector.astype(np.float32))
    np.testing.assert_array_equal(state_from_observation({**old, "front": None}), vector.astype(np.float32))


def test_bad_dicts_name_the_problem() -> None:
    with pytest.raises(
        InvalidActionError, match=r"missing key\(s\) \['gamma', 'd'\], unknown key\(s\) \['y.pos'\]"
    ):
        vector_from_robot_dict({"x": 0.5, "y": 0.5, "y.pos": 0.5})
    with pytest.raises(InvalidActionError, match=r"missing key\(s\) \['d.pos'\], unknown key\(s\) \[\]"):
        vector_from_robot_dict({"x.pos": 0.5, "y.pos": 0.5, "gamma.pos": 0})
    with pytest.raises(InvalidActionError, match=r"\['d'\] NaN"):
        vector_from_robot_dict({"x.pos": 0.5, "y.pos": 0.5, "gamma.pos": 0, "d.pos": float("nan")})
    with pytest.raises(KeyError, match="lacks state key"):
        state_from_observation({"x.pos": 0.5})
