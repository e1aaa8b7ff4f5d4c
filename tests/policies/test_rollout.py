"""``lerobot-rollout`` (LeRobot's deploy command, the stock console script) runs an IQL checkpoint on the simulated
cell, strategies ``base`` and ``episodic``, with the goal named on the command line (``--task=dent``), and the
IoU it reaches step by step is the one ``lerobot-dough evaluate`` measures for the same checkpoint on the same task
and start state.

Why the two must agree to float precision: both start ``dough_sim`` in the task's start state with the same seed,
and both feed the policy the same inputs (the display frame's area resize to the policy image, the float32
state, the task's goal relief), so the same actions reach the same simulator. Any change in an action moves the
gripper and shows in the IoU by at least one pixel of the union (about 1e-3), far above the tolerance.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from iql_data import tiny_checkpoint

BIN = Path(sys.executable).parent
TASK = "dent"
#: What docs/policy.md tells a user to type after ``--policy.path=<checkpoint>`` (the sim at fidelity fast).
ROBOT = ["--robot.type=dough_sim", "--robot.fidelity=fast", f"--robot.task={TASK}"]
POLICY_INPUTS = [f"--task={TASK}", '--rename_map={"observation.images.front": "observation.image"}']
QUIET = ["--fps=5", "--play_sounds=false", "--return_to_initial_position=false"]
IOU_LINE = re.compile(r"IoU with the goal: ([0-9.]+)")


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=500, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def checkpoint(dough_like_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_checkpoint(dough_like_root, tmp_path_factory.mktemp("rollout_ckpt") / "run", steps=5)


@pytest.fixture(scope="module")
def evaluated(checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> list[float]:
    """IoU after each step of the checkpoint on the task, as ``lerobot-dough evaluate`` measures it on dough_sim."""
    out = tmp_path_factory.mktemp("evaluate")
    _run(
        [
            str(BIN / "lerobot-dough"),
            "evaluate",
            f"--policies=[iql={checkpoint}]",
            f"--tasks=[{TASK}]",
            "--n_attempts=1",
            "--save_gifs=false",
            "--robot.type=dough_sim",
            "--robot.fidelity=fast",
            f"--output_dir={out}",
        ],
        out,
    )
    (attempt,) = json.loads((out / "results.json").read_text())
    ious = [float(v) for v in attempt["ious"]]
    assert max(ious) - min(ious) > 1e-3, (
        f"the checkpoint must move the IoU for the comparison to mean anything: {ious}"
    )
    return ious


@pytest.mark.slow
def test_base_strategy_reaches_the_evaluated_ious(
    checkpoint: Path, evaluated: list[float], tmp_path: Path
) -> None:
    proc = _run(
        [
            str(BIN / "lerobot-rollout"),
            "--strategy.type=base",
            f"--policy.path={checkpoint}",
            *ROBOT,
            *POLICY_INPUTS,
            "--duration=6",
            *QUIET,
        ],
        tmp_path,
    )
    log = proc.stdout + proc.stderr
    assert "SyncInferenceEngine does not support" not in log and "Visual feature mismatch" not in log
    # The cell reports the IoU of every observation: the one at connect, then one per control tick (s_0, s_1, ..).
    seen = [float(v) for v in IOU_LINE.findall(log)][1:]
    steps = min(len(seen), len(evaluated))
    assert steps >= 3, log[-3000:]
    np.testing.assert_allclose(seen[:steps], evaluated[:steps], atol=1e-6)


@pytest.mark.slow
def test_episodic_strategy_records_state_action_and_the_evaluated_ious(
    checkpoint: Path, evaluated: list[float], tmp_path: Path
) -> None:
    from lerobot.datasets import LeRobotDataset

    from lerobot_dough.envs.dough_env import task_goal
    from lerobot_dough.reward import compute_reward
    from lerobot_dough.robots.features import ACTION_KEYS, STATE_KEYS, policy_image

    root = tmp_path / "rollout_dent"
    _run(
        [
            str(BIN / "lerobot-rollout"),
            "--strategy.type=episodic",
            f"--policy.path={checkpoint}",
            *ROBOT,
            *POLICY_INPUTS,
            "--dataset.repo_id=local/rollout_dent",
            f"--dataset.root={root}",
            f"--dataset.single_task={TASK}",
            "--dataset.num_episodes=1",
            "--dataset.episode_time_s=6",
            "--dataset.video=false",
            "--dataset.push_to_hub=false",
            *QUIET,
        ],
        tmp_path,
    )
    ds = LeRobotDataset("local/rollout_dent", root=root)
    assert ds.num_episodes == 1
    assert ds.features["action"]["names"] == list(ACTION_KEYS)
    assert ds.features["observation.state"]["names"] == list(STATE_KEYS)
    assert "observation.images.front" in ds.features
    frames = [ds[i] for i in range(len(ds))]
    assert {f["task"] for f in frames} == {TASK}  # the goal, for labelling the episode later
    goal = task_goal(TASK)
    ious = []
    for frame in frames:
        display = (frame["observation.images.front"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        ious.append(compute_reward(policy_image(display), goal).iou)
    steps = min(len(ious), len(evaluated))
    assert steps >= 3
    np.testing.assert_allclose(ious[:steps], evaluated[:steps], atol=1e-6)
    # Each recorded action is the absolute target the cell then reached (up to the cell's clamping).
    states = np.stack([f["observation.state"].numpy() for f in frames])
    actions = np.stack([f["action"].numpy() for f in frames])
    assert np.all(actions[:, 2] == np.round(actions[:, 2])) and np.all((actions >= -1) & (actions <= 1))
    assert not np.allclose(states[0], states[-1])  # the policy moved the gripper
