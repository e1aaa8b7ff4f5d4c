"""What lerobot-eval gets from the dough env: the goal line on rendered frames only, and the dough metrics
(IoU of s_0, last and best state) recorded by the vector env DoughEnvConfig builds."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest

import lerobot_dough.envs  # noqa: F401  (registers the gym ids)
from lerobot_dough.constants import DISPLAY_IMAGE_HW, FREE_MODE_TASK, GOAL_LINE_COLORS
from lerobot_dough.envs.configuration_dough import DoughEnvConfig
from lerobot_dough.envs.dough_env import DoughEnv
from lerobot_dough.envs.eval_metrics import METRICS_FILE, EpisodeMetricsRecorder, MetricsOutput
from lerobot_dough.reward.goals import draw_goal_line, goal_polyline, make_goal


def _pair(task: str, seed: int = 0) -> tuple[DoughEnv, DoughEnv]:
    """The same start state with and without the goal line."""
    envs = (
        DoughEnv(task=task, fidelity="fast", episode_length=2),
        DoughEnv(task=task, fidelity="fast", episode_length=2, goal_outline=False),
    )
    for env in envs:
        env.reset(seed=seed)
    return envs


def _line_pixels(with_line: np.ndarray, bare: np.ndarray) -> np.ndarray:
    return np.any(with_line != bare, axis=2)


def test_rendered_frames_show_the_goal_line_but_observations_do_not() -> None:
    lined, bare = _pair("cut")
    frame, plain = lined.render(), bare.render()
    assert frame.shape == (*DISPLAY_IMAGE_HW, 3)
    changed = _line_pixels(frame, plain)
    # Both colours of the game's dashed line are there, and only next to the goal's polyline.
    for color in GOAL_LINE_COLORS:
        assert np.all(frame == color, axis=2).sum() > 200, color
    pts = np.round(goal_polyline(lined.goal, *DISPLAY_IMAGE_HW)).astype(np.int32).reshape(-1, 1, 2)
    near = cv2.polylines(np.zeros(DISPLAY_IMAGE_HW, np.uint8), [pts], isClosed=False, color=1, thickness=9)
    assert changed.sum() > 1000 and not changed[near == 0].any()
    # The policy's image is the bare camera image, step after step.
    action = np.array([0.0, 0.1, 0.0, 0.0], np.float32)
    for _ in range(2):
        obs_l, *_ = lined.step(action)
        obs_b, *_ = bare.step(action)
        np.testing.assert_array_equal(obs_l["pixels"], obs_b["pixels"])
        assert _line_pixels(lined.render(), bare.render()).any()


def test_free_practice_has_no_goal_line_and_the_line_scales_with_the_image() -> None:
    lined, bare = _pair(FREE_MODE_TASK)
    np.testing.assert_array_equal(lined.render(), bare.render())
    goal = make_goal("block")
    small = draw_goal_line(np.zeros((120, 160, 3), np.uint8), goal)
    large = draw_goal_line(np.zeros((480, 640, 3), np.uint8), goal)
    # A quarter of the width: about a quarter of the line's length at a third of its width (1 px vs 3 px).
    assert 0.05 < small.any(axis=2).sum() / large.any(axis=2).sum() < 0.2
    with pytest.raises(ValueError, match="H, W, 3"):
        draw_goal_line(np.zeros((4, 4), np.uint8), goal)


def test_env_config_passes_goal_outline_and_builds_recording_vector_envs() -> None:
    cfg = DoughEnvConfig(task="dent", fidelity="fast", goal_outline=False)
    assert cfg.gym_kwargs["goal_outline"] is False
    vec = cfg.create_envs(n_envs=1)["dough"][0]
    try:
        assert isinstance(vec, gym.vector.SyncVectorEnv)  # what LeRobot's rollout and video code expect
        assert vec.envs[0].unwrapped.goal_outline is False
    finally:
        vec.close()


def test_metrics_go_to_the_output_dir_of_the_command_line_that_chose_the_dough_env(tmp_path: Path) -> None:
    cfg = DoughEnvConfig(task="dent")
    out = cfg.metrics_output(["--env.type=dough", f"--output_dir={tmp_path}", "--eval.n_episodes", "3"])
    assert out.path == tmp_path / METRICS_FILE and out.max_episodes == 3
    assert out.env["task"] == "dent" and out.env["episode_length"] == 10
    # The parser's rule: the last of repeated flags wins; LeRobot's default n_episodes when none is given.
    out = cfg.metrics_output(["--env.type", "dough", "--output_dir=a", "--output_dir=b"])
    assert out.path == Path("b") / METRICS_FILE and out.max_episodes == 50
    # Another program's command line (e.g. pytest's) says nothing about this env.
    assert cfg.metrics_output(["--output_dir=x"]) == MetricsOutput(env=out.env)
    explicit = DoughEnvConfig(task="dent", metrics_path=str(tmp_path / "m.json"))
    assert explicit.metrics_output([]).path == tmp_path / "m.json"


def test_metrics_follow_a_config_file_that_chose_the_dough_env(tmp_path: Path) -> None:
    """``lerobot-eval --config_path=configs/eval/dough.yaml``: env type, output folder and episodes from the file;
    the command line wins over it, as in LeRobot's parser."""
    from lerobot_dough.constants import CONFIGS_DIR

    cfg = DoughEnvConfig(task="dent")
    packaged = f"--config_path={CONFIGS_DIR / 'eval' / 'dough.yaml'}"
    out = cfg.metrics_output([packaged])
    assert out.path == Path("outputs/eval/dent") / METRICS_FILE and out.max_episodes == 3
    out = cfg.metrics_output([packaged, f"--output_dir={tmp_path}", "--eval.n_episodes=1"])
    assert out.path == tmp_path / METRICS_FILE and out.max_episodes == 1
    other = tmp_path / "other.json"  # JSON, as a checkpoint's train_config.json; another env type
    other.write_text('{"env": {"type": "pusht"}, "output_dir": "x"}')
    assert cfg.metrics_output([f"--config_path={other}"]).path is None
    assert cfg.metrics_output([f"--config_path={tmp_path / 'missing.yaml'}"]).path is None


def test_recorder_follows_each_episode_in_lerobots_order(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Two envs, two rollouts as LeRobot runs them; the IoUs are the ones a plain env gives for the same seed."""
    path = tmp_path / "eval" / METRICS_FILE
    cfg = DoughEnvConfig(task="dent", fidelity="fast", episode_length=2, metrics_path=str(path))
    vec = cfg.create_envs(n_envs=2)["dough"][0]
    actions = np.array([[0.0, 0.2, 0.0, 0.0], [0.0, -0.1, 0.0, 0.0]], np.float32)
    with caplog.at_level(logging.INFO, logger="lerobot_dough.envs.eval_metrics"):
        for first_seed in (10, 12):
            vec.reset(seed=[first_seed, first_seed + 1])
            for _ in range(2):
                vec.step(actions)
        vec.close()
        vec.close()  # LeRobot closes twice: reported once
    result = json.loads(path.read_text())
    episodes = result["per_episode"]
    assert [e["episode_ix"] for e in episodes] == [0, 1, 2, 3]
    assert [e["seed"] for e in episodes] == [10, 11, 12, 13]
    for e in episodes:
        env = DoughEnv(task="dent", fidelity="fast", episode_length=2)
        _, info = env.reset(seed=e["seed"])
        ious = [info["iou"]]
        for _ in range(2):
            ious.append(env.step(actions[e["seed"] % 2])[-1]["iou"])
        assert e["ious"] == pytest.approx(ious)
        assert e["initial_iou"] == pytest.approx(ious[0]) and e["final_iou"] == pytest.approx(ious[-1])
        assert e["best_iou"] == pytest.approx(max(ious)) and e["best_iou"] >= e["final_iou"]
        assert e["improvement"] == pytest.approx(ious[-1] - ious[0])
        assert e["best_improvement"] == pytest.approx(max(ious) - ious[0]) and e["best_improvement"] >= 0.0
    agg = result["aggregated"]
    assert agg["n_episodes"] == 4
    assert agg["avg_final_iou"] == pytest.approx(np.mean([e["final_iou"] for e in episodes]))
    assert agg["avg_improvement"] == pytest.approx(agg["avg_final_iou"] - agg["avg_initial_iou"])
    assert result["env"]["task"] == "dent"
    lines = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("dough episode ") for m in lines) == 4
    assert sum(m.startswith("dough metrics over 4 episodes") for m in lines) == 1


def test_recorder_keeps_lerobots_n_episodes_and_ignores_autoreset_episodes() -> None:
    rec = EpisodeMetricsRecorder(2, "SameStep", MetricsOutput(max_episodes=3))
    done, running = np.array([True, False]), np.array([False, False])
    rec.on_reset(0, {"iou": np.array([0.1, 0.2])}, None)
    # Env 0 finishes first and starts an autoreset episode that LeRobot ignores; env 1 goes on.
    rec.on_step(running, done, {"iou": np.array([0.9, 0.3]), "final_info": {"iou": np.array([0.5, 0.0])}})
    final = {"iou": np.array([0.0, 0.4])}
    rec.on_step(running, np.array([False, True]), {"iou": np.array([0.7, 0.9]), "final_info": final})
    rec.on_reset([2, 3], {"iou": np.array([0.2, 0.2])}, None)
    final = {"iou": np.array([0.3, 0.1])}
    rec.on_step(running, np.array([True, True]), {"iou": np.zeros(2), "final_info": final})
    result = rec.finish()
    assert result is not None
    assert [e["ious"] for e in result["per_episode"]] == [[0.1, 0.5], [0.2, 0.3, 0.4], [0.2, 0.3]]
    assert [e["seed"] for e in result["per_episode"]] == [0, 1, 2]
    assert rec.finish() is None  # nothing new since
