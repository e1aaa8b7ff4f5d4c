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
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from iql_data import tiny_checkpoint

BIN = Path(sys.executable).parent
DOCS = Path(__file__).parents[2] / "docs" / "policy.md"
README = Path(__file__).parents[2] / "README.md"
TASK = "dent"
IOU_LINE = re.compile(r"IoU with the goal: ([0-9.]+)")


def documented_commands() -> list[list[str]]:
    """The commands of docs/policy.md's "Deploying with lerobot-rollout" block, split as a shell splits them."""
    text = DOCS.read_text()
    block = text[text.index("## Deploying with `lerobot-rollout`") :]
    block = block[block.index("```bash\n") + len("```bash\n") : block.index("```\n", block.index("```bash"))]
    lines = [line for line in block.replace("\\\n", " ").splitlines() if line and not line.startswith("#")]
    return [shlex.split(line) for line in lines]


def as_test(command: list[str], checkpoint: Path, **values: str) -> list[str]:
    """A documented command with the test's checkpoint and the given flags' values (sizes, output folders)."""
    out = []
    for arg in command[1:]:
        flag = arg.split("=", 1)[0].removeprefix("--")
        if flag == "policy.path":
            arg = f"--policy.path={checkpoint}"
        elif flag in values:
            arg = f"--{flag}={values.pop(flag)}"
        out.append(arg)
    assert not values, f"flags {sorted(values)} are not in the documented command {command}"
    return out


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
            "--seed=0",  # the start state lerobot-rollout's dough_sim starts from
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


def test_the_readme_shows_the_documented_deploy_command() -> None:
    base = " ".join(documented_commands()[0])
    readme = " ".join(
        shlex.split(
            " ".join(
                line
                for line in README.read_text().replace("\\\n", " ").splitlines()
                if line.startswith("lerobot-rollout")
            )
        )
    )
    assert base in readme


@pytest.mark.slow
def test_base_strategy_reaches_the_evaluated_ious(
    checkpoint: Path, evaluated: list[float], tmp_path: Path
) -> None:
    base = documented_commands()[0]
    assert base[:2] == ["lerobot-rollout", "--strategy.type=base"] and f"--robot.task={TASK}" in base
    proc = _run([str(BIN / base[0]), *as_test(base, checkpoint, duration="6")], tmp_path)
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

    episodic = documented_commands()[1]
    assert episodic[:2] == ["lerobot-rollout", "--strategy.type=episodic"]
    root = tmp_path / "rollout_dent"
    args = as_test(episodic, checkpoint, **{"dataset.root": str(root), "dataset.episode_time_s": "6"})
    _run([str(BIN / episodic[0]), *args], tmp_path)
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
    # The recorded actions are the policy's absolute targets (the cell clamps what leaves its workspace), the
    # states the gripper's: it moved.
    states = np.stack([f["observation.state"].numpy() for f in frames])
    actions = np.stack([f["action"].numpy() for f in frames])
    assert np.all(np.isfinite(actions)) and set(np.unique(actions[:, 2])) <= {-1.0, 0.0, 1.0}
    assert not np.allclose(states[0], states[-1])


@pytest.mark.slow
def test_rollout_drives_the_ur5_on_the_fake_controller(checkpoint: Path, tmp_path: Path) -> None:
    """The same deploy command on ``ur5_robotiq``: the stock rollout loop, the real gripper driver against a Modbus
    TCP server, the fake UR controller (tests/robots/rollout_ur5_run.py)."""
    robots = Path(__file__).parents[1] / "robots"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(robots), str(robots.parent)])}
    real = documented_commands()[2]
    assert "--robot.type=ur5_robotiq" in real
    # The controller, the gripper server and the camera are local; the camera's intrinsics are the test cell's.
    local = {"robot.robot_ip": "127.0.0.1", "robot.gripper_host": "127.0.0.1", "duration": "4"}
    args = [
        *as_test(real, checkpoint, **local),
        f"--robot.calibration_dir={tmp_path / 'calibration'}",
        "--robot.camera_fx=910",
        "--robot.camera_fy=905",
        "--robot.camera_cx=641",
        "--robot.camera_cy=357",
    ]
    proc = subprocess.run(
        [sys.executable, str(robots / "rollout_ur5_run.py"), *args],
        cwd=tmp_path,
        env={**env, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"},
        capture_output=True,
        text=True,
        timeout=500,
        check=False,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    (moves,) = re.findall(r"MOVES (\d+)", log)
    assert int(moves) >= 2, log[-3000:]  # the policy's actions reached the arm, one moveL per tick
    assert "Rollout finished" in log
