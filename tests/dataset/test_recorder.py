"""DoughRecorder: crash safety with a really killed process, resume, bad input, discard, locking."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import record_synthetic, synthetic_frame, synthetic_goal
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import DONE, OBS_IOU, REWARD
from lerobot_dough.dataset.journal import JOURNAL_DIR, DatasetLockedError, recover_interrupted_write
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR, DoughRecorder
from lerobot_dough.dataset.schema import DoughSchemaError

# A real recording process: commits episodes, prints a line after each, then blocks mid-episode (mode "mid")
# or SIGKILLs itself inside the commit of episode 2, after LeRobot wrote its data files (mode "commit").
CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    import numpy as np
    from lerobot.datasets import dataset_writer
    from lerobot_dough.dataset.recorder import DoughRecorder

    root, mode = sys.argv[1], sys.argv[2]
    rng = np.random.default_rng(0)
    state = np.array([0.5, 0.5, 0.0, 1.0], dtype=np.float32)
    goal = np.full(128, 0.1, dtype=np.float32)
    img = lambda: rng.integers(0, 255, (128, 128, 3), dtype=np.uint8)
    if mode == "commit":
        real_finalize = dataset_writer.DatasetWriter.finalize
        def dying_finalize(self):
            if self._meta.total_episodes == 3:  # episode 2's commit: data + info.json written, footers not
                os.kill(os.getpid(), signal.SIGKILL)
            real_finalize(self)
        dataset_writer.DatasetWriter.finalize = dying_finalize
    rec = DoughRecorder.create("local/crash", root)
    for ep in range(3):
        rec.start_episode("block", goal, "scripted", initial_iou=0.1)
        for t in range(4):
            rec.add_transition(img(), state, state, reward=0.2)
            if ep == 2 and t == 1:
                print("MID", flush=True)
                if mode == "mid":
                    time.sleep(300)
        print("COMMITTED", rec.end_episode(img(), state, 0.2), flush=True)
    """
)


def _run_until_killed(root: Path, mode: str) -> list[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(root), mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.strip())
            if mode == "mid" and line.startswith("MID"):
                proc.send_signal(signal.SIGKILL)
                break
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, (proc.returncode, lines)
    return lines


def _resume_and_add(root: Path) -> int:
    rng = np.random.default_rng(1)
    state = np.array([0.2, 0.4, 1.0, 0.0], dtype=np.float32)
    with DoughRecorder.create("local/crash", root, resume=True) as rec:
        assert rec.num_episodes == 2
        rec.start_episode("dent", synthetic_goal(1), "human", player_id="alice", initial_iou=0.3)
        rec.add_transition(synthetic_frame(rng), state, state, reward=0.35)
        return rec.end_episode(synthetic_frame(rng), state, 0.35)


def _check_resumed(root: Path) -> None:
    ds = LeRobotDataset("local/crash", root=root)
    assert ds.num_episodes == 3
    assert len(ds) == 5 + 5 + 2
    assert ds.meta.episodes[2]["tasks"] == ["dent"]
    last = ds[len(ds) - 1]
    assert bool(last[DONE]) and last["episode_index"].item() == 2
    assert np.isclose(last[REWARD].item(), 0.35)
    assert ds.hf_dataset["index"] == list(range(len(ds)))
    sidecar = [json.loads(s) for s in (root / EPISODES_SIDECAR).read_text().splitlines()]
    assert [s["episode_index"] for s in sidecar] == [0, 1, 2]


def test_kill_mid_episode_keeps_finished_episodes_and_resumes(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    lines = _run_until_killed(root, "mid")
    assert lines[:2] == ["COMMITTED 0", "COMMITTED 1"]
    # Plain LeRobot loads the killed recording as it is: the two finished episodes, intact.
    ds = LeRobotDataset("local/crash", root=root)
    assert ds.num_episodes == 2 and len(ds) == 10
    assert [bool(ds[i][DONE]) for i in range(5)] == [False] * 4 + [True]
    assert (root / "images").exists()  # the staged frames of the unfinished episode
    assert _resume_and_add(root) == 2
    assert not (root / "images").exists()
    _check_resumed(root)


def test_kill_inside_commit_rolls_back_and_resumes(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    lines = _run_until_killed(root, "commit")
    assert lines == ["COMMITTED 0", "COMMITTED 1", "MID"]
    assert (root / JOURNAL_DIR).is_dir()  # killed between save_episode and finalize
    ds = load_dough_dataset("local/crash", root=root)  # recovery rolls the half-written episode back
    assert ds.num_episodes == 2 and len(ds) == 10
    assert not (root / JOURNAL_DIR).exists()
    assert len(list((root / "data").rglob("*.parquet"))) == 2
    assert _resume_and_add(root) == 2
    _check_resumed(root)


def test_round_trip_values_and_sidecar(small_dataset: tuple[Path, list[dict]]) -> None:
    root, written = small_dataset
    ds = load_dough_dataset("local/dough_test", root=root)
    assert ds.num_episodes == len(written)
    for ep in written:
        start = ds.meta.episodes[ep["index"]]["dataset_from_index"]
        for t, (state, action, reward, iou) in enumerate(
            zip(ep["states"], ep["actions"], ep["rewards"], ep["ious"], strict=True)
        ):
            item = ds[start + t]
            np.testing.assert_array_equal(item["observation.state"].numpy(), state)
            np.testing.assert_array_equal(item["action"].numpy(), action)
            np.testing.assert_allclose(item[REWARD].item(), reward, atol=1e-6)
            np.testing.assert_allclose(item[OBS_IOU].item(), iou, atol=1e-6)
            np.testing.assert_array_equal(item["observation.goal"].numpy(), ep["goal"])
            assert item["task"] == ep["task"] and not bool(item[DONE])
            assert item["turn"].item() == t and item["source"].item() == 1
            assert bool(item["keyframe"]) == (t == 1)
        term = ds[start + len(ep["states"])]
        assert bool(term[DONE])
        np.testing.assert_array_equal(term["action"].numpy(), ep["final_state"])  # hold action
        np.testing.assert_array_equal(term["observation.state"].numpy(), ep["final_state"])
        np.testing.assert_allclose([term[REWARD].item(), term[OBS_IOU].item()], ep["final_iou"], atol=1e-6)
    sidecar = [json.loads(s) for s in (root / EPISODES_SIDECAR).read_text().splitlines()]
    assert [s["player_id"] for s in sidecar[:3]] == ["p0", "p1", "p0"]
    assert all(s["keyframes"] == [1] for s in sidecar)


def test_image_resize_discard_and_context_exit(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    rng = np.random.default_rng(0)
    state = np.array([0.5, 0.5, 0.0, 1.0], dtype=np.float32)
    with DoughRecorder.create("local/x", root) as rec:
        rec.start_episode("block", synthetic_goal(0), "human", initial_iou=0.0)
        rec.add_transition(synthetic_frame(rng), state, state, reward=0.1)
        rec.discard_episode()
        rec.start_episode("block", synthetic_goal(0), 0, initial_iou=0.0)
        display = np.zeros((480, 640, 3), dtype=np.uint8)  # display size: resized to the policy size
        rec.add_transition(display, state, state, reward=0.1)
        assert rec.end_episode(np.ones((128, 128, 3), dtype=np.float32) * 0.5, state, 0.1) == 0
    with pytest.raises(RuntimeError, match="boom"), DoughRecorder.create("local/x", root) as rec:
        rec.start_episode("dent", synthetic_goal(1), "human", initial_iou=0.0)
        rec.add_transition(synthetic_frame(rng), state, state, reward=0.1)
        raise RuntimeError("boom")  # the unfinished episode is dropped, the dataset stays valid
    ds = LeRobotDataset("local/x", root=root)
    assert ds.num_episodes == 1 and len(ds) == 2
    assert tuple(ds[0]["observation.image"].shape) == (3, 128, 128)
    np.testing.assert_allclose(ds[1]["observation.image"].numpy(), 128 / 255, atol=1 / 255)


def test_bad_input_is_named(tmp_path: Path) -> None:
    state = np.array([0.5, 0.5, 0.0, 1.0], dtype=np.float32)
    img = np.zeros((128, 128, 3), dtype=np.uint8)
    with DoughRecorder.create("local/bad", tmp_path / "ds") as rec:
        with pytest.raises(RuntimeError, match="start_episode"):
            rec.add_transition(img, state, state, reward=0.1, iou_before=0.0)
        with pytest.raises(DoughSchemaError, match=r"observation\.goal"):
            rec.start_episode("block", np.zeros(64, dtype=np.float32), "human")
        with pytest.raises(ValueError, match="unknown source"):
            rec.start_episode("block", synthetic_goal(0), "robot-overlord")
        rec.start_episode("block", synthetic_goal(0), "human")
        with pytest.raises(ValueError, match="iou_before is required"):
            rec.add_transition(img, state, state, reward=0.1)
        with pytest.raises(ValueError, match=r"action: gamma=1\.6 does not round"):
            rec.add_transition(img, state, np.array([0.5, 0.5, 1.6, 1.0]), reward=0.1, iou_before=0.0)
        with pytest.raises(ValueError, match=r"action: .* outside"):
            rec.add_transition(img, state, np.array([1.5, 0.5, 0.0, 1.0]), reward=0.1, iou_before=0.0)
        with pytest.raises(ValueError, match=r"observation\.state: .* outside"):
            rec.add_transition(img, np.array([0.5, -0.1, 0.0, 1.0]), state, reward=0.1, iou_before=0.0)
        with pytest.raises(ValueError, match=r"observation\.state: expected 4 values"):
            rec.add_transition(img, state[:3], state, reward=0.1, iou_before=0.0)
        with pytest.raises(ValueError, match="reward must be an IoU"):
            rec.add_transition(img, state, state, reward=float("nan"), iou_before=0.0)
        with pytest.raises(ValueError, match=r"observation.image.*\(H, W, 3\)"):
            rec.add_transition(np.zeros((128, 128)), state, state, reward=0.1, iou_before=0.0)
        with pytest.raises(RuntimeError, match="already in progress"):
            rec.start_episode("block", synthetic_goal(0), "human")


def test_resume_false_lock_and_schema_mismatch(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    record_synthetic(root, num_episodes=1, steps=1)
    with pytest.raises(FileExistsError, match="resume=True"):
        DoughRecorder.create("local/dough_test", root, resume=False)
    with pytest.raises(DoughSchemaError, match=r"observation\.goal"):
        DoughRecorder.create("local/dough_test", root, goal_width=64)
    with pytest.raises(DoughSchemaError, match="fps"):
        DoughRecorder.create("local/dough_test", root, fps=30)
    rec = DoughRecorder.create("local/dough_test", root)
    try:
        with pytest.raises(DatasetLockedError):
            DoughRecorder.create("local/dough_test", root)
        assert recover_interrupted_write(root) is False  # a live recorder's folder is left alone
    finally:
        rec.close()
    # (A killed recorder's lock dies with it: the crash tests above resume right after SIGKILL.)
    DoughRecorder.create("local/dough_test", root).close()


def test_actions_follow_the_one_action_rule(tmp_path: Path) -> None:
    """A policy's near-integer gamma is rounded and float32 round-off past the range is clipped, as everywhere."""
    root = tmp_path / "ds"
    state = np.array([0.5, 0.5, 0.0, 1.0], dtype=np.float32)
    img = np.zeros((128, 128, 3), dtype=np.uint8)
    with DoughRecorder.create("local/rule", root) as rec:
        rec.start_episode("block", synthetic_goal(0), "policy", initial_iou=0.0)
        action = np.array([1.0 + 5e-7, 0.5, 0.9999, -5e-7])
        rec.add_transition(img, state, action, reward=0.1)
        rec.end_episode(img, state, 0.1)
    ds = LeRobotDataset("local/rule", root=root)
    np.testing.assert_array_equal(ds[0]["action"].numpy(), [1.0, 0.5, 1.0, 0.0])


def test_an_error_inside_the_commit_rolls_it_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lerobot.datasets import dataset_writer

    root = tmp_path / "ds"
    state = np.array([0.5, 0.5, 0.0, 1.0], dtype=np.float32)
    img = np.zeros((128, 128, 3), dtype=np.uint8)
    real_finalize = dataset_writer.DatasetWriter.finalize
    with DoughRecorder.create("local/txn", root) as rec:
        for ep in range(2):
            rec.start_episode("block", synthetic_goal(0), "scripted", initial_iou=0.0)
            rec.add_transition(img, state, state, reward=0.1)
            if ep == 1:

                def failing_finalize(self: object) -> None:
                    raise OSError("disk full")

                monkeypatch.setattr(dataset_writer.DatasetWriter, "finalize", failing_finalize)
                with pytest.raises(OSError, match="disk full"):
                    rec.end_episode(img, state, 0.1)
                monkeypatch.setattr(dataset_writer.DatasetWriter, "finalize", real_finalize)
            else:
                assert rec.end_episode(img, state, 0.1) == 0
        assert rec.num_episodes == 1 and not rec.in_episode
        assert not (root / JOURNAL_DIR).exists()
        rec.start_episode("dent", synthetic_goal(1), "scripted", initial_iou=0.0)
        rec.add_transition(img, state, state, reward=0.2)
        assert rec.end_episode(img, state, 0.2) == 1  # the failed episode left nothing behind
    ds = load_dough_dataset("local/txn", root=root)
    assert ds.num_episodes == 2 and len(ds) == 4
    sidecar = [json.loads(s) for s in (root / EPISODES_SIDECAR).read_text().splitlines()]
    assert [s["task"] for s in sidecar] == ["block", "dent"]
