"""Aggregating recorder-written datasets, and aggregating the result again (LeRobot's pointer bug repaired)."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
from conftest import record_synthetic
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_dough.constants import OBS_GOAL, REWARD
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
