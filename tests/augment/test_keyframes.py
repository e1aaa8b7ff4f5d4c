"""The keyframe evaluation set: keyframes plus f_crop copies with their labels in the crop's coordinates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset

from lerobot_dough.augment.crop import CropParams, crop_goal, crop_images
from lerobot_dough.augment.keyframes import keyframe_set
from lerobot_dough.dataset.splits import load_splits, make_splits

from .toy import make_toy_dataset


def test_keyframe_set_crops_images_and_labels_with_one_window(toy_root: Path) -> None:
    ds = LeRobotDataset("local/toy", root=toy_root)
    kf = keyframe_set(ds, n_crops=3, seed=0, episodes=[0, 1], scale=(0.6, 0.9))
    assert kf["observation.image"].shape == (2 * 4, 3, 32, 32)
    assert kf["is_crop"].tolist() == [False, True, True, True] * 2
    row = int(kf["index"][0])
    assert torch.equal(
        kf["index"][::4], torch.tensor([row, row + 5])
    )  # frame 1 of episodes 0 and 1 (5 frames each)
    # The originals are the stored frames.
    item = ds[row]
    torch.testing.assert_close(kf["observation.image"][0], item["observation.image"])
    torch.testing.assert_close(kf["action"][0], item["action"])
    torch.testing.assert_close(kf["crop"][0], torch.tensor([0.0, 0.0, 1.0, 1.0]))
    for c in (1, 2, 3):
        top, left, h, w = kf["crop"][c].tolist()
        assert h == w and 0.6 - 1 / 32 <= h <= 0.9 + 1 / 32  # square, whole pixels
        params = CropParams(round(left * 32), round(top * 32), round(h * 32), 32)
        # the image is f_crop's crop of the stored frame, the labels go through the same window (unclamped)
        stored = (item["observation.image"].permute(1, 2, 0)[None]).numpy()
        torch.testing.assert_close(
            kf["observation.image"][c], torch.from_numpy(crop_images(stored, params)[0]).permute(2, 0, 1)
        )
        for key in ("action", "observation.state"):
            x, y = item[key][:2].tolist()
            np.testing.assert_allclose(kf[key][c][:2].numpy(), [(x - left) / w, (y - top) / h], atol=1e-5)
            assert torch.equal(kf[key][c][2:], item[key][2:])  # gamma and d are unchanged
        goal = crop_goal(item["observation.goal"].numpy(), params, "random")
        np.testing.assert_allclose(kf["observation.goal"][c].numpy(), goal, atol=1e-6)
        assert kf["observation.iou"][c] == kf["observation.iou"][0]
    assert not torch.equal(kf["crop"][1], kf["crop"][2])
    # seeded by its own generator: the same set again, and the global random state untouched
    state = torch.random.get_rng_state()
    again = keyframe_set(ds, n_crops=3, seed=0, episodes=[0, 1], scale=(0.6, 0.9))
    assert torch.equal(torch.random.get_rng_state(), state)
    torch.testing.assert_close(again["observation.image"], kf["observation.image"])
    with pytest.raises(ValueError, match="n_crops"):
        keyframe_set(ds, n_crops=-1)


def test_keyframe_set_defaults_to_test_split(tmp_path: Path) -> None:
    root = make_toy_dataset(tmp_path / "toy", episodes=4, steps=3, size=32)
    ds = LeRobotDataset("local/toy", root=root)
    splits = make_splits(ds, num_test=2, seed=1)  # writes meta/dough_splits.json
    assert load_splits(root)["test"] == splits["test"]
    kf = keyframe_set(ds, n_crops=1)
    assert sorted({int(ds.hf_dataset[int(i)]["episode_index"]) for i in kf["index"]}) == splits["test"]
