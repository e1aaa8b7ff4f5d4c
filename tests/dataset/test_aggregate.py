"""Aggregating recorder-written datasets, and aggregating the result again (LeRobot's pointer bug repaired)."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
import torch
from conftest import record_synthetic
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_dough.constants import ACTION, OBS_GOAL, OBS_IMAGE, OBS_STATE, REWARD
from lerobot_dough.dataset.aggregate import aggregate_dough_datasets, repair_episode_file_pointers


def _pointers(root) -> list[tuple[int, int, int, int]]:
    rows = []
    for path in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        t = pq.read_table(path, columns=["meta/episodes/chunk_index", "meta/episodes/file_index"])
        chunk, file = int(path.parent.name.split("-")[1]), int(path.stem.split("-")[1])
        rows += [
            (chunk, file, c, f) for c, f in zip(*(t[n].to_pylist() for n in t.column_names), strict=True)
        ]
    return rows


def _data_files(root) -> int:
    return len(list((root / "data").glob("chunk-*/file-*.parquet")))


@pytest.mark.parametrize("concatenate", [True, False])
def test_aggregate_twice(tmp_path, concatenate: bool) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    record_synthetic(a, num_episodes=3, steps=2, repo_id="local/a")
    record_synthetic(b, num_episodes=2, steps=2, seed=1, repo_id="local/b")
    ab = tmp_path / "ab"
    aggregate_dough_datasets(
        ["local/a", "local/b"], "local/ab", roots=[a, b], aggr_root=ab, concatenate=concatenate
    )
    assert all(c == rc and f == rf for c, f, rc, rf in _pointers(ab))
    # Packed: the five one-episode source files share one file; unpacked: each keeps its own.
    assert _data_files(a) + _data_files(b) == 5
    assert _data_files(ab) == (1 if concatenate else 5)
    # The merged dataset is itself a valid source for another merge (this fails without the repair).
    abb = tmp_path / "abb"
    aggregate_dough_datasets(["local/ab", "local/b"], "local/abb", roots=[ab, b], aggr_root=abb)
    ds = LeRobotDataset("local/abb", root=abb)
    assert ds.meta.total_episodes == 7
    assert ds[0][OBS_GOAL].shape[-1] > 0 and ds[len(ds) - 1][REWARD].numel() == 1
    assert repair_episode_file_pointers(abb) == 0  # already consistent


def test_unpacked_merge_keeps_every_frame_and_remaps_tasks(tmp_path) -> None:
    """The unpacked merge re-indexes with pyarrow: frames, images and task names must come out as recorded."""
    a, b = tmp_path / "a", tmp_path / "b"
    record_synthetic(a, num_episodes=3, steps=2, repo_id="local/a", tasks=("block", "triangle", "snail"))
    # b's task indices differ from a's for the same names: the merge must map them through the task names.
    record_synthetic(b, num_episodes=2, steps=3, seed=1, repo_id="local/b", tasks=("snail", "block"))
    ab = tmp_path / "ab"
    aggregate_dough_datasets(
        ["local/a", "local/b"], "local/ab", roots=[a, b], aggr_root=ab, concatenate=False
    )
    merged = LeRobotDataset("local/ab", root=ab)
    sources = [LeRobotDataset("local/a", root=a), LeRobotDataset("local/b", root=b)]
    assert merged.meta.total_episodes == 5 and len(merged) == sum(len(s) for s in sources)
    offset_frames = offset_episodes = 0
    for src in sources:
        for i in range(len(src)):
            x, y = src[i], merged[offset_frames + i]
            assert y["task"] == x["task"]
            assert int(y["episode_index"]) == int(x["episode_index"]) + offset_episodes
            assert int(y["index"]) == int(x["index"]) + offset_frames
            for key in (OBS_IMAGE, OBS_GOAL, REWARD, ACTION, OBS_STATE):
                assert torch.equal(y[key], x[key]), key
        offset_frames += len(src)
        offset_episodes += src.meta.total_episodes
    # The image column stays typed as an image (the HF features ride in the parquet schema metadata).
    first = next((ab / "data").glob("chunk-*/file-*.parquet"))
    assert (
        pq.read_schema(first).metadata
        == pq.read_schema(next((a / "data").glob("chunk-*/file-*.parquet"))).metadata
    )
