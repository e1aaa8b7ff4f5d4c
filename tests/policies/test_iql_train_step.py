"""The fast trainer's gradient step: the functional (torch.func) and compiled steps are the eager step."""

from __future__ import annotations

import copy
import csv
from pathlib import Path

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy, make_pre_post_processors
from safetensors.torch import load_file

from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.adam import adam_bias_corrections, adam_update_, init_adam_state
from lerobot_dough.training.compile_passes import UnfuseBiasAddmm
from lerobot_dough.training.data import FastDatasetConfig
from lerobot_dough.training.fast_train import FastTrainConfig, build_optimizer, train
from lerobot_dough.training.replay_buffer import ReplayBuffer
from lerobot_dough.training.train_step import TrainStep

STEPS = 3


def _setup(root: Path, repo_id: str, **cfg_kwargs) -> tuple[IQLPolicy, list[tuple[torch.Tensor, ...]]]:
    meta = LeRobotDataset(repo_id, root=root).meta
    cfg = IQLConfig(device="cpu", **cfg_kwargs)
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    buffer = ReplayBuffer.from_dataset(LeRobotDataset(repo_id, root=root), policy._input_keys(), pre, "cpu")
    gen = torch.Generator().manual_seed(0)
    batches = [buffer.batch(torch.randint(len(buffer), (16,), generator=gen)) for _ in range(STEPS)]
    return policy, batches


def _run(
    policy: IQLPolicy, batches, optimizer=None, **step_kwargs
) -> tuple[IQLPolicy, torch.Tensor, torch.optim.Optimizer]:
    policy = copy.deepcopy(policy)
    fused = not step_kwargs.get("compile", False)
    optimizer = (optimizer or (lambda pol: build_optimizer(pol, fused=fused)))(policy)
    step = TrainStep(policy, optimizer, grad_clip_norm=1.0, **step_kwargs)
    torch.manual_seed(1)  # the same random shifts in every run
    metrics = torch.stack([step(*b) for b in batches])
    assert metrics.shape == (STEPS, len(step.metric_names)) and not metrics.requires_grad
    return policy, metrics, optimizer


def _optimizer_state(optimizer: torch.optim.Optimizer) -> list[torch.Tensor]:
    return [
        t.detach().flatten().float() for s in optimizer.state_dict()["state"].values() for t in s.values()
    ]


def _flat(policy: IQLPolicy) -> torch.Tensor:
    return torch.cat([t.detach().flatten() for t in policy.state_dict().values()])


@pytest.mark.parametrize("extraction", ["awr", "ddpg_bc"])
@pytest.mark.parametrize("data", ["dough_like", "point_mass"])
def test_functional_step_is_the_eager_step(data, extraction, request):
    """Gradients from torch.func instead of the autograd engine: the same update, to float precision."""
    root = request.getfixturevalue(f"{data}_root")
    kwargs = {"hidden_dims": (32, 32), "policy_extraction": extraction}
    if data == "dough_like":
        kwargs.update(encoder_channels=(8, 8, 8, 8), random_shift_pad=2)
    policy, batches = _setup(root, f"test/{data}", **kwargs)
    eager, eager_metrics, eager_opt = _run(policy, batches)
    functional, functional_metrics, functional_opt = _run(policy, batches, functional=True)
    assert not torch.equal(_flat(eager), _flat(policy))  # the step did something
    torch.testing.assert_close(_flat(functional), _flat(eager), rtol=0, atol=1e-6)
    torch.testing.assert_close(functional_metrics, eager_metrics, rtol=1e-5, atol=1e-6)
    # Adam written out (adam_update_) leaves torch.optim's state: a checkpoint resumes in either trainer.
    assert eager_opt.state_dict()["state"].keys() == functional_opt.state_dict()["state"].keys()
    for f, e in zip(_optimizer_state(functional_opt), _optimizer_state(eager_opt), strict=True):
        torch.testing.assert_close(f, e, rtol=1e-5, atol=1e-7)
    # The target critics moved, and the reward bound was tracked, in both.
    torch.testing.assert_close(functional.reward_abs_max, eager.reward_abs_max)
    assert eager.reward_abs_max > 0


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
@torch._dynamo.config.patch(recompile_limit=1, fail_on_recompile_limit_hit=True)
def test_compiled_training_matches_eager(point_mass_root: Path, tmp_path: Path, schedule: str, recwarn):
    """``lerobot-dough train --compile=true``: the same steps, logs and a loadable checkpoint; a learning-rate
    schedule changes the rate of the compiled step without recompiling it."""
    runs = {}
    for compiled in (False, True):
        out = tmp_path / f"compile_{compiled}"
        cfg = FastTrainConfig(
            dataset=FastDatasetConfig(repo_id="test/point_mass", root=str(point_mass_root)),
            policy=IQLConfig(device="cpu", hidden_dims=(32, 32), optimizer_lr_schedule=schedule),
            output_dir=str(out),
            steps=STEPS,
            batch_size=16,
            log_freq=1,
            eval_freq=0,
            seed=0,
            compile=compiled,
        )
        ckpt = train(cfg)
        with open(out / "train_metrics.csv") as f:
            rows = [{k: float(v) for k, v in r.items() if k != "steps_per_s"} for r in csv.DictReader(f)]
        runs[compiled] = load_file(str(ckpt / "pretrained_model" / "model.safetensors")), rows
    # The compiled step never calls optimizer.step(): torch's scheduler-order warning would be noise.
    assert not [w for w in recwarn if "lr_scheduler.step()" in str(w.message)]
    (eager, eager_rows), (compiled, compiled_rows) = runs[False], runs[True]
    assert len(compiled_rows) == STEPS and all(r["grad_norm"] > 0 for r in compiled_rows)
    for e, c in zip(eager_rows, compiled_rows, strict=True):
        assert e.keys() == c.keys()
        for key in e:
            assert c[key] == pytest.approx(e[key], rel=1e-3, abs=1e-5), key
    diff = torch.cat([(compiled[k] - eager[k]).abs().flatten() for k in eager])
    # Fused kernels sum in another order; Adam's first steps (about lr * sign(g)) amplify that only where a
    # gradient is ~0, so nearly all entries agree to float precision and none by more than the steps taken.
    assert diff.median() < 1e-7
    assert diff.max() < 2 * STEPS * IQLConfig().optimizer_lr
    loaded = IQLPolicy.from_pretrained(
        tmp_path / "compile_True" / "checkpoints" / "last" / "pretrained_model"
    )
    assert torch.isfinite(loaded.select_action({"observation.state": torch.zeros(1, 2)})).all()


def test_compiled_step_needs_the_optimiser_to_hold_the_trainable_parameters(point_mass_root: Path):
    policy, _ = _setup(point_mass_root, "test/point_mass", hidden_dims=(32, 32))
    partial = torch.optim.Adam(policy.actor.parameters())
    with pytest.raises(ValueError, match="trainable parameters"):
        TrainStep(policy, partial, compile=True)
    with pytest.raises(ValueError, match="functional"):
        TrainStep(policy, partial, compile=True, functional=False)


@pytest.mark.parametrize(
    "make_opt",
    [
        lambda ps: torch.optim.Adam(ps, lr=1e-2, betas=(0.8, 0.95), eps=1e-6),
        lambda ps: torch.optim.Adam(ps, lr=1e-2, weight_decay=0.1),
        lambda ps: torch.optim.AdamW(ps, lr=1e-2, weight_decay=0.1),
        lambda ps: torch.optim.Adam([{"params": ps[:1], "lr": 1e-3}, {"params": ps[1:]}], lr=1e-2),
    ],
    ids=["betas", "adam-l2", "adamw", "groups"],
)
def test_written_out_adam_is_torch_adam(make_opt):
    """adam_update_ against torch.optim on the same gradients: parameters and state, step by step."""
    gen = torch.Generator().manual_seed(0)
    ref = [torch.nn.Parameter(torch.randn(shape, generator=gen)) for shape in [(5, 3), (3,), (7,)]]
    ours = [torch.nn.Parameter(p.detach().clone()) for p in ref]
    ref_opt, our_opt = make_opt(ref), make_opt(ours)
    init_adam_state(our_opt)
    for _ in range(5):
        grads = [torch.randn(p.shape, generator=gen) for p in ref]
        for p, g in zip(ref, grads, strict=True):
            p.grad = g
        ref_opt.step()
        with torch.no_grad():
            adam_update_(our_opt, grads, adam_bias_corrections(our_opt))
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    for a, b in zip(_optimizer_state(our_opt), _optimizer_state(ref_opt), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


def test_other_optimisers_keep_their_own_step(point_mass_root: Path):
    """An optimiser adam_update_ does not cover (here amsgrad) runs its own step(): the same training."""
    policy, batches = _setup(point_mass_root, "test/point_mass", hidden_dims=(32, 32))

    def amsgrad(pol: IQLPolicy) -> torch.optim.Optimizer:
        return torch.optim.Adam(pol.get_optim_params(), lr=3e-4, amsgrad=True)

    eager, _, _ = _run(policy, batches, optimizer=amsgrad)
    functional, _, optimizer = _run(policy, batches, optimizer=amsgrad, functional=True)
    assert "max_exp_avg_sq" in next(iter(optimizer.state.values()))
    torch.testing.assert_close(_flat(functional), _flat(eager), rtol=0, atol=1e-6)


def test_unfuse_bias_addmm_rewrites_cpu_addmm():
    """The compile pass turns addmm into mm + bias (fusable) and computes the same values."""
    from torch.fx.experimental.proxy_tensor import make_fx

    gen = torch.Generator().manual_seed(0)
    x, w, b = (torch.randn(shape, generator=gen) for shape in [(8, 5), (4, 5), (4,)])
    gm = make_fx(lambda x, w, b: torch.relu(torch.nn.functional.linear(x, w, b)))(x, w, b)
    assert any(n.target is torch.ops.aten.addmm.default for n in gm.graph.nodes)
    expected = gm(x, w, b)
    UnfuseBiasAddmm()(gm.graph)
    gm.recompile()
    targets = {n.target for n in gm.graph.nodes}
    assert torch.ops.aten.addmm.default not in targets and torch.ops.aten.mm.default in targets
    torch.testing.assert_close(gm(x, w, b), expected)


def test_compiled_steps_of_two_policies_in_one_process(point_mass_root: Path, monkeypatch):
    """The compiled step skips the module-structure guards: a second policy of other sizes and config must
    still get its own graph and train like its eager step.

    With Dynamo's recompile limit at 1 and a hit made an error, this also checks that every new TrainStep
    compiles afresh: Dynamo's cache is per code object, so without the reset a worker that trains more runs
    than the limit would silently fall back to eager."""
    import torch._dynamo.config as dynamo_config

    monkeypatch.setattr(dynamo_config, "recompile_limit", 1)
    monkeypatch.setattr(dynamo_config, "fail_on_recompile_limit_hit", True)
    for hidden, expectile in (((16, 16), 0.9), ((24, 24), 0.6)):
        kwargs = {"hidden_dims": hidden, "expectile": expectile}
        policy, batches = _setup(point_mass_root, "test/point_mass", **kwargs)
        _, eager, _ = _run(policy, batches)
        _, compiled, _ = _run(policy, batches, compile=True)
        torch.testing.assert_close(compiled, eager, rtol=1e-3, atol=1e-5)
