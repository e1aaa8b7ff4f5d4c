"""Bulk import of offline-RL arrays: the same LeRobotDataset v3 as frame-by-frame ``add_frame``, in one call."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import ACTION, DONE, OBS_STATE, REWARD, TRUNCATED
from lerobot_dough.dataset.arrays import dataset_from_arrays, episode_bounds
from lerobot_dough.utils.errors import DoughUserError


def _arrays(n: int = 23, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    terminals[6] = True  # episode 0 ends for real at frame 6
    timeouts[15] = True  # episode 1 is cut at frame 15; episode 2 runs to the end
    return {
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "actions": rng.uniform(-2, 2, size=(n, 1)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": terminals,
        "timeouts": timeouts,
    }


def _columns(ds: LeRobotDataset) -> dict[str, np.ndarray]:
    keys = [OBS_STATE, ACTION, REWARD, DONE, TRUNCATED, "episode_index", "frame_index", "index", "timestamp"]
    cols = ds.hf_dataset.select_columns(keys).with_format("numpy")[:]
    return {k: np.asarray(cols[k]) for k in keys}


def test_imported_dataset_equals_the_add_frame_one(tmp_path: Path) -> None:
    a = _arrays()
    bulk = dataset_from_arrays("test/bulk", tmp_path / "bulk", **a, fps=20, progress=False)

    # The same data through LeRobot's own per-frame API.
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (3,), "names": ["s0", "s1", "s2"]},
        ACTION: {"dtype": "float32", "shape": (1,), "names": ["a0"]},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
        TRUNCATED: {"dtype": "bool", "shape": (1,), "names": None},
    }
    ref = LeRobotDataset.create(
        "test/ref", fps=20, root=tmp_path / "ref", features=features, use_videos=False
    )
    for start, end in [(0, 7), (7, 16), (16, 23)]:
        for t in range(start, end):
            ref.add_frame(
                {
                    OBS_STATE: a["observations"][t],
                    ACTION: a["actions"][t],
                    REWARD: a["rewards"][t : t + 1],
                    # LeRobot's convention: done = terminated or truncated, on an episode's last row.
                    DONE: np.array([t == end - 1]),
                    TRUNCATED: np.array([t == end - 1 and not a["terminals"][t]]),
                    "task": "offline",
                }
            )
        ref.save_episode()
    ref.finalize()
    ref = LeRobotDataset("test/ref", root=tmp_path / "ref")

    assert bulk.meta.total_episodes == ref.meta.total_episodes == 3
    assert bulk.meta.total_frames == ref.meta.total_frames == 23
    assert bulk.meta.features == ref.meta.features
    got, want = _columns(bulk), _columns(ref)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for key in (OBS_STATE, ACTION, REWARD):
        for stat in ("mean", "std", "min", "max"):
            np.testing.assert_allclose(bulk.meta.stats[key][stat], ref.meta.stats[key][stat], rtol=1e-6)
    # Every episode ends done; the timeout and the end of the arrays are time limits, the terminal is not.
    assert np.flatnonzero(got[DONE].reshape(-1)).tolist() == [6, 15, 22]
    assert np.flatnonzero(got[TRUNCATED].reshape(-1)).tolist() == [15, 22]
    assert got["episode_index"].tolist() == [0] * 7 + [1] * 9 + [2] * 7


def test_episode_index_column_gives_the_episodes() -> None:
    idx = np.array([4, 4, 4, 9, 9, 2])
    assert episode_bounds(6, episode_index=idx) == [(0, 3), (3, 5), (5, 6)]
    with pytest.raises(DoughUserError, match="one run per value"):
        episode_bounds(4, episode_index=np.array([0, 1, 0, 1]))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"actions": np.zeros((5, 1))}, r"actions must have shape \(N, dim\) with N = 23"),
        ({"observations": np.full((23, 3), np.nan)}, "observations must hold finite numbers"),
        ({"terminals": np.zeros(3, bool)}, "terminals must have N = 23 entries"),
        ({"state_names": ["x"]}, "--state_names names 1 dimensions, the arrays have 3"),
    ],
)
def test_bad_arrays_are_named(change: dict, message: str, tmp_path: Path) -> None:
    with pytest.raises(DoughUserError, match=message):
        dataset_from_arrays("test/bad", tmp_path / "bad", **{**_arrays(), **change}, progress=False)
    assert not (tmp_path / "bad").exists()  # nothing half-written


def test_an_existing_folder_is_never_overwritten(tmp_path: Path) -> None:
    root = tmp_path / "mine"
    root.mkdir()
    (root / "keep.txt").write_text("user data")
    with pytest.raises(DoughUserError, match="already exists"):
        dataset_from_arrays("test/mine", root, **_arrays(), progress=False)
    assert (root / "keep.txt").read_text() == "user data"
