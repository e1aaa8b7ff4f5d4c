"""Rebuilding the dough side files from the columns (the stock-tool case is in test_stock_tools.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import ACTION, DONE, OBS_GOAL, OBS_IMAGE, OBS_STATE, REWARD, SOURCE_CODES
from lerobot_dough.dataset.collect import PRACTICE_SESSION
from lerobot_dough.dataset.hub import CARD_FILE
from lerobot_dough.dataset.journal import try_lock
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.practice import practice_task
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
from lerobot_dough.dataset.schema import dough_features
from lerobot_dough.dataset.side_files import _restored_meta
from lerobot_dough.dataset.splits import SPLITS_FILE


def _records(root: Path) -> list[dict]:
    return [json.loads(line) for line in (root / EPISODES_SIDECAR).read_text().splitlines()]


def _copy(small_dataset: tuple[Path, list[dict]], dst: Path) -> Path:
    shutil.copytree(small_dataset[0], dst)
    return dst


def test_records_of_episodes_recorded_after_an_edit_are_kept(
    small_dataset: tuple[Path, list[dict]], tmp_path: Path
) -> None:
    # As if episodes 0-6 came through a stock tool and 7-9 were recorded into it afterwards.
    root = _copy(small_dataset, tmp_path / "ds")
    original = _records(root)
    later = [{**r, "meta": {"robot": "dough_sim"}} for r in original[7:]]
    (root / EPISODES_SIDECAR).write_text("".join(json.dumps(r) + "\n" for r in later))
    load_dough_dataset("local/dough_test", root=root, episodes=[8])  # a subset load rebuilds all the same
    records = _records(root)
    assert records[7:] == later
    for new, old in zip(records[:7], original[:7], strict=True):
        assert new == {**old, "meta": {"restored": True}}
    assert (root / SPLITS_FILE).is_file() and (root / CARD_FILE).is_file()


def test_a_live_recorder_keeps_the_folder_to_itself(
    small_dataset: tuple[Path, list[dict]], tmp_path: Path
) -> None:
    root = _copy(small_dataset, tmp_path / "ds")
    (root / EPISODES_SIDECAR).unlink()
    with try_lock(root) as lock:  # what DoughRecorder holds while it records
        assert lock is not None
        load_dough_dataset("local/dough_test", root=root)
    assert not (root / EPISODES_SIDECAR).exists() and not (root / SPLITS_FILE).exists()


def test_datasets_without_the_bookkeeping_columns_are_left_alone(tmp_path: Path) -> None:
    features = {
        k: v
        for k, v in dough_features(16).items()
        if k in (OBS_IMAGE, OBS_STATE, OBS_GOAL, ACTION, REWARD, DONE)
    }
    root = tmp_path / "foreign"
    ds = LeRobotDataset.create("local/foreign", fps=5, root=root, features=features, use_videos=False)
    goal = np.zeros(features[OBS_GOAL]["shape"], np.float32)
    for task in ("block", "dent"):
        for t in range(2):
            ds.add_frame(
                {
                    OBS_IMAGE: np.zeros((16, 16, 3), np.uint8),
                    OBS_STATE: np.full(4, 0.5, np.float32),
                    OBS_GOAL: goal,
                    ACTION: np.full(4, 0.5, np.float32),
                    REWARD: np.array([0.1], np.float32),
                    DONE: np.array([t == 1]),
                    "task": task,
                }
            )
        ds.save_episode()
    ds.finalize()
    before = {p.relative_to(root) for p in root.rglob("*")}
    load_dough_dataset("local/foreign", root=root)
    assert {p.relative_to(root) for p in root.rglob("*")} <= before  # nothing added
    assert not (root / EPISODES_SIDECAR).exists() and not (root / CARD_FILE).exists()


def test_the_columns_tell_the_method_and_the_practice_task() -> None:
    assert _restored_meta(SOURCE_CODES["crop"], 3) == {"restored": True, "method": "crop"}
    assert _restored_meta(SOURCE_CODES["model"], 3) == {"restored": True, "method": "model"}
    practice = _restored_meta(SOURCE_CODES["scripted"], PRACTICE_SESSION + 10)
    assert practice == {"restored": True, "practice": practice_task(10).task_id}
    assert _restored_meta(SOURCE_CODES["human"], PRACTICE_SESSION + 10) == {"restored": True}
