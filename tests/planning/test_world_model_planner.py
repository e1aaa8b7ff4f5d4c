"""The world-model planner: from a saved U_theta checkpoint, on the camera image, gripper state and goal only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_dough.augment.imaging import to_model
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig
from lerobot_dough.constants import GAMMA_INDEX
from lerobot_dough.envs.dough_env import DoughEnv
from lerobot_dough.envs.episode import Observation
from lerobot_dough.planning import outcome_score, planning_bounds
from lerobot_dough.planning.spec import make_planner
from lerobot_dough.planning.world_model_mpc import WorldModelPlanner
from lerobot_dough.utils.errors import DoughUserError

from .conftest import FIDELITY, TINY, random_mean, run_attempts, save_world_model


@pytest.fixture(scope="session")
def cut_models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny U_theta trained for a few seconds on simulated blade moves over the cut task's block."""
    rng = np.random.default_rng(0)
    env = DoughEnv(task="cut", action_mode="absolute", render_mode=None, fidelity=FIDELITY)
    images, actions, states, nexts = [], [], [], []
    for episode in range(6):
        obs, _ = env.reset(seed=episode)
        for _ in range(3):  # over the middle of the block, from above it down into it
            action = np.array(
                [rng.uniform(0.4, 0.6), rng.uniform(0.4, 0.75), 0, rng.uniform(0, 1)], np.float32
            )
            images.append(obs["pixels"])
            states.append(obs["agent_pos"])
            obs, *_ = env.step(action)
            actions.append(action)
            nexts.append(obs["pixels"])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same model whatever the worker's thread count
    try:
        torch.manual_seed(0)
        world = WorldModel(WorldModelConfig(**TINY))
        s, s2 = to_model(np.stack(images), 32), to_model(np.stack(nexts), 32)
        a, st = torch.as_tensor(np.stack(actions)), torch.as_tensor(np.stack(states))
        opt = torch.optim.Adam(world.parameters(), lr=3e-3)
        for _ in range(120):
            loss = world.loss(s, a, st, s2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    finally:
        torch.set_num_threads(threads)
    return save_world_model(world.eval(), tmp_path_factory.mktemp("cut_models"))


def test_the_planner_runs_from_a_saved_checkpoint_on_images_alone(tmp_path: Path) -> None:
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(**TINY))
    for p in world.parameters():  # give the zero-initialised conditioning a say: outcomes differ per action
        torch.nn.init.normal_(p, std=0.05)
    folder = save_world_model(world, tmp_path / "models")
    planner = make_planner("wm", f"wm_mpc:{folder}:budget=6x2x2")
    assert isinstance(planner, WorldModelPlanner)
    env = DoughEnv(task="dent", action_mode="absolute", render_mode=None, fidelity=FIDELITY)
    obs, _ = env.reset(seed=0)
    # Only what a camera, the arm's joint readings and the task give; no simulator anywhere near.
    observation = Observation.from_env({k: v.copy() for k, v in obs.items()}, task="dent")
    del env
    planner.reset()
    action = planner.act(observation)
    low, high = planning_bounds()
    assert action.shape == (4,) and np.all(action >= low) and np.all(action <= high)
    assert action[GAMMA_INDEX] in (-1.0, 0.0, 1.0)
    # The decision is U_theta's: the chosen plan's predicted outcome is the best-scored one.
    plan = planner._receding.plan
    assert plan is not None and plan.shape == (2, 4)
    np.testing.assert_array_equal(plan[0], action)
    predicted = planner.predict(observation.image, observation.state, plan[None])[0]
    np.testing.assert_array_equal(predicted, planner.last_outcome)
    assert outcome_score(predicted, observation.goal) == pytest.approx(planner.last_score)
    other = planner.predict(observation.image, observation.state, (plan + 0.2).clip(low, high)[None])
    assert not np.array_equal(other[0], predicted)  # another plan, another predicted outcome


def test_missing_checkpoint_is_named(tmp_path: Path) -> None:
    with pytest.raises(DoughUserError, match=r"no world_model\.safetensors"):
        make_planner("wm", f"wm_mpc:{tmp_path}")
    save_world_model(WorldModel(WorldModelConfig(**TINY)), tmp_path)
    with pytest.raises(DoughUserError, match=r"needs diffusion\.safetensors"):
        make_planner("wm", f"wm_mpc:{tmp_path}:reproject=outside_dough")


def test_the_world_model_planner_beats_pi_random(cut_models: Path) -> None:
    # The planner as shipped. A model this small gets most contacts wrong: followed blindly (min_gain=0), its
    # plans cut where U_theta wrongly expects a gain, and one attempt here loses 0.30 IoU. The hold rule is what
    # keeps the planner safe on a weak model; the study's report measures it on a real U_theta.
    seeds = (11, 12, 13, 14)
    planned = run_attempts(make_planner("wm", f"wm_mpc:{cut_models}:budget=6x1x2"), "cut", seeds, steps=3)
    assert np.mean(planned) > random_mean("cut", seeds, steps=3)
    assert min(planned) > -0.02  # and it never wrecks the block


def test_the_planner_runs_on_the_simulated_robot(tmp_path: Path) -> None:
    from lerobot_dough.experiment.robot_eval import RobotEvaluation
    from lerobot_dough.robots import DoughSim, DoughSimConfig

    torch.manual_seed(0)
    folder = save_world_model(WorldModel(WorldModelConfig(**TINY)), tmp_path / "models")
    planner = make_planner("wm", f"wm_mpc:{folder}:budget=4x1x1")
    robot = DoughSim(DoughSimConfig(fidelity=FIDELITY))
    robot.connect()
    try:
        result = RobotEvaluation(robot, tmp_path / "eval").run(planner, "dent", attempt=0, seed=0)
    finally:
        robot.disconnect()
    assert result.policy == "wm" and len(result.ious) == 11


def test_the_oracle_is_refused_on_a_robot(tmp_path: Path) -> None:
    from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate
    from lerobot_dough.robots import DoughSimConfig

    cfg = EvaluateConfig(policies=["oracle=oracle"], robot=DoughSimConfig(), output_dir=tmp_path)
    with pytest.raises(DoughUserError, match="without --robot"):
        evaluate(cfg)


def test_the_planner_proposes_in_the_games_correction_mode(tmp_path: Path) -> None:
    from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend
    from lerobot_dough.teleoperators.dough_game.play import PlayConfig, build_game

    torch.manual_seed(0)
    folder = save_world_model(WorldModel(WorldModelConfig(**TINY)), tmp_path / "models")
    cfg = PlayConfig(
        record=False,
        db_path=tmp_path / "game.sqlite",
        port=0,
        policy_path=Path(f"wm_mpc:{folder}:budget=4x1x1"),
    )
    game, _ = build_game(cfg, backend=SimCellBackend(seed=0))
    game.connect()
    try:
        game.start("Ann", "correction")
        low, high = planning_bounds()
        assert game.proposal is not None and np.all(game.proposal >= low) and np.all(game.proposal <= high)
    finally:
        game.backend.disconnect()
    with pytest.raises(DoughUserError, match="oracle"):
        build_game(
            PlayConfig(record=False, db_path=tmp_path / "g2.sqlite", port=0, policy_path=Path("oracle"))
        )
