"""``lerobot-dough experiment``: the thesis's whole protocol (5.3, 6.3) as one resumable command.

Stages, each skipped when its record in ``<output_dir>/stages/`` exists (delete the record, or pass
``--force=true``, to redo it):

1. ``collect``       D_src: scripted demonstrations in the simulated cell, with the train/test split
2. ``world_models``  U_theta (dynamics) and U_psi (re-projection) on D_src's training episodes
3. ``augment_<v>``   the dataset variants of Table 5.1 (D_crop*, D_model*, D_all)
4. ``pretrain_<v>``  contrastive encoder pre-training on each variant
5. ``iql_<v>``       one IQL policy per variant (fast trainer, LeRobot checkpoint format)
6. ``bc``            a behaviour-cloning baseline with a stock LeRobot policy (ACT) via ``lerobot-train``
7. ``evaluate``      every policy plus pi_random on the 8 tasks; Tables 6.3 / 6.4, Fig. 6.8, GIFs
8. ``report``        ``<output_dir>/report.md``
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

#: Table 5.1: variant -> (augmentation method, factor); "src" is the unaugmented source.
VARIANTS: dict[str, tuple[str | None, int]] = {
    "src": (None, 0),
    "crop1": ("crop", 1),
    "crop3": ("crop", 3),
    "crop9": ("crop", 9),
    "model1": ("model", 1),
    "model3": ("model", 3),
    "model9": ("model", 9),
    "all": ("all", 9),
}


@dataclass
class Preset:
    collect_preset: str
    variants: tuple[str, ...]
    all_factor: int
    world_model_steps: int
    diffusion_steps: int
    world_model_channels: int
    diffusion_channels: int
    pretrain_epochs: int
    iql_steps: int
    iql_eval_freq: int
    bc_steps: int
    n_attempts: int
    device: str
    expected_time: str
    #: IQL batch size (the thesis: 64) and the simulator fidelity used for the evaluation.
    iql_batch: int = 64
    eval_fidelity: str = "default"
    #: Image size and batch of the world-model / diffusion training (the thesis: 128 px, 32 / 64).
    world_model_image_size: int = 128
    world_model_batch: int = 32
    #: Override the collect preset's size (used by small test runs).
    collect_episodes: int | None = None
    collect_max_steps: int | None = None
    #: Evaluate on these task ids only (empty: all 8).
    tasks: tuple[str, ...] = ()


PRESETS: dict[str, Preset] = {
    # Every stage runs, at sizes that fit about 15 minutes on a 2-core CPU machine.
    "quick": Preset(
        collect_preset="quick",
        variants=("src", "crop1", "model1", "all"),
        all_factor=1,
        world_model_steps=40,
        diffusion_steps=40,
        world_model_image_size=64,
        world_model_batch=8,
        world_model_channels=8,
        diffusion_channels=8,
        pretrain_epochs=1,
        iql_steps=60,
        iql_batch=16,
        iql_eval_freq=0,
        bc_steps=30,
        n_attempts=1,
        device="cpu",
        eval_fidelity="fast",
        expected_time="about 15-25 min on 2 CPU cores",
        collect_episodes=20,
        collect_max_steps=8,
    ),
    # The thesis's sizes: 7250 source transitions, factors 1/3/9, 1M IQL steps. Meant for a GPU machine.
    "thesis": Preset(
        collect_preset="thesis",
        variants=tuple(VARIANTS),
        all_factor=9,
        world_model_steps=193_000,
        diffusion_steps=50_000,
        world_model_channels=36,
        diffusion_channels=26,
        pretrain_epochs=250,
        iql_steps=1_000_000,
        iql_eval_freq=5000,
        bc_steps=100_000,
        n_attempts=3,
        device="cuda",
        expected_time="unmeasured; for a GPU machine (eight 1M-step IQL runs dominate)",
    ),
}


@dataclass
class ExperimentConfig:
    preset: str = "quick"
    output_dir: Path = Path("outputs/experiment")
    #: Redo every stage even if its record exists.
    force: bool = False
    #: Override the preset's device ("cpu" / "cuda").
    device: str | None = None
    workers: int = 2
    seed: int = 0
    #: Skip the behaviour-cloning baseline.
    skip_bc: bool = False


class _Stages:
    """Runs named stages once; a finished stage's outputs are kept as JSON so a rerun resumes."""

    def __init__(self, out: Path, force: bool) -> None:
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.force = force
        self.timings: dict[str, float] = {}

    def run(self, name: str, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        record = self.dir / f"{name}.json"
        if record.is_file() and not self.force:
            data = json.loads(record.read_text())
            self.timings[name] = data.get("_seconds", 0.0)
            log.info("stage %s: done earlier, skipped", name)
            return data
        log.info("stage %s: running", name)
        start = time.perf_counter()
        data = fn()
        data["_seconds"] = time.perf_counter() - start
        self.timings[name] = data["_seconds"]
        record.write_text(json.dumps(data, indent=1, default=str))
        log.info("stage %s: finished in %.0f s", name, data["_seconds"])
        return data


def _stage_collect(cfg: ExperimentConfig, preset: Preset, out: Path) -> dict[str, Any]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_dough.dataset.collect import CollectConfig, collect
    from lerobot_dough.dataset.splits import make_splits

    root = out / "data" / "src"
    repo_id = "local/dough_src"
    collect(
        CollectConfig(
            repo_id=repo_id,
            root=str(root),
            preset=preset.collect_preset,
            num_episodes=preset.collect_episodes,
            max_steps=preset.collect_max_steps,
            workers=cfg.workers,
            seed=cfg.seed,
        )
    )
    ds = LeRobotDataset(repo_id, root=root)
    splits = make_splits(ds, seed=cfg.seed)
    return {
        "repo_id": repo_id,
        "root": str(root),
        "episodes": ds.meta.total_episodes,
        "frames": ds.meta.total_frames,
        "test_episodes": list(splits["test"]),
    }


def _stage_world_models(cfg: ExperimentConfig, preset: Preset, src: dict, out: Path, device: str) -> dict:
    from lerobot_dough.augment.train_models import TrainWorldModelConfig, train_world_models

    models = train_world_models(
        TrainWorldModelConfig(
            repo_id=src["repo_id"],
            root=src["root"],
            output_dir=str(out / "models"),
            image_size=preset.world_model_image_size,
            batch_size=preset.world_model_batch,
            diffusion_batch_size=preset.world_model_batch,
            dynamics_channels=preset.world_model_channels,
            diffusion_channels=preset.diffusion_channels,
            steps_dynamics=preset.world_model_steps,
            steps_diffusion=preset.diffusion_steps,
            test_episodes=src["test_episodes"],
            device=device,
            seed=cfg.seed,
        )
    )
    return {"models_dir": str(models)}


def _stage_augment(
    variant: str, preset: Preset, src: dict, models_dir: str, out: Path, device: str, seed: int
) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_dough.augment.generate import AugmentConfig, augment

    method, factor = VARIANTS[variant]
    if variant == "all":
        factor = preset.all_factor
    root = out / "data" / variant
    train_eps = [e for e in range(src["episodes"]) if e not in set(src["test_episodes"])]
    path = augment(
        AugmentConfig(
            source_repo_id=src["repo_id"],
            source_root=src["root"],
            output_repo_id=f"local/dough_{variant}",
            output_root=str(root),
            method=str(method),
            factor=factor,
            episodes=train_eps,  # test episodes stay unaugmented, so they remain a fair held-out set
            models_dir=models_dir,
            device=device,
            seed=seed,
        )
    )
    ds = LeRobotDataset(f"local/dough_{variant}", root=path)
    return {
        "repo_id": f"local/dough_{variant}",
        "root": str(path),
        "episodes": ds.meta.total_episodes,
        "frames": ds.meta.total_frames,
    }


def _stage_pretrain(variant: str, data: dict, preset: Preset, out: Path, device: str, seed: int) -> dict:
    from lerobot_dough.policies.iql.fast_train import FastDatasetConfig
    from lerobot_dough.policies.iql.pretrain import PretrainConfig, pretrain

    path = pretrain(
        PretrainConfig(
            dataset=FastDatasetConfig(repo_id=data["repo_id"], root=data["root"]),
            output_dir=str(out / "pretrain" / variant),
            epochs=preset.pretrain_epochs,
            device=device,
            seed=seed,
        )
    )
    return {"encoder": str(path)}


def _stage_iql(
    variant: str, data: dict, encoder: str, src: dict, preset: Preset, out: Path, device: str, seed: int
) -> dict:
    from lerobot_dough.policies.iql.configuration_iql import IQLConfig
    from lerobot_dough.policies.iql.fast_train import FastDatasetConfig, FastTrainConfig, train

    policy_cfg = IQLConfig(pretrained_encoder_path=encoder, device=device)
    ckpt = train(
        FastTrainConfig(
            dataset=FastDatasetConfig(repo_id=data["repo_id"], root=data["root"]),
            policy=policy_cfg,
            output_dir=str(out / "train" / f"iql_{variant}"),
            steps=preset.iql_steps,
            batch_size=preset.iql_batch,
            eval_freq=preset.iql_eval_freq,
            log_freq=max(1, preset.iql_steps // 10),
            seed=seed,
        )
    )
    return {"checkpoint": str(Path(ckpt) / "pretrained_model")}


def _stage_bc(src: dict, preset: Preset, out: Path, device: str, seed: int) -> dict:
    """ACT trained with the stock ``lerobot-train`` on D_src (absolute actions, no goal input)."""
    run_dir = out / "train" / "bc_act"
    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"),
        "--policy.type=act",
        f"--policy.device={device}",
        "--policy.push_to_hub=false",
        "--policy.chunk_size=1",
        "--policy.n_action_steps=1",
        "--policy.dim_model=128",
        "--policy.dim_feedforward=512",
        "--policy.n_encoder_layers=2",
        "--policy.use_vae=false",
        "--policy.pretrained_backbone_weights=null",
        f"--dataset.repo_id={src['repo_id']}",
        f"--dataset.root={src['root']}",
        f"--output_dir={run_dir}",
        f"--steps={preset.bc_steps}",
        "--batch_size=16",
        f"--save_freq={preset.bc_steps}",
        f"--log_freq={max(1, preset.bc_steps // 5)}",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--seed={seed}",
    ]
    if run_dir.exists():  # an interrupted run: lerobot-train refuses an existing output dir
        import shutil

        shutil.rmtree(run_dir)
    subprocess.run(cmd, check=True)
    return {"checkpoint": str(run_dir / "checkpoints" / "last" / "pretrained_model")}


def _write_report(
    cfg: ExperimentConfig, preset: Preset, out: Path, stages: _Stages, records: dict[str, Any]
) -> Path:
    eval_dir = out / "evaluate"
    lines = [
        f"# lerobot-dough experiment ({cfg.preset} preset)",
        "",
        "Every number below comes from the runs recorded in `stages/`; rerunning the command reuses finished stages.",
        "",
        "## Datasets (Table 5.1)",
        "",
        "| dataset | episodes | transitions (frames) |",
        "|---|---|---|",
    ]
    for v in preset.variants:
        d = records["src"] if v == "src" else records[f"augment_{v}"]
        lines.append(f"| D_{v} | {d['episodes']} | {d['frames']} |")
    lines += ["", "## Policy evaluation on the 8 tasks", ""]
    lines.append((eval_dir / "table_6_3_last_state.md").read_text())
    lines.append((eval_dir / "table_6_4_best_state.md").read_text())
    lines += [
        "![IoU improvement over time](evaluate/fig_6_8_improvement_over_time.png)",
        "",
        "Per-attempt numbers: `evaluate/attempts.csv`; one GIF per attempt in `evaluate/gifs/`.",
        "",
        "## Stage timings",
        "",
        "| stage | seconds |",
        "|---|---|",
    ]
    lines += [f"| {name} | {sec:.0f} |" for name, sec in stages.timings.items()]
    if "world_models" in records:
        models = Path(records["world_models"]["models_dir"])
        lines += [
            "",
            "## World models",
            "",
            f"Checkpoints, loss curves and a predicted trajectory: `{models}`.",
        ]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_experiment(cfg: ExperimentConfig) -> Path:
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; choose one of {sorted(PRESETS)}")
    preset = PRESETS[cfg.preset]
    device = cfg.device or preset.device
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise RuntimeError(
                f"preset {cfg.preset!r} runs on {device!r} but no CUDA device is available; pass --device=cpu"
            )
    out = Path(cfg.output_dir)
    stages = _Stages(out, cfg.force)
    records: dict[str, Any] = {}
    log.info("experiment preset %s (%s) -> %s", cfg.preset, preset.expected_time, out)

    src = records["src"] = stages.run("collect", lambda: _stage_collect(cfg, preset, out))
    needs_models = any(VARIANTS[v][0] in ("model", "all") for v in preset.variants)
    models_dir = ""
    if needs_models:
        records["world_models"] = stages.run(
            "world_models", lambda: _stage_world_models(cfg, preset, src, out, device)
        )
        models_dir = records["world_models"]["models_dir"]
    policies = []
    for v in preset.variants:
        if v == "src":
            data = src
        else:
            data = records[f"augment_{v}"] = stages.run(
                f"augment_{v}", lambda v=v: _stage_augment(v, preset, src, models_dir, out, device, cfg.seed)
            )
        enc = stages.run(
            f"pretrain_{v}", lambda v=v, d=data: _stage_pretrain(v, d, preset, out, device, cfg.seed)
        )
        ckpt = stages.run(
            f"iql_{v}",
            lambda v=v, d=data, e=enc: _stage_iql(v, d, e["encoder"], src, preset, out, device, cfg.seed),
        )
        policies.append(f"iql_{v}={ckpt['checkpoint']}")
    if not cfg.skip_bc:
        bc = stages.run("bc", lambda: _stage_bc(src, preset, out, device, cfg.seed))
        policies.append(f"bc_act={bc['checkpoint']}")
    policies.append("random=random")

    def _evaluate() -> dict:
        from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate

        results = evaluate(
            EvaluateConfig(
                policies=policies,
                tasks=list(preset.tasks),
                n_attempts=preset.n_attempts,
                fidelity=preset.eval_fidelity,
                random_repo_id=src["repo_id"],
                random_root=src["root"],
                output_dir=out / "evaluate",
                workers=cfg.workers,
                seed=cfg.seed,
            )
        )
        return {"attempts": len(results)}

    stages.run("evaluate", _evaluate)
    report = _write_report(cfg, preset, out, stages, records)
    print(f"Report: {report.resolve()}")
    return report


def main(argv: list[str] | None = None) -> None:
    from lerobot_dough.utils.cli import run_command

    run_command(ExperimentConfig, run_experiment, argv)
