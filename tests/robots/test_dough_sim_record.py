"""The simulated cell as a LeRobot robot, our dough-schema record command (``lerobot_dough.scripts.record``) and
LeRobot's stock lerobot-record."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.utils.errors import DeviceNotConnectedError

from lerobot_dough.constants import (
    ACTION,
    DISPLAY_IMAGE_HW,
    DONE,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    REWARD,
    TRUNCATED,
)
from lerobot_dough.reward import make_goal
from lerobot_dough.robots import DoughSim, DoughSimConfig
from lerobot_dough.scripts.record import RecordConfig, main, record
from lerobot_dough.sources.player import ScriptedPlayer

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> DoughSim:
    robot = DoughSim(
        DoughSimConfig(fidelity="fast", seed=3, calibration_dir=tmp_path_factory.mktemp("calib"))
    )
    robot.connect()
    return robot


def test_not_connected_errors(tmp_path: Path) -> None:
    robot = DoughSim(DoughSimConfig(fidelity="fast", calibration_dir=tmp_path))
    with pytest.raises(DeviceNotConnectedError):
        robot.get_observation()
    with pytest.raises(DeviceNotConnectedError):
        robot.send_action({"x": 0.5, "y": 0.5, "gamma": 0, "d": 1})


def test_observation_and_action_follow_the_features(sim: DoughSim) -> None:
    obs = sim.get_observation()
    assert set(obs) == set(sim.observation_features)
    assert obs["front"].shape == (*DISPLAY_IMAGE_HW, 3) and obs["front"].dtype == np.uint8
    assert list(sim.action_features) == [
        "x.pos",
        "y.pos",
        "gamma.pos",
        "d.pos",
    ]  # LeRobot's rollout keeps .pos
    sent = sim.send_action(
        {"x.pos": 0.5, "y.pos": 0.9, "gamma.pos": 1, "d.pos": 0.0}
    )  # below the table: clamped
    assert sim.last_report.clamped and sent["y.pos"] < 0.9 and set(sent) == set(sim.action_features)
    obs = sim.get_observation()
    assert [obs[k] for k in sim.action_features] == pytest.approx(
        [sent[k] for k in sim.action_features], abs=1e-5
    )
    # Dicts with the older plain keys (x, y, gamma, d) are still taken.
    again = sim.send_action({"x": 0.5, "y": 0.9, "gamma": 1, "d": 0.0})
    assert again == pytest.approx(sent, abs=1e-5)
    with pytest.raises(ValueError, match="NaN"):
        sim.send_action({"x": float("nan"), "y": 0.5, "gamma": 0, "d": 1})


def test_goal_and_iou_for_recorders(sim: DoughSim) -> None:
    sim.reset(seed=3)
    sim.set_goal(None)
    with pytest.raises(ValueError, match="no goal"):
        sim.iou()
    sim.set_goal(make_goal("block"))
    assert sim.goal is not None and sim.goal.shape == (128,)
    assert 0.2 < sim.iou() <= 1.0  # the default block overlaps the block goal
    assert sim.iou(make_goal("block", x_offset=0.25)) < sim.iou()


def test_record_command_writes_the_dough_schema(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    main(
        [
            "--robot.type=dough_sim",
            "--robot.fidelity=fast",
            f"--robot.calibration_dir={tmp_path / 'calib'}",
            "--source=scripted",
            "--repo_id=local/dough_sim_rec",
            f"--root={root}",
            "--num_episodes=2",
            "--max_steps=2",
            "--goals=[dent,block]",
        ]
    )
    ds = LeRobotDataset("local/dough_sim_rec", root=root)
    assert ds.num_episodes == 2
    card = (root / "README.md").read_text()  # the dataset card, written locally as a push would
    assert "This dataset was created using [LeRobot]" in card and "- episodes: 2, transitions:" in card
    for key in (OBS_IMAGE, OBS_STATE, OBS_GOAL, ACTION, REWARD, DONE):
        assert key in ds.features, key
    assert ds.features[OBS_STATE]["names"] == ["x", "y", "gamma", "d"]
    frames = [ds[i] for i in range(len(ds))]
    assert len(frames) <= 2 * (2 + 1)
    assert frames[-1][DONE].item() and not frames[0][DONE].item()
    assert all(0.0 <= f[REWARD].item() <= 1.0 for f in frames)
    # Two steps rarely reach the IoU target: an episode's end is a time limit unless it did (a true end).
    ends = [f for f in frames if f[DONE].item()]
    target = RecordConfig.iou_target  # the default the command above ran with
    assert [bool(f[TRUNCATED].item()) for f in ends] == [f[REWARD].item() < target for f in ends]
    assert frames[0][OBS_IMAGE].shape == (3, 128, 128)
    np.testing.assert_allclose(frames[0][OBS_GOAL].numpy().max() > 0, True)
    # Actions are absolute and what the robot executed; the next frame's state is that action.
    np.testing.assert_allclose(frames[0][ACTION].numpy(), frames[1][OBS_STATE].numpy(), atol=1e-5)
    # Resuming appends.
    record(
        RecordConfig(
            robot=DoughSimConfig(fidelity="fast", calibration_dir=tmp_path / "calib"),
            repo_id="local/dough_sim_rec",
            root=root,
            num_episodes=1,
            max_steps=1,
        )
    )
    assert LeRobotDataset("local/dough_sim_rec", root=root).num_episodes == 3
    assert "- episodes: 3, transitions:" in (root / "README.md").read_text()


def test_record_config_errors() -> None:  # configs only: no robot is built, nothing touches the disk
    with pytest.raises(ValueError, match="source"):
        RecordConfig(robot=DoughSimConfig(), source="magic")
    with pytest.raises(ValueError, match="teleop"):
        RecordConfig(robot=DoughSimConfig(), source="teleop")
    with pytest.raises(ValueError, match="goals"):
        RecordConfig(robot=DoughSimConfig(), goals=["heart"])


def test_scripted_source_plays_the_dataset_demonstrator(sim: DoughSim) -> None:
    """``--source=scripted`` is the dataset's scripted player, fed the robot's policy image, goal and state."""
    from lerobot_dough.dataset.demonstrator import PlayerProfile, ScriptedDemonstrator
    from lerobot_dough.reward import compute_reward
    from lerobot_dough.robots.episodes import RobotWorld
    from lerobot_dough.robots.features import policy_image, state_from_observation

    sim.reset(seed=1)
    goal = make_goal("dent")
    world = RobotWorld(sim, goal)
    source = ScriptedPlayer(np.random.default_rng(0), max_steps=20)
    rng = np.random.default_rng(0)
    expert = ScriptedDemonstrator(PlayerProfile.sample(rng, 20), rng)
    for episode in range(2):
        source.reset()
        expert.reset()
        seen = world.observe()
        for step in range(4):
            obs = sim.get_observation()
            image, state = policy_image(obs["front"]), state_from_observation(obs)
            iou = float(compute_reward(image, goal).iou)
            np.testing.assert_array_equal(seen.image, image)  # the world shows what the robot shows
            assert seen.iou == iou and np.array_equal(seen.state, state)
            if step:
                expert.wants_next_goal(iou)
            action = np.asarray(source.act(seen))
            expected = expert.next_action(image, goal, state).action
            assert action.shape == (4,), (episode, step)
            np.testing.assert_allclose(action, expected, atol=1e-6)
            assert np.all(action >= 0.0) and np.all(action[[0, 1, 3]] <= 1.0)
            seen = world.step(action).observation


def test_calibrate_command_parses_and_sim_needs_no_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from lerobot_dough.scripts.cli import main as cli

    cli(
        [
            "calibrate",
            "--robot.type=dough_sim",
            "--robot.fidelity=fast",
            f"--robot.calibration_dir={tmp_path}",
        ]
    )
    assert "nothing to calibrate" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli(["calibrate", "--robot.type=no_such_robot"])


@pytest.mark.slow
def test_stock_lerobot_record_runs_with_dough_sim(tmp_path: Path) -> None:
    """LeRobot's own record loop with our robot: it stores observation/action/task only (no reward, no goal)."""
    root = tmp_path / "stock"
    args = [
        "--robot.type=dough_sim",
        "--robot.fidelity=fast",
        "--teleop.type=scripted_test",
        "--dataset.repo_id=local/stock_dough",
        f"--dataset.root={root}",
        "--dataset.single_task=block",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=2",
        "--dataset.reset_time_s=0",
        "--dataset.fps=5",
        "--dataset.video=false",
        "--dataset.push_to_hub=false",
        "--dataset.no_stamp=true",
        "--play_sounds=false",
    ]
    env = {**os.environ, "PYTHONPATH": str(HERE)}
    proc = subprocess.run(
        [sys.executable, str(HERE / "stock_record_run.py"), *args],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["robot_type"] == "dough_sim"
    features = info["features"]
    assert features["action"]["names"] == ["x.pos", "y.pos", "gamma.pos", "d.pos"]
    assert features["observation.state"]["names"] == ["x.pos", "y.pos", "gamma.pos", "d.pos"]
    assert features["observation.images.front"]["shape"] == [*DISPLAY_IMAGE_HW, 3]
    assert REWARD not in features and OBS_GOAL not in features  # why lerobot-dough record exists
    ds = LeRobotDataset("local/stock_dough", root=root)
    assert ds.num_episodes == 1 and len(ds) >= 1


def test_teleop_and_policy_sources_drive_the_same_loop(sim: DoughSim, tmp_path: Path) -> None:
    """A LeRobot teleoperator and a LeRobot policy checkpoint (tiny IQL) as action sources."""
    import stock_record_run  # registers the scripted test teleoperator (--teleop.type=scripted_test)
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_dough.constants import SOURCE, SOURCE_CODES
    from lerobot_dough.dataset.recorder import DoughRecorder
    from lerobot_dough.policies.iql import IQLConfig
    from lerobot_dough.robots.episodes import record_episodes
    from lerobot_dough.sources.checkpoint import Checkpoint
    from lerobot_dough.sources.teleop import Teleoperator

    root = tmp_path / "ds"
    base = dict(
        robot=DoughSimConfig(fidelity="fast"), repo_id="local/src", root=root, num_episodes=1, max_steps=2
    )
    teleop_cfg = RecordConfig(**base, source="teleop", teleop=stock_record_run.ScriptedTestConfig())
    source = Teleoperator(teleop_cfg.teleop)
    with DoughRecorder.create("local/src", root, robot_type=sim.name) as rec:
        record_episodes(sim, source, teleop_cfg.plan(), rec)
    source.close()
    ds = LeRobotDataset("local/src", root=root)
    np.testing.assert_allclose(ds[0][ACTION].numpy(), stock_record_run.ACTIONS[0], atol=1e-6)
    assert ds[0][SOURCE].item() == SOURCE_CODES["human"]

    meta = LeRobotDatasetMetadata("local/src", root=root)
    cfg = IQLConfig(device="cpu", hidden_dims=(16, 16), encoder_channels=(4, 4, 4, 4), goal_hidden_dim=16)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ckpt = tmp_path / "pretrained_model"
    policy.save_pretrained(ckpt)
    pre.save_pretrained(ckpt)
    post.save_pretrained(ckpt)
    policy_cfg = RecordConfig(**base, source="policy", policy_path=ckpt)
    source = Checkpoint(ckpt)
    with DoughRecorder.create("local/src", root, robot_type=sim.name) as rec:
        record_episodes(sim, source, policy_cfg.plan(), rec)
    ds = LeRobotDataset("local/src", root=root)
    assert ds.num_episodes == 2
    last = ds[len(ds) - 1]
    assert last[SOURCE].item() == SOURCE_CODES["policy"] and last[DONE].item()


@pytest.mark.parametrize("task", ["place_r", "place_r@test_left"])
def test_robot_task_starts_the_cell_as_the_task_or_held_out_variant_starts(task: str, tmp_path: Path) -> None:
    from lerobot_dough.envs.dough_env import task_goal
    from lerobot_dough.envs.task_variants import get_task

    robot = DoughSim(DoughSimConfig(fidelity="fast", seed=0, task=task, calibration_dir=tmp_path))
    robot.connect()
    try:
        obs = robot.get_observation()
        spec = get_task(task)
        assert [obs[k] for k in robot.action_features] == pytest.approx(list(spec.gripper), abs=1e-5)
        np.testing.assert_allclose(robot.goal, task_goal(task))
        # the dough lies where the task's layout puts it (a variant's sideways shift included)
        columns = (
            np.flatnonzero(robot.cell.dough_mask_truth().any(axis=0)) / robot.cell.dough_mask_truth().shape[1]
        )
        (lo, _), (hi, _) = np.min(spec.layout.pieces[0].polygon, 0), np.max(spec.layout.pieces[0].polygon, 0)
        assert lo - 0.03 < columns.min() and columns.max() < hi + 0.03
    finally:
        robot.disconnect()
