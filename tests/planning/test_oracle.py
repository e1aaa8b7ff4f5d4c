"""The simulator oracle plans on copies of the cell's state and never moves the evaluated cell itself."""

from __future__ import annotations

import numpy as np

from lerobot_dough.envs.dough_env import DoughEnv
from lerobot_dough.envs.episode import EnvWorld
from lerobot_dough.planning import CEMConfig
from lerobot_dough.planning.oracle import SimulatorOracle

from .conftest import FIDELITY, random_mean, run_attempts


def _same_state(a, b) -> bool:
    return all(
        np.array_equal(getattr(a, k), getattr(b, k)) for k in ("x", "v", "C", "F", "pose", "gripper")
    ) and (a.rng_state == b.rng_state and a.unsettled == b.unsettled)


def test_the_oracle_touches_the_evaluated_cell_only_through_its_actions(monkeypatch) -> None:
    env = DoughEnv(task="cut", action_mode="absolute", render_mode=None, fidelity=FIDELITY)
    world = EnvWorld(env)
    obs = world.reset(seed=3)
    calls: list[str] = []
    for method in ("step", "restore", "reset", "render"):
        real = getattr(env.cell, method)

        def spy(*args, _name=method, _real=real, **kwargs):
            calls.append(_name)
            return _real(*args, **kwargs)

        monkeypatch.setattr(env.cell, method, spy)
    oracle = SimulatorOracle(config=CEMConfig(candidates=4, horizon=1, iterations=2, elites=2))
    oracle.reset()
    for _ in range(2):
        before = env.cell.snapshot()
        action = oracle.act(obs)
        assert calls == []  # planning ran on the oracle's own cell, from copies
        assert _same_state(before, env.cell.snapshot())
        # The copy is exact: the state the planner scored for its choice is the one the env reaches.
        predicted = oracle.last_outcome
        obs = world.step(action).observation
        assert calls == ["step", "render"]  # the env's own step and observation, nothing else
        calls.clear()
        np.testing.assert_array_equal(obs.image, predicted)


def test_the_oracle_beats_pi_random() -> None:
    oracle = SimulatorOracle(config=CEMConfig(candidates=6, horizon=1, iterations=2, elites=2))
    seeds = (11, 12)
    planned = run_attempts(oracle, "cut", seeds, steps=3)
    assert min(planned) > 0.0  # each attempt raises the IoU
    assert np.mean(planned) > random_mean("cut", seeds, steps=3)
