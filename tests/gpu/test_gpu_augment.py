"""The augmentation models on CUDA against the CPU: the conditional U-Net in float32 and under bf16 autocast
(``ModelAugConfig.bf16``), U_theta's prediction and training loss, U_psi's re-projection, and f_model's rollout.

Import needs: ``augment.unet`` is pure torch, so the U-Net test runs on a bare PyTorch image; the world model
needs OpenCV (``augment.imaging`` imports the reward pipeline); re-projection needs diffusers (DDPMScheduler);
the augmenter also needs LeRobot (``model_aug`` imports ``augment.episodes``, which reads LeRobot datasets).
"""

from __future__ import annotations

import contextlib
import copy

import numpy as np
import pytest
import torch

from lerobot_dough.augment.unet import ConditionalUNet, UNetConfig

pytestmark = pytest.mark.gpu

#: a tiny model family (as tests/augment's TINY): 32 px, two levels
TINY = {"image_size": 32, "base_channels": 8, "channel_mults": (1, 2)}


def _randomise_zero_init(module: torch.nn.Module, gen: torch.Generator, std: float = 0.05) -> None:
    """The U-Nets' conditioning layers start at zero (an unconditioned network): give every all-zero tensor small
    random values so that the comparisons also cover the conditioning path."""
    with torch.no_grad():
        for p in module.parameters():
            if not p.any():
                p.copy_(std * torch.randn(p.shape, generator=gen))


def _rel_rms(a: torch.Tensor, ref: torch.Tensor) -> float:
    a, ref = a.float().cpu(), ref.float().cpu()
    return float((a - ref).pow(2).mean().sqrt() / ref.pow(2).mean().sqrt().clamp_min(1e-12))


def _bf16(device: torch.device):
    return torch.autocast("cuda", dtype=torch.bfloat16) if device.type == "cuda" else contextlib.nullcontext()


def _scenes(size: int, n: int) -> np.ndarray:
    """(n, size, size, 3) uint8 dough-cell-like images: blue curtain, table, a green block of varying height
    and a grey gripper (colours the reward pipeline segments, as tests/augment/toy.py)."""
    out = np.empty((n, size, size, 3), np.uint8)
    table = round(0.75 * size)
    for i in range(n):
        img = out[i]
        img[:] = (40, 60, 170)
        img[table:] = (150, 140, 130)
        top = table - round((0.15 + 0.05 * i) * size)
        img[top:table, size // 3 : 2 * size // 3] = (60, 180, 70)
        gx = round((0.4 + 0.1 * i) * size)
        img[max(0, top - size // 4) : top, gx - 1 : gx + 2] = (90, 90, 90)
    return out


# --- pure torch: runs wherever PyTorch has CUDA -------------------------------------------------------------


def test_unet_on_cuda_matches_cpu_in_fp32_and_tracks_it_under_bf16_autocast(cuda, ieee_fp32) -> None:
    """U_theta's network (action + state conditioning, cond_scale 1000) at a small width."""
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    net = ConditionalUNet(
        UNetConfig(cond_dim=8, base_channels=16, channel_mults=(1, 2, 4), cond_scale=1000.0)
    )
    _randomise_zero_init(net, gen)
    net.eval()
    x = torch.rand((4, 3, 32, 32), generator=gen) * 2 - 1
    cond = torch.rand((4, 8), generator=gen)
    on_cuda = copy.deepcopy(net).to(cuda)
    with torch.inference_mode():
        ref = net(x, cond)
        out32 = on_cuda(x.to(cuda), cond.to(cuda))
        with _bf16(cuda):
            out16 = on_cuda(x.to(cuda), cond.to(cuda))
    assert out16.dtype == torch.bfloat16  # autocast really ran the convolutions in bf16
    # float32 on both: convolutions summed in another order, ~1e-6 relative
    torch.testing.assert_close(out32.cpu(), ref, rtol=1e-4, atol=1e-4 * float(ref.abs().max()))
    # bf16 keeps 8 mantissa bits (~0.4 % per rounding); a dozen conv / GroupNorm layers accumulate ~1-2 % RMS
    assert _rel_rms(out16, ref) < 0.05


# --- the world model: needs OpenCV ----------------------------------------------------------------------------


def test_world_model_prediction_and_loss_on_cuda_match_cpu(cuda, ieee_fp32) -> None:
    pytest.importorskip("cv2", reason="augment.imaging imports the reward pipeline, which needs OpenCV")
    from lerobot_dough.augment.imaging import to_model
    from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    # dough_weight > 0: the loss weights come from dough masks computed on the host, then moved to the device
    world = WorldModel(WorldModelConfig(**TINY, dough_weight=4.0))
    _randomise_zero_init(world, gen)
    scenes = _scenes(32, 4)
    image, next_image = to_model(scenes, 32), to_model(scenes[::-1].copy(), 32)
    action = torch.tensor(
        [[0.4, 0.6, 0.0, 0.2], [0.5, 0.7, 1.0, 0.0], [0.6, 0.5, -1.0, 1.0], [0.3, 0.65, 0.0, 0.5]]
    )
    state = action.flip(0).contiguous()
    on_cuda = copy.deepcopy(world).to(cuda)
    args_cuda = (image.to(cuda), action.to(cuda), state.to(cuda))

    with torch.inference_mode():  # prediction as ModelAugmenter.step makes it
        ref = world(image, action, state)
        out32 = on_cuda(*args_cuda)
        with _bf16(cuda):
            out16 = on_cuda(*args_cuda).float()
    torch.testing.assert_close(out32.cpu(), ref, rtol=1e-4, atol=1e-4)
    # residual model: judge the bf16 error against the predicted change, not against the whole image
    assert _rel_rms(out16.cpu() - image, ref - image) < 0.05

    # training: loss and gradients (train_models runs this on the device)
    loss = world.loss(image, action, state, next_image)
    loss.backward()
    loss_cuda = on_cuda.loss(*args_cuda, next_image.to(cuda))
    loss_cuda.backward()
    assert float(loss_cuda) == pytest.approx(float(loss), rel=1e-4)
    g_ref = torch.cat([p.grad.flatten() for p in world.parameters()])
    g_cuda = torch.cat([p.grad.flatten() for p in on_cuda.parameters()]).cpu()
    assert _rel_rms(g_cuda, g_ref) < 1e-3  # float32 both sides: reductions summed in another order


# --- U_psi: needs diffusers -------------------------------------------------------------------------------------


def test_reprojection_on_cuda_matches_cpu_with_the_same_noise(cuda, ieee_fp32) -> None:
    pytest.importorskip("cv2", reason="augment.imaging imports the reward pipeline, which needs OpenCV")
    pytest.importorskip("diffusers", reason="U_psi's schedule and reverse steps are diffusers' DDPMScheduler")
    from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
    from lerobot_dough.augment.imaging import to_model

    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    model = ReprojectionModel(DiffusionConfig(**TINY))
    _randomise_zero_init(model, gen)
    images = to_model(_scenes(32, 3), 32)
    keep = torch.zeros((3, 1, 32, 32))
    keep[..., 20:, :] = 1.0  # mask-preserving guidance: these pixels must end exactly as the input

    def run(device, bf16: bool) -> torch.Tensor:
        m = copy.deepcopy(model).to(device).eval()
        # the noise is drawn on the CPU generator and moved (diffusers does the same): both devices see it
        noise_gen = torch.Generator().manual_seed(7)
        ctx = _bf16(torch.device(device)) if bf16 else contextlib.nullcontext()
        with torch.inference_mode(), ctx:
            out = m.reproject(images.to(device), k=5, generator=noise_gen, keep_mask=keep.to(device))
        return out.float().cpu()

    ref = run("cpu", False)
    out32, out16 = run(cuda, False), run(cuda, True)
    kept = keep.expand_as(images).bool()
    for out in (ref, out32, out16):
        assert torch.equal(out[kept], images[kept])
    assert not torch.allclose(ref, images, atol=1e-3)  # the rest was re-projected
    torch.testing.assert_close(out32, ref, rtol=0, atol=1e-3)
    # bf16 noise predictions (~1 % off) enter x_{t-1} scaled by the small betas of the last K = 5 steps
    assert float((out16 - ref).abs().mean()) < 0.02 and float((out16 - ref).abs().max()) < 0.25


# --- f_model end to end: also needs LeRobot -------------------------------------------------------------------


def test_model_augmentation_rollout_with_bf16_on_cuda_tracks_the_cpu_rollout(cuda, ieee_fp32) -> None:
    """``ModelAugmenter.rollout`` (U_theta, dough mask, U_psi with K steps, kept detail at the dataset's 64 px)
    as ``lerobot-dough augment --device=cuda --bf16=true`` runs it, against the CPU (where bf16 is a no-op)."""
    pytest.importorskip("cv2", reason="augment.imaging imports the reward pipeline, which needs OpenCV")
    pytest.importorskip("diffusers", reason="U_psi's schedule and reverse steps are diffusers' DDPMScheduler")
    pytest.importorskip(
        "lerobot", reason="augment.model_aug imports augment.episodes, which reads LeRobot data"
    )
    from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
    from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
    from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(**TINY))
    diffusion = ReprojectionModel(DiffusionConfig(**TINY))
    _randomise_zero_init(world, gen)
    _randomise_zero_init(diffusion, gen)
    with torch.no_grad():  # an untrained U_theta: keep its predicted change small, so the scene stays a scene
        world.unet.out[-1].weight.mul_(0.1)
        world.unet.out[-1].bias.zero_()
    s0 = _scenes(64, 2)
    actions = [
        np.array([[0.5, 0.6, 0, 0.2], [0.45, 0.65, 0, 0.5], [0.5, 0.5, 0, 1.0]], np.float32),
        np.array([[0.4, 0.62, 1, 0.0], [0.4, 0.5, 1, 1.0]], np.float32),  # a shorter trajectory drops out
    ]
    states = [np.vstack([np.array([0.5, 0.3, 0, 1.0], np.float32), a[:-1]]) for a in actions]

    def run(device, bf16: bool) -> list[np.ndarray]:
        cfg = ModelAugConfig(k=4, reproject="outside_dough", bf16=bf16)
        aug = ModelAugmenter(copy.deepcopy(world), copy.deepcopy(diffusion), cfg, device=device)
        return aug.rollout(s0, actions, states, torch.Generator().manual_seed(3))

    ref = run("cpu", False)
    for a, b in zip(run("cpu", True), ref, strict=True):  # bf16 only switches CUDA autocast on
        np.testing.assert_array_equal(a, b)
    for bf16 in (False, True):
        out = run(cuda, bf16)
        for o, r in zip(out, ref, strict=True):
            assert o.shape == r.shape and o.dtype == np.uint8
            np.testing.assert_array_equal(o[0], r[0])  # s0 itself
            diff = np.abs(o[1:].astype(np.int16) - r[1:].astype(np.int16))
            # uint8 rounding and the dough mask (a colour threshold on the prediction) may flip a few edge
            # pixels between re-projected and kept; bf16 adds its ~1 % error in the models' outputs
            assert diff.mean() < (0.5 if not bf16 else 2.0), diff.mean()
            assert (diff > 24).mean() < (0.005 if not bf16 else 0.02)
