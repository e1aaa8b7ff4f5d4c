"""Table 6.1 metrics, the held-out split the world models use, the dough-weighted dynamics loss, and a briefly
trained world model against the no-change baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lerobot_dough.augment.episodes import iter_episodes
from lerobot_dough.augment.evaluate_model import (
    STATIC_IOU,
    evaluate_rollouts,
    reference_predictions,
    summarise,
    trajectory_metrics,
)
from lerobot_dough.augment.imaging import to_model, to_uint8
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.train_models import TrainWorldModelConfig, TransitionSet, split_episodes
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.splits import SPLITS_FILE
from lerobot_dough.reward import dough_mask, iou

from .conftest import TINY
from .toy import make_toy_dataset, render

SIZE = 128
#: optimiser steps of the toy world model (a few seconds on a CI core)
TOY_STEPS = 200


def _block(width: float) -> np.ndarray:
    """Column heights of a centred block ``width`` of the image wide and 0.2 of the image high."""
    cols = (np.arange(64) + 0.5) / 64
    return np.where(np.abs(cols - 0.5) < width / 2, 0.2, 0.0)


def _scene(width: float) -> np.ndarray:
    return render(_block(width), np.array([0.1, 0.2]), SIZE)


def test_metrics_of_a_perfect_and_a_frozen_prediction() -> None:
    true = np.stack([_scene(0.3), _scene(0.3), _scene(0.2), _scene(0.2)])
    perfect = trajectory_metrics(true, true)
    np.testing.assert_allclose(perfect["ious"], 1.0)
    assert perfect["area_ratio"] == pytest.approx(1.0)
    assert perfect["light_drift"] == pytest.approx(0.0)
    assert perfect["static_change"] == [0.0]  # only t=2 -> 3 is a static step (t=0 -> 1 is s_0 itself)
    frozen = trajectory_metrics(true, np.repeat(true[:1], 4, axis=0))
    m = [dough_mask(im) for im in true]
    np.testing.assert_allclose(frozen["ious"], [iou(m[0], x) for x in m[1:]])
    assert frozen["area_ratio"] == pytest.approx(m[0].sum() / m[3].sum())
    assert iou(m[2], m[3]) >= STATIC_IOU > iou(m[1], m[2])


def test_metrics_detect_drift_and_change_without_cause() -> None:
    true = np.stack([_scene(0.3)] * 4)
    pred = true.copy()
    pred[2:] = _scene(0.2)  # the dough shrinks although nothing touched it
    brighter = pred.copy()
    for img in brighter:  # light everything but the dough up by 20 grey levels
        img[~dough_mask(img)] += 20
    res = trajectory_metrics(true, brighter)
    assert res["area_ratio"] < 0.8
    assert res["light_drift"] == pytest.approx(20.0, abs=1.0)
    assert res["static_change"][0] > 0.2 and res["static_change"][1] == pytest.approx(0.0)
    table = summarise([res, trajectory_metrics(true, true)])
    assert table["states"] == 6 and table["trajectories"] == 2 and table["static_steps"] == 4
    assert table["last"]["min"] < table["last"]["max"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="aligned"):
        trajectory_metrics(true, true[:2])


@pytest.mark.parametrize("task", ["dent", "snail", "merge"])
def test_the_trip_through_the_model_size_keeps_the_dough_mask(task: str) -> None:
    """A simulator start (128 px) sent to 64 px and back keeps its dough mask: the bicubic enlarging does not
    grow it by 5 % (bilinear enlarging grows the dent start's by 6.8 %)."""
    from lerobot_dough.envs.dough_env import DoughEnv

    image = DoughEnv(task=task, fidelity="fast").reset(seed=0)[0]["pixels"]
    back = to_uint8(to_model(image[None], 64), image.shape[0])[0]
    before, after = dough_mask(image), dough_mask(back)
    assert iou(before, after) > 0.94
    assert 1.0 < after.sum() / before.sum() < 1.05


def test_split_prefers_explicit_then_the_datasets_split_file(tmp_path) -> None:
    cfg = TrainWorldModelConfig()
    train, test, source = split_episodes(6, cfg, tmp_path)
    assert source.startswith("seeded") and len(test) == 1 and sorted(train + test) == list(range(6))
    (tmp_path / "meta").mkdir()
    (tmp_path / SPLITS_FILE).write_text(json.dumps({"train": [0, 1, 3, 5], "test": [2, 4]}))
    assert split_episodes(6, cfg, tmp_path) == ([0, 1, 3, 5], [2, 4], SPLITS_FILE)
    cfg.test_episodes = [5]
    assert split_episodes(6, cfg, tmp_path) == ([0, 1, 2, 3, 4], [5], "--test_episodes")
    cfg.test_episodes = None
    with pytest.raises(ValueError, match="out of range"):
        split_episodes(4, cfg, tmp_path)


def test_dough_weight_scales_the_error_on_dough_pixels() -> None:
    """With an identity model (residual, zero output layer) the loss is the plain error between s and s';
    up-weighting the dough must raise an error that sits on the dough and lower one that sits elsewhere."""
    base = torch.from_numpy(_scene(0.3)[None]).permute(0, 3, 1, 2).float() / 127.5 - 1.0
    base = torch.nn.functional.interpolate(base, size=(32, 32), mode="area")
    dough = torch.from_numpy(dough_mask(((base[0].permute(1, 2, 0) + 1) * 127.5).round().byte().numpy()))
    assert 0 < dough.float().mean() < 0.2
    on_dough, off_dough = base.clone(), base.clone()
    on_dough[:, :, dough] += 0.5
    off_dough[:, :, 2:6, 2:6] += 0.5  # a corner of the curtain, far from the dough
    a = torch.rand(1, 4)

    def loss(weight: float, target: torch.Tensor) -> float:
        world = WorldModel(WorldModelConfig(**TINY, dough_weight=weight, dough_dilate=0))
        torch.nn.init.zeros_(world.unet.out[-1].weight)
        torch.nn.init.zeros_(world.unet.out[-1].bias)
        with torch.no_grad():
            return float(world.loss(base, a, a, target))

    assert loss(10.0, on_dough) > 3.0 * loss(0.0, on_dough)
    assert loss(10.0, off_dough) < 0.7 * loss(0.0, off_dough)


def test_a_briefly_trained_world_model_beats_no_change(tmp_path) -> None:
    """A toy cell whose press plate spans the image flattens the dough to the plate's height at every step;
    a U_theta trained for a few hundred steps (one-step, then unrolled) must predict held-out trajectories from
    s_0 and their actions better than the no-change (copy) row."""
    root = make_toy_dataset(tmp_path / "src", episodes=12, steps=4, size=32, seed=1, tool=0.5)
    eps = list(iter_episodes(load_dough_dataset("local/toy", root=root)))
    train, test = eps[:10], eps[10:]
    data = TransitionSet.from_episodes(train, 32)
    torch.manual_seed(0)
    world = WorldModel(
        WorldModelConfig(image_size=32, base_channels=8, channel_mults=(1, 2, 2, 2), dough_weight=10)
    )
    opt = torch.optim.Adam(world.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    for step in range(TOY_STEPS):
        idx = torch.randint(0, len(data), (16,), generator=gen)
        frames, a, st, valid = data.windows(idx, 1 if step < TOY_STEPS // 2 else 2, torch.device("cpu"))
        loss = world.unrolled_loss(frames, a, st, valid)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model = evaluate_rollouts(ModelAugmenter(world, None, ModelAugConfig(reproject="none")), test)
    copy = summarise([trajectory_metrics(ep.images, reference_predictions("copy", ep, 32)) for ep in test])
    assert copy["all"]["mean"] < 0.8  # the toy dough does change
    assert model["all"]["mean"] > copy["all"]["mean"] + 0.1
    assert model["last"]["mean"] > copy["last"]["mean"] + 0.1
