"""Episode-level, goal-stratified splits and the keyframe set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset

from lerobot_dough.dataset.splits import keyframe_set, load_splits, make_splits, num_test_episodes_for


def test_test_size_is_proportional() -> None:
    assert num_test_episodes_for(116) == 20
    assert num_test_episodes_for(300) == 20
    assert num_test_episodes_for(58) == 10
    assert num_test_episodes_for(3) == 1
    with pytest.raises(ValueError, match="at least 2"):
        num_test_episodes_for(1)


def test_splits_stratified_written_and_loaded(small_dataset: tuple[Path, list[dict]], tmp_path: Path) -> None:
    root, written = small_dataset
    ds = LeRobotDataset("local/dough_test", root=root)
    splits = make_splits(ds, num_test=5, seed=3, write=False)
    assert sorted(splits["train"] + splits["test"]) == list(range(10))
    assert len(splits["test"]) == 5
    tasks = {ep["index"]: ep["task"] for ep in written}
    assert sorted(tasks[e] for e in splits["test"]) == sorted({ep["task"] for ep in written})  # one per goal
    assert make_splits(ds, num_test=5, seed=3, write=False) == splits  # deterministic
    with pytest.raises(ValueError, match="num_test"):
        make_splits(ds, num_test=10, write=False)
    with pytest.raises(FileNotFoundError, match="make_splits"):
        load_splits(tmp_path)


def test_keyframe_set_crops(small_dataset: tuple[Path, list[dict]]) -> None:
    root, _ = small_dataset
    ds = LeRobotDataset("local/dough_test", root=root)
    kf = keyframe_set(ds, n_crops=3, seed=0, episodes=[0, 1])
    assert kf["observation.image"].shape == (2 * 4, 3, 128, 128)
    assert kf["is_crop"].tolist() == [False, True, True, True] * 2
    assert torch.equal(kf["index"][::4], torch.tensor([1, 5]))  # frame 1 of episodes 0 and 1 (4 frames each)
    # The originals are the stored frames; the crops differ and their labels moved into the crop frame.
    torch.testing.assert_close(kf["observation.image"][0], ds[1]["observation.image"])
    torch.testing.assert_close(kf["action"][0], ds[1]["action"])
    crop = kf["crop"][1]
    _top, left, h, w = crop.tolist()
    assert 0.8 * 0.75 <= h * w <= 1.0 + 1e-6
    expected_x = (ds[1]["action"][0].item() - left) / w
    assert np.isclose(kf["action"][1][0].item(), expected_x, atol=1e-5)
    assert torch.equal(kf["action"][1][2:], ds[1]["action"][2:])
    again = keyframe_set(ds, n_crops=3, seed=0, episodes=[0, 1])
    torch.testing.assert_close(again["observation.image"], kf["observation.image"])


def test_keyframe_set_defaults_to_test_split(small_dataset: tuple[Path, list[dict]]) -> None:
    root, _ = small_dataset
    ds = LeRobotDataset("local/dough_test", root=root)
    splits = make_splits(ds, seed=1)  # writes meta/dough_splits.json (2 of 10 episodes held out)
    assert load_splits(root)["test"] == splits["test"]
    kf = keyframe_set(ds, n_crops=1)
    assert sorted({int(ds.hf_dataset[int(i)]["episode_index"]) for i in kf["index"]}) == splits["test"]
