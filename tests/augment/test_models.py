"""U-Net family, U_theta and U_psi: shapes, parameter counts, training, DDPM re-projection via diffusers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from diffusers import DDPMScheduler
from lerobot.datasets import LeRobotDataset

from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.episodes import iter_episodes
from lerobot_dough.augment.imaging import carry_detail, mirror_batch, resize_input, resize_output, to_model
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter, palettes, snap_to_palette
from lerobot_dough.augment.train_models import TransitionSet
from lerobot_dough.augment.unet import ConditionalUNet, UNetConfig, count_parameters, widen_model
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

from .conftest import TINY


def test_default_sizes_match_the_thesis() -> None:
    world, diffusion = WorldModel(), ReprojectionModel()
    assert 3.5e6 <= count_parameters(world) <= 4.5e6  # "around 4M"
    assert 1.7e6 <= count_parameters(diffusion) <= 2.3e6  # "around 2M"
    assert diffusion.scheduler.config.num_train_timesteps == 200
    assert diffusion.scheduler.alphas_cumprod[-1] < 1e-3  # T = 200 still ends in (almost) pure noise


def test_unet_shapes_and_conditioning() -> None:
    torch.manual_seed(0)
    net = ConditionalUNet(UNetConfig(cond_dim=2, base_channels=8, channel_mults=(1, 2, 2)))
    x = torch.randn(3, 3, 32, 32)
    assert net(x, torch.rand(3, 2)).shape == (3, 3, 32, 32)
    for p in net.parameters():  # give the zero-initialised conditioning a say
        torch.nn.init.normal_(p, std=0.05)
    a, b = net(x, torch.zeros(3, 2)), net(x, torch.ones(3, 2))
    assert not torch.allclose(a, b)  # the conditioning scales the feature maps
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(1, 3, 30, 30), torch.rand(1, 2))
    with pytest.raises(ValueError, match="conditioning"):
        net(x, torch.rand(3, 5))


def test_world_model_is_identity_at_init_when_residual() -> None:
    world = WorldModel(WorldModelConfig(**TINY))
    torch.nn.init.zeros_(world.unet.out[-1].weight)
    torch.nn.init.zeros_(world.unet.out[-1].bias)
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    torch.testing.assert_close(world(x, torch.rand(2, 4), torch.rand(2, 4)), x)


def test_widening_keeps_the_function_and_lets_the_copies_learn_apart() -> None:
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(**TINY))
    for p in world.parameters():  # every weight non-trivial, the zero-initialised conditioning included
        torch.nn.init.normal_(p, std=0.1)
    wide = widen_model(world, 2, generator=torch.Generator().manual_seed(1))
    assert wide.config.base_channels == 16 and wide.unet.config.base_channels == 16
    assert wide.unet.stem.weight.shape == (16, 3, 3, 3) and count_parameters(wide) > count_parameters(world)
    x, a, s = torch.rand(4, 3, 32, 32) * 2 - 1, torch.rand(4, 4), torch.rand(4, 4)
    with torch.no_grad():
        torch.testing.assert_close(wide(x, a, s), world(x, a, s), atol=1e-5, rtol=1e-4)
    stem = wide.unet.stem.weight
    assert torch.equal(stem[0], stem[1])  # channel 0's two copies start equal ...
    loss = (wide(x, a, s) - x.flip(-1)).pow(2).mean()
    loss.backward()
    assert not torch.allclose(stem.grad[0], stem.grad[1])  # ... and get different gradients
    diffusion = ReprojectionModel(DiffusionConfig(**TINY))
    for p in diffusion.parameters():
        torch.nn.init.normal_(p, std=0.1)
    t = torch.tensor([0, 50, 100, 199])
    with torch.no_grad():
        torch.testing.assert_close(widen_model(diffusion, 3)(x, t), diffusion(x, t), atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="GroupNorm would go from 4 to 8 groups"):
        widen_model(WorldModel(WorldModelConfig(**{**TINY, "base_channels": 4})), 2)


@pytest.mark.parametrize("crop", [None, (0.7, 1.0)])
def test_training_reduces_the_dynamics_loss(toy_root, crop) -> None:
    torch.manual_seed(0)
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    data = TransitionSet.from_episodes(eps, 32)
    world = WorldModel(WorldModelConfig(**TINY, crop_scale=crop))
    opt = torch.optim.Adam(world.parameters(), lr=3e-3)
    idx = torch.arange(len(data))
    s, a, st, s2 = data.batch(idx, torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        before = float(world.loss(s, a, st, s2))
    for _ in range(60):
        loss = world.loss(s, a, st, s2, generator=gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        after = float(world.loss(s, a, st, s2))
    assert after < 0.6 * before


def test_training_reduces_the_diffusion_loss(toy_root) -> None:
    torch.manual_seed(0)
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    images = TransitionSet.from_episodes(eps, 32).frames(torch.arange(15), torch.device("cpu"))
    model = ReprojectionModel(DiffusionConfig(**TINY))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def evaluate() -> float:
        with torch.no_grad():
            return float(
                np.mean([float(model.loss(images, torch.Generator().manual_seed(i))) for i in range(4)])
            )

    before = evaluate()
    gen = torch.Generator().manual_seed(1)
    for _ in range(80):
        loss = model.loss(images, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert evaluate() < 0.7 * before


def test_reprojection_runs_k_reverse_steps_with_diffusers(monkeypatch) -> None:
    model = ReprojectionModel(DiffusionConfig(**TINY))
    calls: list[int] = []
    real_step = DDPMScheduler.step

    def spy(self, model_output, timestep, sample, **kw):
        calls.append(int(timestep))
        return real_step(self, model_output, timestep, sample, **kw)

    monkeypatch.setattr(DDPMScheduler, "step", spy)
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    out = model.reproject(x, k=7, generator=torch.Generator().manual_seed(0))
    assert calls == [6, 5, 4, 3, 2, 1, 0]
    assert out.shape == x.shape and out.abs().max() <= 1.0
    # mask-preserving guidance: masked pixels end exactly as the input
    keep = torch.zeros(2, 1, 32, 32)
    keep[:, :, 8:20, 4:30] = 1.0
    guided = model.reproject(x, k=5, generator=torch.Generator().manual_seed(0), keep_mask=keep)
    torch.testing.assert_close(guided[:, :, 8:20, 4:30], x[:, :, 8:20, 4:30])
    assert not torch.allclose(guided, x)
    with pytest.raises(ValueError, match="K"):
        model.reproject(x, k=500)


def test_unroll_windows_stay_inside_one_episode(toy_root) -> None:
    """Every window holds k consecutive transitions of its own episode; steps past the episode's end are
    invalid and repeat its terminal frame instead of reaching into the next episode."""
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    data = TransitionSet.from_episodes(eps, 32)
    k = 3
    frames, actions, states, valid = data.windows(torch.arange(len(data)), k, torch.device("cpu"))
    assert frames.shape == (len(data), k + 1, 3, 32, 32) and actions.shape == (len(data), k, 4)
    i = 0
    for ep in eps:
        true = ((to_model(ep.images, 32) + 1.0) * 127.5).round() / 127.5 - 1.0
        n = ep.length - 1  # transitions of the episode
        for t in range(n):
            steps = min(k, n - t)
            assert valid[i].tolist() == [True] * steps + [False] * (k - steps)
            torch.testing.assert_close(frames[i], true[[min(t + j, n) for j in range(k + 1)]])
            torch.testing.assert_close(actions[i, :steps], torch.as_tensor(ep.actions[t : t + steps]))
            torch.testing.assert_close(states[i, :steps], torch.as_tensor(ep.states[t : t + steps]))
            i += 1
    assert i == len(data)
    with pytest.raises(ValueError, match="unroll_steps"):
        data.windows(torch.arange(2), 0, torch.device("cpu"))


@pytest.mark.parametrize("detach", [False, True])
def test_unrolled_loss_feeds_the_model_its_own_predictions(toy_root, monkeypatch, detach) -> None:
    torch.manual_seed(0)
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    data = TransitionSet.from_episodes(eps, 32)
    world = WorldModel(WorldModelConfig(**TINY))
    for p in world.parameters():  # a model that changes the image, so predictions differ from the truth
        torch.nn.init.normal_(p, std=0.05)
    frames, actions, states, valid = data.windows(torch.tensor([0, 3]), 2, torch.device("cpu"))
    assert valid.tolist() == [[True, True], [True, False]]  # transition 3 is the last of episode 0
    calls: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    real_forward = WorldModel.forward

    def spy(self, image, action, state=None):
        out = real_forward(self, image, action, state)
        calls.append((image, action, out))
        return out

    monkeypatch.setattr(WorldModel, "forward", spy)
    loss = world.unrolled_loss(frames, actions, states, valid, detach=detach)
    assert len(calls) == 2
    torch.testing.assert_close(calls[0][0], frames[:, 0])  # step 1 starts from the true s_t ...
    torch.testing.assert_close(calls[1][0], calls[0][2].clamp(-1, 1))  # ... step 2 from the prediction
    torch.testing.assert_close(calls[1][1], actions[:, 1])
    assert calls[1][0].requires_grad is not detach  # push-forward: no gradient into the earlier step
    # the loss averages every valid step; the invalid second step of window 1 does not count
    pred1, pred2 = calls[0][2], calls[1][2]
    expected = torch.cat(
        [(pred1 - frames[:, 1]).pow(2).flatten(), (pred2[0] - frames[0, 2]).pow(2).flatten()]
    ).mean()
    # Means of thousands of float32 squares, summed in an order that depends on the vector width and the
    # thread count: equal to a few ulp, not bit for bit.
    torch.testing.assert_close(loss, expected, rtol=1e-5, atol=1e-7)
    monkeypatch.setattr(WorldModel, "forward", real_forward)
    one = torch.ones(2, 1, dtype=torch.bool)
    with torch.no_grad():  # k = 1 is the one-step loss
        torch.testing.assert_close(
            world.unrolled_loss(frames[:, :2], actions[:, :1], states[:, :1], one),
            world.loss(frames[:, 0], actions[:, 0], states[:, 0], frames[:, 1]),
            rtol=1e-5,
            atol=1e-7,
        )


def test_snapping_keeps_a_rollout_in_the_colours_of_s0(toy_root) -> None:
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    s0 = to_model(eps[0].images[:1], 32)
    (pal,) = palettes(s0, 1)
    assert len(pal) == torch.unique(s0[0].flatten(1), dim=1).shape[1]  # bin 1: every distinct colour of s_0
    hazy = (0.6 * s0 + 0.4 * s0.roll(5, dims=-1)).clamp(-1, 1)  # a blur of s_0's colours
    snapped = snap_to_palette(hazy, [pal])
    colours = {tuple(c) for c in pal.tolist()}
    assert {tuple(c) for c in snapped[0].flatten(1).T.tolist()} <= colours
    # The reference distances are exact (cdist's default matrix-product route is off by up to ~5e-4 near 0,
    # differently on every CPU's BLAS); both sides then differ only in float rounding of a 3-term sum.
    far = (
        torch.cdist(hazy[0].flatten(1).T, pal, compute_mode="donot_use_mm_for_euclid_dist").min(dim=1).values
    )
    near = (snapped - hazy)[0].flatten(1).norm(dim=0)
    torch.testing.assert_close(
        near, far, rtol=1e-5, atol=1e-6
    )  # each pixel moved to its nearest palette colour
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(**TINY))
    for p in world.parameters():
        torch.nn.init.normal_(p, std=0.05)
    aug = ModelAugmenter(world, None, ModelAugConfig(reproject="none", snap=True, snap_bin=1))
    (pred,) = aug.rollout(eps[0].images[:1], [eps[0].actions], [eps[0].states])
    assert len(pred) == eps[0].length
    rolled = to_model(pred[1:], 32)
    assert {tuple(c) for c in rolled.permute(0, 2, 3, 1).reshape(-1, 3).tolist()} <= colours


def test_snapping_picks_the_exact_nearest_colour_of_near_ties() -> None:
    # Pairs of palette colours 1e-3 apart, each pixel 0.4e-3 from the first and 0.6e-3 from the second: a
    # distance computed through a matrix product (|x|^2 + |y|^2 - 2 x.y) is off by more than the gap, by an
    # amount that depends on the CPU's BLAS kernels, and sends some pixels to the wrong colour.
    g = torch.Generator().manual_seed(0)
    n = 4096
    first = torch.randint(0, 256, (n, 3), generator=g).float() / 127.5 - 1
    step = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=1) * 1e-3
    pal = torch.cat([first, first + step])
    pixels = (first + 0.4 * step).T.reshape(1, 3, 64, 64)
    snapped = snap_to_palette(pixels, [pal])
    torch.testing.assert_close(snapped, first.T.reshape(1, 3, 64, 64), rtol=0, atol=0)


def test_mirroring_flips_the_chosen_samples_and_maps_their_actions() -> None:
    frames = torch.rand(3, 2, 3, 8, 8) * 2 - 1  # (B, k + 1, 3, h, w)
    actions = torch.tensor([[[0.2, 0.3, 1.0, 0.5]], [[0.7, 0.4, -1.0, 0.1]], [[0.9, 0.6, 0.0, 1.0]]])
    flip = torch.tensor([True, False, True])
    out, (acts,) = mirror_batch(frames, [actions], flip)
    torch.testing.assert_close(out[0], frames[0].flip(-1))
    torch.testing.assert_close(out[1], frames[1])
    torch.testing.assert_close(out[2, :, :, :, 0], frames[2, :, :, :, -1])
    expected = torch.tensor([[[0.8, 0.3, -1.0, 0.5]], [[0.7, 0.4, -1.0, 0.1]], [[0.1, 0.6, 0.0, 1.0]]])
    torch.testing.assert_close(acts, expected)
    again, (back,) = mirror_batch(out, [acts], flip)
    torch.testing.assert_close(again, frames)
    torch.testing.assert_close(back, actions)


def test_kept_detail_changes_only_what_the_model_changes() -> None:
    torch.manual_seed(0)
    full = (torch.rand(1, 3, 32, 32) > 0.5).float() * 2 - 1  # sharp everywhere: a shrink-enlarge blurs it all
    small = resize_input(full, 16)
    pred = small.clone()
    pred[..., 2:6, 2:6] = 0.9  # the model changes one corner block
    out = carry_detail(full, small, pred, tol=0.1)
    changed = (resize_output(pred, 32) - resize_output(small, 32)).abs().amax(1, keepdim=True) >= 0.1
    assert 0 < changed.float().mean() < 0.2
    moved, kept = changed.expand_as(out), ~changed.expand_as(out)
    torch.testing.assert_close(out[moved], resize_output(pred, 32).clamp(-1, 1)[moved])
    assert (out - full)[kept].abs().max() < 0.1  # s_0's own pixels, plus the model's small changes
    torch.testing.assert_close(out[..., 16:, 16:], full[..., 16:, 16:])  # far from the block: exactly s_0
    assert (resize_output(small, 32) - full).abs().mean() > 0.3  # what enlarging alone would have given


@pytest.mark.parametrize("keep_detail", [True, False])
def test_a_still_rollout_keeps_s0_only_with_kept_detail(toy_root, keep_detail) -> None:
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    world = WorldModel(WorldModelConfig(**{**TINY, "image_size": 16}))  # half the toy's 32 px
    torch.nn.init.zeros_(world.unet.out[-1].weight)  # residual and zero output: predicts "nothing moves"
    torch.nn.init.zeros_(world.unet.out[-1].bias)
    aug = ModelAugmenter(world, None, ModelAugConfig(reproject="none", keep_detail=keep_detail))
    ep = eps[0]
    (pred,) = aug.rollout(ep.images[:1], [ep.actions], [ep.states])
    one = aug.one_step(ep.images[:-1], ep.actions[:-1], ep.states[:-1])
    assert pred.shape == ep.images.shape and one.shape == ep.images[1:].shape
    still = np.repeat(ep.images[:1], ep.length, axis=0)
    if keep_detail:  # every image is s_0 to the grey level, at full resolution
        np.testing.assert_array_equal(pred, still)
        np.testing.assert_array_equal(one, ep.images[:-1])
    else:  # each step goes through 16 px: s_0's edges blur
        assert np.abs(pred[1:].astype(int) - still[1:]).mean() > 1.0
