"""LeRobot's own console scripts work on dough datasets and keep the goal and reward columns intact; the dough
side files they drop are rebuilt from those columns."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import OBS_GOAL, OBS_IMAGE, OBS_IOU, REWARD
from lerobot_dough.dataset.collect import SUMMARY_FILE, collection_summary
from lerobot_dough.dataset.hub import CARD_FILE, HISTOGRAM_FILE
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
from lerobot_dough.dataset.splits import SPLITS_FILE, load_splits, make_splits

BIN = Path(sys.executable).parent


def _run(*args: str) -> None:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([str(a) for a in args], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _columns(ds: LeRobotDataset) -> dict[str, np.ndarray]:
    cols = ds.hf_dataset.select_columns([OBS_GOAL, REWARD, OBS_IOU, "episode_index"]).with_format("numpy")[:]
    return {k: np.asarray(v) for k, v in cols.items()}


def test_edit_dataset_split_merge_delete(small_dataset: tuple[Path, list[dict]], tmp_path: Path) -> None:
    root, _ = small_dataset
    original = LeRobotDataset("local/dough_test", root=root)
    src = _columns(original)
    edit = BIN / "lerobot-edit-dataset"
    _run(
        edit,
        "--repo_id",
        "local/dough_test",
        "--root",
        root,
        "--new_root",
        tmp_path / "split",
        "--operation.type",
        "split",
        "--operation.splits",
        '{"train": [0, 1, 2, 3, 4, 5, 6], "test": [7, 8, 9]}',
    )
    train = load_dough_dataset("local/dough_test_train", root=tmp_path / "split" / "train")
    test = load_dough_dataset("local/dough_test_test", root=tmp_path / "split" / "test")
    assert (train.num_episodes, test.num_episodes) == (7, 3)
    np.testing.assert_array_equal(_columns(test)[OBS_GOAL], src[OBS_GOAL][src["episode_index"] >= 7])
    np.testing.assert_array_equal(_columns(test)[REWARD], src[REWARD][src["episode_index"] >= 7])

    parts = str(["local/dough_test_train", "local/dough_test_test"])
    part_roots = str([str(tmp_path / "split" / "train"), str(tmp_path / "split" / "test")])
    merge = (
        edit,
        "--operation.type",
        "merge",
        "--operation.repo_ids",
        parts,
        "--operation.roots",
        part_roots,
    )
    _run(
        *merge,
        "--new_repo_id",
        "local/merged",
        "--new_root",
        tmp_path / "merged",
    )
    merged = _columns(load_dough_dataset("local/merged", root=tmp_path / "merged"))
    for key in (OBS_GOAL, REWARD, OBS_IOU):
        np.testing.assert_array_equal(merged[key], src[key])

    # Without packing (the fast way for one-file-per-episode recordings): same rows, same images, one data file
    # per source file, and the first source's episodes keep their indices.
    _run(
        *merge,
        "--new_repo_id",
        "local/merged_unpacked",
        "--new_root",
        tmp_path / "unpacked",
        "--operation.concatenate_data=false",
        "--operation.concatenate_videos=false",
    )
    unpacked_ds = load_dough_dataset("local/merged_unpacked", root=tmp_path / "unpacked")
    unpacked = _columns(unpacked_ds)
    for key in (OBS_GOAL, REWARD, OBS_IOU, "episode_index"):
        np.testing.assert_array_equal(unpacked[key], src[key])
    data_files = list((tmp_path / "unpacked" / "data").rglob("*.parquet"))
    assert len(data_files) == len(list((tmp_path / "split").rglob("data/**/*.parquet"))) > 1
    packed_files = list((tmp_path / "merged" / "data").rglob("*.parquet"))
    assert len(packed_files) == 1  # the packing merge, for contrast
    for i in (0, len(original) - 1):
        np.testing.assert_array_equal(
            np.asarray(unpacked_ds[i][OBS_IMAGE]), np.asarray(original[i][OBS_IMAGE])
        )

    _run(
        edit,
        "--repo_id",
        "local/merged",
        "--root",
        tmp_path / "merged",
        "--new_repo_id",
        "local/del",
        "--new_root",
        tmp_path / "del",
        "--operation.type",
        "delete_episodes",
        "--operation.episode_indices",
        "[0, 2]",
    )
    kept = _columns(load_dough_dataset("local/del", root=tmp_path / "del"))
    keep = ~np.isin(src["episode_index"], [0, 2])
    np.testing.assert_array_equal(kept[OBS_GOAL], src[OBS_GOAL][keep])
    np.testing.assert_array_equal(kept[REWARD], src[REWARD][keep])


def test_dataset_viz_saves_a_recording(small_dataset: tuple[Path, list[dict]], tmp_path: Path) -> None:
    root, _ = small_dataset
    _run(
        BIN / "lerobot-dataset-viz",
        "--repo-id",
        "local/dough_test",
        "--root",
        root,
        "--episode-index",
        "1",
        "--save",
        "1",
        "--output-dir",
        tmp_path,
        "--num-workers",
        "0",
    )
    rrd = tmp_path / "local_dough_test_episode_1.rrd"
    assert rrd.exists() and rrd.stat().st_size > 10_000


def _records(root: Path) -> list[dict]:
    return [json.loads(line) for line in (root / EPISODES_SIDECAR).read_text().splitlines()]


def test_side_files_dropped_by_edit_dataset_are_rebuilt(
    small_dataset: tuple[Path, list[dict]], tmp_path: Path
) -> None:
    """lerobot-edit-dataset writes LeRobot's files only; loading the result rebuilds the dough side files from
    the columns it carried: the same episode records (re-indexed), a new split, the summary, histogram, card."""
    root, _ = small_dataset
    original = _records(root)
    out = tmp_path / "del"
    _run(
        BIN / "lerobot-edit-dataset",
        "--repo_id",
        "local/dough_test",
        "--root",
        root,
        "--new_repo_id",
        "local/del",
        "--new_root",
        out,
        "--operation.type",
        "delete_episodes",
        "--operation.episode_indices",
        "[0, 2]",
    )
    side_files = (EPISODES_SIDECAR, SPLITS_FILE, SUMMARY_FILE, HISTOGRAM_FILE, CARD_FILE)
    assert not any((out / name).exists() for name in side_files)  # what the stock tool leaves

    ds = load_dough_dataset("local/del", root=out)
    assert all((out / name).is_file() for name in side_files)
    kept = [r for r in original if r["episode_index"] not in (0, 2)]
    rebuilt = _records(out)
    assert [r["episode_index"] for r in rebuilt] == list(range(8))
    for new, old in zip(rebuilt, kept, strict=True):
        for key in ("task", "source", "player_id", "session", "length", "keyframes"):
            assert new[key] == old[key], (key, new, old)
        assert new["meta"] == {"restored": True}
    splits = load_splits(out)
    assert sorted(splits["train"] + splits["test"]) == list(range(8)) and splits["test"]
    assert splits == make_splits(ds, seed=0, write=False)
    summary = json.loads((out / SUMMARY_FILE).read_text())
    assert summary == json.loads(json.dumps(collection_summary(ds))) and summary["episodes"] == 8
    assert "episodes: 8, transitions:" in (out / CARD_FILE).read_text()

    # Only missing files are written: a second load leaves them as they are.
    stamps = {name: (out / name).stat().st_mtime_ns for name in side_files}
    load_dough_dataset("local/del", root=out)
    assert {name: (out / name).stat().st_mtime_ns for name in side_files} == stamps
