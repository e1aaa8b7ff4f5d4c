"""A real IQL checkpoint drives the game's correction mode, the 8-task evaluation's policy wrapper and
``lerobot-eval`` on the dough env (its dough metrics and goal line)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from iql_data import tiny_checkpoint

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
)


@pytest.fixture(scope="module")
def checkpoint(dough_like_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_checkpoint(dough_like_root, tmp_path_factory.mktemp("iql_ckpt") / "run", steps=5)


def _check(action: np.ndarray) -> None:
    assert action.shape == (4,) and np.all(np.isfinite(action))
    assert np.all(action >= ABS_ACTION_LOW) and np.all(action <= ABS_ACTION_HIGH)
    assert action[2] in (-1.0, 0.0, 1.0)


def test_correction_mode_proposes_absolute_actions(checkpoint: Path) -> None:
    from lerobot_dough.envs.episode import Observation
    from lerobot_dough.sources.factory import make_proposer

    proposer = make_proposer(checkpoint)
    rng = np.random.default_rng(0)
    for gamma in (-1.0, 0.0, 1.0):  # states the tiny dataset never had must still give valid actions
        inputs = {
            OBS_IMAGE: rng.integers(0, 255, (128, 128, 3), dtype=np.uint8),
            OBS_STATE: np.array([0.3, 0.4, gamma, 0.7], dtype=np.float32),
            OBS_GOAL: rng.uniform(0, 0.3, GOAL_WIDTH).astype(np.float32),
        }
        proposer.reset()
        _check(proposer.act(Observation.from_inputs(inputs)))


def test_evaluation_wrapper_runs_the_checkpoint_in_the_cell(checkpoint: Path) -> None:
    from lerobot_dough.envs.dough_env import DoughEnv
    from lerobot_dough.envs.episode import EnvWorld
    from lerobot_dough.sources.factory import SourceSpec, make_source

    policy = make_source(SourceSpec.parse(f"iql={checkpoint}"), None, seed=0)
    env = DoughEnv(task="dent", action_mode="absolute", fidelity="fast")
    world = EnvWorld(env)
    obs = world.reset(seed=0)
    policy.reset()
    action = policy.act(obs)
    _check(action)
    assert 0.0 <= world.step(action).observation.iou <= 1.0
    env.close()


def _video_frames(path: Path) -> list[np.ndarray]:
    import av

    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def test_lerobot_eval_on_dough_reports_the_dough_metrics_and_shows_the_goal(
    checkpoint: Path, tmp_path: Path
) -> None:
    from lerobot_dough.envs.dough_env import DoughEnv

    out = tmp_path / "eval"
    # Relative rewards, so that LeRobot's own numbers pin the metrics: sum_reward = IoU(s_H) - IoU(s_0).
    args = [
        str(Path(sys.executable).parent / "lerobot-eval"),
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        "--env.type=dough",
        "--env.task=dent",
        "--env.fidelity=fast",
        "--env.episode_length=3",
        "--env.reward_mode=relative",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={out}",
    ]
    env_vars = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(args, env=env_vars, capture_output=True, text=True, timeout=400, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "dough metrics over 1 episodes: final IoU" in proc.stderr
    metrics = json.loads((out / "dough_metrics.json").read_text())
    lerobot = json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
    (ep,) = metrics["per_episode"]
    assert ep["seed"] == 1000 and ep["steps"] == 3 and len(ep["ious"]) == 4  # lerobot-eval's default --seed
    # s_0 is the start state the env gives for that seed; the last state is what LeRobot's rewards add up to.
    start_env = DoughEnv(task="dent", fidelity="fast")
    _, start = start_env.reset(seed=1000)
    assert ep["initial_iou"] == pytest.approx(start["iou"])
    assert ep["improvement"] == pytest.approx(lerobot["sum_rewards"][0], abs=1e-6)
    assert ep["final_iou"] == pytest.approx(ep["initial_iou"] + ep["improvement"]) == ep["ious"][-1]
    assert max(np.diff(ep["ious"])) == pytest.approx(lerobot["max_rewards"][0], abs=1e-6)
    assert ep["best_iou"] == max(ep["ious"]) and ep["best_iou"] >= ep["final_iou"]
    assert ep["best_improvement"] == pytest.approx(ep["best_iou"] - ep["initial_iou"])
    assert metrics["aggregated"]["avg_final_iou"] == pytest.approx(ep["final_iou"])
    assert metrics["aggregated"]["n_episodes"] == 1 and metrics["env"]["task"] == "dent"
    # The video's first frame is s_0 with the goal line: near the rendered line, not the bare camera image.
    frames = _video_frames(out / "videos" / "dough_0" / "eval_episode_0.mp4")
    assert len(frames) == 3  # LeRobot keeps the frames of s_0 .. s_{H-1}: the last state is not in its video
    bare_env = DoughEnv(task="dent", fidelity="fast", goal_outline=False)
    bare_env.reset(seed=1000)
    lined, bare = start_env.render().astype(int), bare_env.render().astype(int)
    line = np.any(lined != bare, axis=2)
    video = frames[0].astype(int)
    to_lined = np.abs(video[line] - lined[line]).mean()
    to_bare = np.abs(video[line] - bare[line]).mean()
    assert line.sum() > 1000 and to_lined < 0.5 * to_bare, (to_lined, to_bare)
