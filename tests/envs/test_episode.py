"""The one episode loop, its observation adapter and the one action check per step (lerobot_dough.envs.episode)."""

from __future__ import annotations

import numpy as np
import pytest

import lerobot_dough.sim.cell as sim_cell
from lerobot_dough.constants import ENV_GOAL, ENV_PIXELS, ENV_STATE, OBS_GOAL, OBS_IMAGE, OBS_STATE
from lerobot_dough.envs.dough_env import DoughEnv, scripted_rollout
from lerobot_dough.envs.episode import EnvWorld, Observation, ReferenceScript, Transition, run_episode
from lerobot_dough.envs.tasks import EVAL_TASKS


def _world(task: str = "place_r", **kwargs) -> tuple[DoughEnv, EnvWorld]:
    env = DoughEnv(task=task, action_mode="absolute", render_mode=None, fidelity="fast", **kwargs)
    return env, EnvWorld(env)


def test_the_adapter_shows_one_state_under_the_env_and_the_dataset_keys() -> None:
    env, world = _world()
    obs, _ = env.reset(seed=4)
    seen = Observation.from_env(obs, task="place_r")
    assert set(seen.env()) == {ENV_PIXELS, ENV_STATE, ENV_GOAL}
    for env_key, data_key in ((ENV_PIXELS, OBS_IMAGE), (ENV_STATE, OBS_STATE), (ENV_GOAL, OBS_GOAL)):
        assert seen.env()[env_key] is obs[env_key]  # the env's own arrays: lerobot-eval's numbers, not copies
        np.testing.assert_array_equal(seen.inputs()[data_key], obs[env_key])
    back = Observation.from_inputs(seen.inputs())
    assert back.image.dtype == np.uint8 and back.state.dtype == back.goal.dtype == np.float32
    assert back.task == "" and back.iou is None and back.simulator is None  # a player's view: nothing more
    start = world.reset(seed=4)
    assert start.task == "place_r" and start.step == 0 and 0.0 <= start.iou <= 1.0
    assert start.simulator is not None and start.simulator.config == env.cell.cfg
    np.testing.assert_array_equal(start.image, obs[ENV_PIXELS])  # same seed, same start image
    env.close()


def test_the_loop_plays_a_source_and_shows_every_transition() -> None:
    env, world = _world("place_r")
    start = world.reset(seed=0)
    seen: list[Transition] = []
    episode = run_episode(world, ReferenceScript(), start, max_steps=3, on_step=seen.append)
    script = EVAL_TASKS["place_r"].script
    assert episode.steps == len(seen) == 3 and len(episode.ious) == 4 and episode.interventions == [False] * 3
    assert episode.ious == [start.iou, *(t.after.observation.iou for t in seen)]
    for i, t in enumerate(seen):
        np.testing.assert_array_equal(t.decision.action, np.asarray(script[i], np.float32))
        assert t.after.observation.step == i + 1
        if i:  # each transition starts where the last one ended
            assert t.before is seen[i - 1].after.observation
    np.testing.assert_allclose(episode.last.state, seen[-1].after.executed, atol=1e-6)
    # scripted_rollout is this loop over the whole script, from the same seed.
    full = scripted_rollout("place_r", seed=0, fidelity="fast")
    np.testing.assert_array_equal(full[:4], episode.ious)
    env.close()


def test_the_loop_ends_at_the_envs_horizon_and_at_an_iou_target() -> None:
    env, world = _world("place_r", episode_length=2)
    episode = run_episode(world, ReferenceScript(), world.reset(seed=0), max_steps=10)
    assert episode.steps == 2  # the env truncated the episode
    env.close()
    env, world = _world("place_r")
    episode = run_episode(world, ReferenceScript(), world.reset(seed=0), max_steps=10, until_iou=0.0)
    assert episode.steps == 1  # every IoU reaches 0: the first state after an action ends it
    episode = run_episode(world, ReferenceScript(), world.reset(seed=0), max_steps=3, until_iou=1.0)
    assert episode.steps == 3  # never reached: the step limit ends it
    env.close()


def test_an_action_is_checked_once_per_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """DoughEnv, SimulatedCell and DoughSim pass the action on; DoughCell.step validates it, once."""
    from lerobot_dough.actions import action_to_dict
    from lerobot_dough.robots import DoughSim, DoughSimConfig

    calls: list[object] = []
    real = sim_cell.as_action

    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(sim_cell, "as_action", counted)
    env, world = _world()
    world.reset(seed=0)
    calls.clear()
    world.step(np.array([0.5, 0.6, 0.4, 1.0]))  # gamma 0.4: rounded by that one check
    assert len(calls) == 1
    env.close()
    robot = DoughSim(DoughSimConfig(fidelity="fast"))
    robot.connect()
    try:
        calls.clear()
        sent = robot.send_action(action_to_dict(np.array([0.5, 0.6, 0.0, 1.0])))
        assert len(calls) == 1 and sent["y.pos"] == pytest.approx(0.6)
        with pytest.raises(ValueError, match=r"gamma=1\.7 does not round"):
            robot.send_action({"x": 0.5, "y": 0.5, "gamma": 1.7, "d": 1.0})
    finally:
        robot.disconnect()


def test_the_loop_speaks_absolute_actions_only() -> None:
    env = DoughEnv(task="dent", action_mode="relative", render_mode=None, fidelity="fast")
    with pytest.raises(ValueError, match="absolute"):
        EnvWorld(env)
    env.close()
