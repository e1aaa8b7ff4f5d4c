"""The IQL training step on CUDA against the CPU.

``lerobot-dough train --policy.device=cuda`` runs the eager step with the fused Adam kernel, or with
``--compile=true`` the ``torch.compile``d functional step with Adam written out on device-side step counts
(``capturable``), optionally with CUDA graphs (``--compile_mode=reduce-overhead``). Each is compared with the
eager CPU step on the same initial weights and batches, and the torch-only pieces (image encoder, random shifts,
written-out Adam) on their own.

Import needs: the package's ``__init__`` imports LeRobot (``IQLConfig`` is a LeRobot ``PreTrainedConfig``), so
every ``lerobot_dough.policies.iql`` module needs LeRobot; the training-step tests skip without it.
``encoder.py`` itself imports only torch: without LeRobot it is loaded from its file. ``lerobot_dough.training``
imports nothing in its ``__init__``, so ``training.adam`` (torch only) imports as it is. Their tests also run on
a bare PyTorch image.
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
from pathlib import Path
from types import ModuleType

import pytest
import torch
import torch.nn.functional as F

import lerobot_dough
from lerobot_dough.constants import ACTION, GAMMA_INDEX, OBS_GOAL, OBS_IMAGE, OBS_STATE

pytestmark = pytest.mark.gpu

STEPS = 3


def _torch_only_module(name: str) -> ModuleType:
    """``lerobot_dough.policies.iql.<name>`` for a module that imports only torch; where the package cannot be
    imported (its ``__init__`` needs LeRobot), the file itself under a private name."""
    try:
        return importlib.import_module(f"lerobot_dough.policies.iql.{name}")
    except ImportError:
        path = Path(lerobot_dough.__file__).parent / "policies" / "iql" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"_gpu_tests_iql_{name}", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module


# --- torch-only pieces --------------------------------------------------------------------------------------


def test_goal_conditioned_encoder_forward_and_backward_on_cuda_match_cpu(cuda, ieee_fp32) -> None:
    enc_module = _torch_only_module("encoder")
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    encoder = enc_module.GoalConditionedEncoder(
        (3, 32, 32), goal_dim=8, feature_dim=16, channels=(8, 8, 16, 16), goal_hidden_dim=32
    )
    with torch.no_grad():  # the FiLM layer starts at zero (identity modulation): give the goal path weights
        encoder.film[-1].weight.normal_(0.0, 0.05, generator=gen)
        encoder.film[-1].bias.normal_(0.0, 0.05, generator=gen)
    image = torch.rand((6, 3, 32, 32), generator=gen)
    goal = torch.rand((6, 8), generator=gen)
    weight = torch.randn((6, 16), generator=gen)

    def run(device) -> tuple[torch.Tensor, list[torch.Tensor]]:
        net = copy.deepcopy(encoder).to(device)
        out = net(image.to(device), goal.to(device))
        (out * weight.to(device)).sum().backward()
        return out.detach().cpu(), [p.grad.cpu() for p in net.parameters()]

    ref, ref_grads = run("cpu")
    out, grads = run(cuda)
    # float32 on both (no TF32): convolutions and reductions summed in another order, ~1e-6 relative
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-5)
    for g, r in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-3, atol=1e-4 * float(r.abs().max()) + 1e-7)


def test_random_shift_on_cuda_crops_the_replicate_padded_image(cuda) -> None:
    """The DrQ shift draws its offsets on the device (no host sync): every output is an integer-pixel crop of
    the padded input. (CPU and CUDA draw different offsets, so this checks the property, not equality.)"""
    shift = _torch_only_module("encoder").random_shift
    pad, side = 2, 16
    torch.manual_seed(0)
    images = torch.rand((8, 3, side, side), device=cuda)
    shifted = shift(images, pad)
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    offsets = set()
    for i in range(len(images)):
        errors = {
            (dy, dx): float((shifted[i] - padded[i, :, dy : dy + side, dx : dx + side]).abs().max())
            for dy in range(2 * pad + 1)
            for dx in range(2 * pad + 1)
        }
        best = min(errors, key=errors.get)
        # grid_sample at pixel centres computed in float32: exact up to ~1e-6 of a pixel's interpolation weight
        assert errors[best] < 1e-4, errors[best]
        offsets.add(best)
    assert len(offsets) > 1  # the offsets are random per sample


@pytest.mark.parametrize(
    ("optimizer_class", "kwargs"),
    [
        (torch.optim.Adam, {}),
        (torch.optim.Adam, {"weight_decay": 0.1}),
        (torch.optim.AdamW, {"weight_decay": 0.1}),
    ],
    ids=["adam", "adam-l2", "adamw"],
)
def test_written_out_adam_with_device_step_counts_matches_torch_adam_on_cpu(
    cuda, optimizer_class, kwargs
) -> None:
    """``adam_update_`` on CUDA with the optimiser ``fast_train.build_optimizer(fused=False)`` makes on a GPU
    (``capturable``: step counts on the device, bias corrections computed there in float32) against
    torch.optim on the CPU (step counts on the host, corrections in float64)."""
    from lerobot_dough.training import adam

    gen = torch.Generator().manual_seed(0)
    ref = [torch.nn.Parameter(torch.randn(shape, generator=gen)) for shape in [(5, 3), (3,), (7,)]]
    ours = [torch.nn.Parameter(p.detach().clone().to(cuda)) for p in ref]
    ref_opt = optimizer_class(ref, lr=1e-2, **kwargs)
    our_opt = optimizer_class(ours, lr=1e-2, capturable=True, **kwargs)
    adam.init_adam_state(our_opt)
    assert all(s["step"].device.type == "cuda" for s in our_opt.state.values())
    for _ in range(5):
        grads = [torch.randn(p.shape, generator=gen) for p in ref]
        for p, g in zip(ref, grads, strict=True):
            p.grad = g
        ref_opt.step()
        with torch.no_grad():
            adam.adam_update_(our_opt, [g.to(cuda) for g in grads], adam.adam_bias_corrections(our_opt))
    # float32 bias corrections against float64 ones: ~1e-7 relative of each update (lr 1e-2)
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a.detach().cpu(), b.detach(), rtol=0, atol=1e-6)
    for a, b in zip(ours, ref, strict=True):
        sa, sb = our_opt.state[a], ref_opt.state[b]
        assert float(sa["step"]) == float(sb["step"]) == 5
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(sa[key].cpu(), sb[key], rtol=1e-5, atol=1e-7)


# --- the training step (needs LeRobot) ------------------------------------------------------------------------


def _policy(kind: str):
    pytest.importorskip(
        "lerobot", reason="IQLPolicy is a LeRobot PreTrainedPolicy (the iql package imports it)"
    )
    from lerobot.configs import FeatureType, PolicyFeature

    from lerobot_dough.policies.iql import IQLConfig
    from lerobot_dough.policies.iql.modeling_iql import IQLPolicy

    if kind == "state":  # a low-dimensional task: Gaussian actor, MLP critics
        inputs = {OBS_STATE: PolicyFeature(FeatureType.STATE, (3,))}
        action_dim, extra = 2, {}
    else:  # the dough schema: goal-conditioned image encoder, <x, y, gamma, d> with the categorical gamma head
        inputs = {
            OBS_IMAGE: PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
            OBS_STATE: PolicyFeature(FeatureType.STATE, (4,)),
            OBS_GOAL: PolicyFeature(FeatureType.STATE, (16,)),
        }
        # random shifts off: CPU and CUDA would draw different ones from their own generators
        action_dim = 4
        extra = {
            "dough_actions": True,
            "encoder_channels": (8, 8, 8, 8),
            "goal_hidden_dim": 16,
            "random_shift_pad": 0,
        }
    cfg = IQLConfig(
        device="cpu",
        input_features=inputs,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (action_dim,))},
        hidden_dims=(32, 32),
        **extra,
    )
    torch.manual_seed(0)
    return IQLPolicy(cfg)


def _batches(policy, n: int, batch: int = 16) -> list[tuple]:
    """``n`` synthetic (obs, next_obs, action, reward, done) batches, as the replay buffer hands them out."""
    gen = torch.Generator().manual_seed(1)
    cfg = policy.config
    out = []
    for _ in range(n):
        obs = {k: torch.rand((batch, *ft.shape), generator=gen) for k, ft in cfg.input_features.items()}
        nxt = {k: torch.rand((batch, *ft.shape), generator=gen) for k, ft in cfg.input_features.items()}
        action = torch.rand((batch, policy.action_dim), generator=gen) * 2 - 1
        if cfg.dough_actions:
            action[:, GAMMA_INDEX] = torch.randint(-1, 2, (batch,), generator=gen).float()
        reward = torch.rand((batch,), generator=gen)
        done = (torch.rand((batch,), generator=gen) < 0.2).float()
        out.append((obs, nxt, action, reward, done))
    return out


def _to(batch: tuple, device) -> tuple:
    return tuple(
        {k: v.to(device) for k, v in x.items()} if isinstance(x, dict) else x.to(device) for x in batch
    )


def _train(policy, batches, device, compile_mode: str | None):
    """STEPS gradient steps as ``fast_train.train`` takes them (its optimiser choice, TrainStep, clipping)."""
    fast_train = pytest.importorskip("lerobot_dough.training.fast_train")
    from lerobot_dough.training.train_step import TrainStep

    policy = copy.deepcopy(policy).to(device)
    policy.config.device = str(device)  # build_optimizer reads it: capturable step counts on a GPU
    compiled = compile_mode is not None
    optimizer = fast_train.build_optimizer(policy, fused=not compiled)
    step = TrainStep(
        policy, optimizer, grad_clip_norm=1.0, compile=compiled, compile_mode=compile_mode or "default"
    )
    policy.train()
    # clone: with CUDA graphs the next replay overwrites the previous step's output
    metrics = torch.stack([step(*_to(b, device)).clone() for b in batches])
    assert metrics.shape == (STEPS, len(step.metric_names)) and not metrics.requires_grad
    return policy, metrics.cpu(), optimizer


def _flat(policy) -> torch.Tensor:
    return torch.cat([t.detach().flatten().cpu().float() for t in policy.state_dict().values()])


@pytest.mark.parametrize(
    ("kind", "compile_mode"),
    [("state", None), ("state", "default"), ("state", "reduce-overhead"), ("dough", "default")],
    ids=["state-eager", "state-compiled", "state-cudagraphs", "dough-compiled"],
)
def test_training_step_on_cuda_matches_the_eager_cpu_step(cuda, ieee_fp32, kind, compile_mode) -> None:
    policy = _policy(kind)
    batches = _batches(policy, STEPS)
    ref, ref_metrics, _ = _train(policy, batches, "cpu", None)
    out, metrics, optimizer = _train(policy, batches, cuda, compile_mode)
    assert next(out.parameters()).device.type == "cuda"
    if compile_mode is not None:  # device-side step counts, advanced in the graph
        assert all(
            s["step"].device.type == "cuda" and float(s["step"]) == STEPS for s in optimizer.state.values()
        )
    # The same tolerances as the CPU compiled-vs-eager test (tests/policies/test_iql_train_step.py): the loss
    # terms and logged scalars to float precision of sums taken in another order.
    torch.testing.assert_close(metrics, ref_metrics, rtol=1e-3, atol=1e-5)
    diff = (_flat(out) - _flat(ref)).abs()
    assert not torch.equal(_flat(ref), _flat(policy))  # the steps did something
    # Adam's first steps are about lr * sign(g): rounding flips that only where a gradient is ~0, so nearly all
    # entries agree to float precision and none by more than the steps taken.
    assert float(diff.median()) < 1e-6
    assert float(diff.max()) < 2 * STEPS * policy.config.optimizer_lr
    torch.testing.assert_close(out.reward_abs_max.cpu(), ref.reward_abs_max)
