"""The CEM optimiser on toy objectives, and the planner entries of ``lerobot-dough evaluate``."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.constants import GAMMA_INDEX, TABLE_ROW_FRACTION
from lerobot_dough.planning import CEM, CEMConfig, planning_bounds
from lerobot_dough.planning.spec import PlannerSpec, make_planner, parse_budget
from lerobot_dough.utils.errors import DoughUserError

#: The known best sequence of the toy objective: a different orientation at each step.
TARGET = np.array([[0.71, 0.33, -1.0, 0.2], [0.26, 0.58, 1.0, 0.9]])


def toy_score(sequences: np.ndarray) -> np.ndarray:
    """Peaked at TARGET: squared distance of x, y, d, and a unit penalty per wrong orientation."""
    cont = [i for i in range(4) if i != GAMMA_INDEX]
    dist = ((sequences[:, :, cont] - TARGET[:, cont]) ** 2).sum(axis=(1, 2))
    wrong = (sequences[:, :, GAMMA_INDEX] != TARGET[:, GAMMA_INDEX]).sum(axis=1)
    return -dist - 1.0 * wrong


def test_cem_finds_the_known_best_sequence() -> None:
    cem = CEM(CEMConfig(candidates=64, horizon=2, iterations=12, elites=8))
    start = np.tile([0.5, 0.5, 0.0, 0.5], (2, 1))  # mean far from the target, favouring gamma = 0
    result = cem.plan(toy_score, start, np.random.default_rng(0))
    np.testing.assert_array_equal(result.actions[:, GAMMA_INDEX], TARGET[:, GAMMA_INDEX])
    np.testing.assert_allclose(result.actions, TARGET, atol=0.03)
    assert result.score == pytest.approx(float(toy_score(result.actions[None])[0]))
    assert result.score >= result.scores.max()  # the best of all that were tried
    assert len(result.scores) == 64 * 12


def test_a_seeded_sequence_is_never_lost_and_samples_stay_in_bounds() -> None:
    cem = CEM(CEMConfig(candidates=4, horizon=2, iterations=3, elites=2))
    seen: list[np.ndarray] = []

    def score(seqs: np.ndarray) -> np.ndarray:
        seen.append(seqs.copy())
        return toy_score(seqs)

    result = cem.plan(score, np.tile([0.5, 0.5, 0.0, 0.5], (2, 1)), np.random.default_rng(1), seeds=[TARGET])
    np.testing.assert_array_equal(result.actions, TARGET)  # nothing beats the optimum, and it is kept
    np.testing.assert_array_equal(seen[0][0], TARGET)  # scored in the first iteration
    low, high = planning_bounds()
    assert high[1] == TABLE_ROW_FRACTION
    for seqs in seen:
        assert np.all(seqs >= low) and np.all(seqs <= high)
        assert set(np.unique(seqs[:, :, GAMMA_INDEX])) <= {-1.0, 0.0, 1.0}


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="elites"):
        CEMConfig(candidates=4, elites=5).validate()
    with pytest.raises(ValueError, match="candidates >= 2"):
        CEMConfig(candidates=1, elites=1).validate()
    with pytest.raises(ValueError, match="shape"):
        CEM(CEMConfig(horizon=2)).plan(toy_score, np.zeros((3, 4)), np.random.default_rng(0))


def test_planner_entries_parse() -> None:
    assert PlannerSpec.parse("oracle") == PlannerSpec("oracle")
    assert PlannerSpec.parse("oracle:budget=8x2x3").options == {"budget": "8x2x3"}
    spec = PlannerSpec.parse("wm_mpc:out/run:1/models:budget=16x1x2:reproject=outside_dough:k=5")
    assert spec.models_dir == "out/run:1/models"
    assert spec.options == {"budget": "16x1x2", "reproject": "outside_dough", "k": "5"}
    assert PlannerSpec.parse("oracle:min_gain=0.01").options == {"min_gain": "0.01"}
    budget = parse_budget("16x1x2", CEMConfig())
    assert (budget.candidates, budget.horizon, budget.iterations, budget.elites) == (16, 1, 2, 4)
    assert not PlannerSpec.is_planner("outputs/train/iql/pretrained_model")
    for bad, msg in [
        ("wm_mpc", "needs its models folder"),
        ("oracle:models", "only options"),
        ("oracle:k=3", "no option"),
    ]:
        with pytest.raises(DoughUserError, match=msg):
            PlannerSpec.parse(bad)
    with pytest.raises(DoughUserError, match="CANDIDATESxHORIZONxITERATIONS"):
        parse_budget("16x2", CEMConfig())
    with pytest.raises(DoughUserError, match="min_gain"):
        make_planner("oracle", "oracle:min_gain=-1")


def test_the_receding_horizon_holds_unless_the_plan_gains_min_gain(monkeypatch) -> None:
    import lerobot_dough.planning.receding as receding

    # Outcome "images" whose score is the last action's x (scaled): moving right gains up to 0.05 over holding.
    def outcomes(seqs: np.ndarray) -> np.ndarray:
        return np.broadcast_to(
            np.round(seqs[:, -1, 0] * 100)[:, None, None, None], (len(seqs), 2, 2, 3)
        ).copy()

    monkeypatch.setattr(receding, "outcome_scores", lambda images, goal: images[:, 0, 0, 0] / 1000.0)
    current = np.array([0.5, 0.4, 0.0, 1.0])
    goal = np.zeros(8, np.float32)
    config = CEMConfig(candidates=16, horizon=2, iterations=3, elites=4)
    moving = receding.RecedingHorizon(config, min_gain=0.01)
    action = moving.decide("dent", current, goal, outcomes, np.random.default_rng(0))
    assert moving.plan is not None and moving.plan.shape == (2, 4)
    np.testing.assert_array_equal(action, moving.plan[0].astype(np.float32))
    assert moving.plan[-1, 0] > 0.6 and moving.last_score > 0.06
    cautious = receding.RecedingHorizon(config, min_gain=0.2)
    action = cautious.decide("dent", current, goal, outcomes, np.random.default_rng(0))
    np.testing.assert_array_equal(action, current.astype(np.float32))  # no plan gains 0.2: hold still
    assert cautious.last_score == pytest.approx(0.05)
    # The last decision of an episode plans a single step.
    late = receding.RecedingHorizon(config)
    late.steps = 9
    late.decide("dent", current, goal, outcomes, np.random.default_rng(0))
    assert late.plan is not None and late.plan.shape == (1, 4)
