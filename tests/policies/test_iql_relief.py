"""The dough relief input (``relief_input``): the reward mask's reading of the image, in the goal's units,
kept in the replay buffer, and the same loss whether the features are cached or computed from images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from iql_data import SMALL, encoder_file
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_dough.constants import (
    DOUGH_HSV_HIGH,
    DOUGH_HSV_LOW,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_RELIEF,
    POLICY_IMAGE_SIZE,
)
from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.relief import (
    RELIEF_DIM,
    RELIEF_SAMPLES,
    RELIEF_WINDOW,
    centred,
    image_relief,
    relief_observation,
)
from lerobot_dough.reward.goals import make_goal, rasterize_goal, relief_from_mask
from lerobot_dough.training.data import FastDatasetConfig
from lerobot_dough.training.fast_train import FastTrainConfig, build_buffer
from lerobot_dough.training.replay_buffer import ReplayBuffer


def _as_tensor(images: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).float() / 255.0


def test_relief_of_a_goal_drawn_in_dough_colour_is_that_goal() -> None:
    size = POLICY_IMAGE_SIZE
    # The middle of the mask's HSV range, as RGB.
    hsv = np.uint8([[[(lo + hi) // 2 for lo, hi in zip(DOUGH_HSV_LOW, DOUGH_HSV_HIGH, strict=True)]]])
    dough = tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])
    images = []
    goals = [make_goal("block", x_offset=-0.15), make_goal("snail", x_offset=0.1)]
    for goal in goals:
        image = np.full((size, size, 3), (30, 40, 150), dtype=np.uint8)  # blue curtain
        image[rasterize_goal(goal, size, size)] = dough
        images.append(image)
    relief = image_relief(_as_tensor(images))
    assert relief.shape == (2, GOAL_WIDTH) and relief.dtype == torch.float32
    for got, goal in zip(relief.numpy(), goals, strict=True):
        raster = rasterize_goal(goal, size, size)
        np.testing.assert_array_equal(got, relief_from_mask(raster))
        # The goal's own heights, up to the raster's rows and the mask's opening of thin tips (snail's head).
        assert np.abs(got - goal).max() <= 3.0 / size
        assert np.abs(got - goal).mean() <= 0.5 / size


def test_relief_follows_the_dough_of_a_simulated_frame() -> None:
    from lerobot_dough.envs.dough_env import DoughEnv

    env = DoughEnv(task="place_r", action_mode="absolute", render_mode=None, fidelity="fast")
    obs, _ = env.reset(seed=0)
    before = image_relief(_as_tensor([obs["pixels"]]))[0]
    env.close()
    columns = torch.nonzero(before > 0).squeeze(1)
    # The start block: one contiguous run of columns, about as wide and high as the goal block.
    assert columns.numel() > 0.15 * GOAL_WIDTH
    assert int(columns[-1] - columns[0]) + 1 == columns.numel()
    assert 0.1 < float(before.max()) < 0.3
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        image_relief(torch.zeros(3, 8, 8))


def test_the_window_follows_the_gripper() -> None:
    width = GOAL_WIDTH
    relief = torch.zeros(1, width)
    relief[0, 40:60] = torch.linspace(0.05, 0.2, 20)
    at = centred(relief, torch.tensor([(50 + 0.5) / width]))[0]
    middle = (RELIEF_SAMPLES - 1) / 2
    spacing = RELIEF_WINDOW * width / (RELIEF_SAMPLES - 1)  # columns between samples
    # Column 50 lies at the window's centre, so the ramp's top (column 59) 9 columns right of it.
    assert at.shape == (RELIEF_SAMPLES,)
    assert abs(int(torch.argmax(at)) - (middle + 9 / spacing)) <= 1.0
    # The same dough next to the gripper, 20 columns further right, reads the same.
    moved = torch.roll(relief, 20, dims=1)
    torch.testing.assert_close(centred(moved, torch.tensor([(70 + 0.5) / width]))[0], at, atol=1e-6, rtol=0)
    # Beyond the image the window reads 0; the area it covers keeps its sum (up to the sample spacing).
    edge = centred(torch.ones(1, width), torch.tensor([0.0]))[0]
    centre = RELIEF_SAMPLES // 2
    assert torch.all(edge[: centre - 2] == 0) and torch.all(edge[centre + 2 :] == 1)
    assert abs(float(at.sum()) * spacing - float(relief.sum())) < 0.05 * float(relief.sum())


@pytest.mark.parametrize("frame", ["image", "gripper", None])
def test_relief_is_kept_in_the_buffer_and_gives_the_image_training_loss(
    dent_data: Path, tmp_path: Path, frame: str | None
) -> None:
    relief_input = frame is not None
    enc = encoder_file(tmp_path / "enc.safetensors")
    meta = LeRobotDataset("test/dent", root=dent_data).meta
    cfg = IQLConfig(
        device="cpu",
        pretrained_encoder_path=str(enc),
        freeze_encoder=True,
        random_shift_pad=0,
        relief_input=relief_input,
        relief_frame=frame or "image",
        **SMALL,
    )
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    ds = LeRobotDataset("test/dent", root=dent_data)
    images = ReplayBuffer.from_dataset(ds, policy._input_keys(), pre, "cpu")
    train_cfg = FastTrainConfig(
        dataset=FastDatasetConfig(repo_id="test/dent", root=str(dent_data)),
        policy=cfg,
        output_dir=str(tmp_path / "x"),
        feature_views=1,
    )
    cached = build_buffer(train_cfg, ds, policy, pre, torch.device("cpu"))
    if relief_input:
        assert set(cached.obs) == {"observation.state", OBS_RELIEF}
        relief = images.obs[OBS_RELIEF]
        assert relief.shape == (len(images), RELIEF_DIM)
        torch.testing.assert_close(cached.obs[OBS_RELIEF], relief)
        # What the pre-processor added is the relief of the raw frames (around their raw gripper x).
        frames = [ds[i] for i in range(len(ds))]
        expected = relief_observation(
            torch.stack([f["observation.image"] for f in frames]),
            torch.stack([f["observation.state"] for f in frames]),
            torch.stack([f[OBS_GOAL] for f in frames]),
            frame,
        )
        torch.testing.assert_close(relief, expected)
        # Dough and goal both show in every frame's window, and the dent changes the dough's.
        half = RELIEF_SAMPLES
        assert (relief[:, :half] > 0).any(dim=1).all() and (relief[:, half:] > 0).any(dim=1).all()
        assert not torch.equal(relief[0, :half], relief[3, :half])
    else:
        assert set(cached.obs) == {"observation.state"}
        assert OBS_RELIEF not in images.obs

    idx = torch.tensor([0, 3, 5, 6, 9, 13, 20, 2])
    losses = []
    for buffer in (images, cached):
        torch.manual_seed(0)
        loss, metrics = policy.compute_loss(*buffer.batch(idx), update_reward_bound=False)
        losses.append(torch.cat([loss[None], torch.stack(list(metrics.values()))]))
    torch.testing.assert_close(losses[0], losses[1], rtol=1e-4, atol=1e-5)


def test_relief_input_needs_an_image_and_a_goal(dent_data: Path) -> None:
    meta = LeRobotDataset("test/dent", root=dent_data).meta
    features = {k: v for k, v in meta.features.items() if k != OBS_GOAL}
    meta.info.features = features
    with pytest.raises(ValueError, match=r"relief_input .* needs 'observation.image' and 'observation.goal'"):
        make_policy(IQLConfig(device="cpu", relief_input=True, **SMALL), ds_meta=meta)
    with pytest.raises(ValueError, match="relief_frame must be one of"):
        IQLConfig(relief_frame="world")
