"""``lerobot-dough experiment``: the thesis's whole protocol (5.3, 6.3) as one resumable command.

Stages, each skipped when its record in ``<output_dir>/stages/`` exists (delete the record, or pass
``--force=true``, to redo it):

1. ``collect``         D_src: scripted demonstrations in the simulated cell, with the train/test split
2. ``world_models``    U_theta (dynamics) and U_psi (re-projection) on D_src's training episodes
3. ``augment_<m>``     f_crop / f_model at the largest factor any variant needs; the variants of Table 5.1 are
                       episode selections of these (copy c of every training episode is the same draw at any
                       factor, so D_crop1 is the first copy of D_crop9), and D_all is D_crop_F + D_model_F
4. ``pretrain[_<v>]``  contrastive encoder pre-training: once on D_src's training episodes (``pretrain_on="src"``)
                       or per variant
5. ``features``        with a frozen encoder: its features of every frame and view, cached once for all runs
6. ``iql_<v>_s<k>``    one IQL policy per variant and training seed (fast trainer, LeRobot checkpoint format)
7. ``bc_s<k>``         the goal-conditioned behaviour-cloning baseline: IQL's actor with beta = 0 (plain
                       likelihood) on the same encoder and data as iql_src; ``act``: stock ACT via lerobot-train
8. ``evaluate``        every policy, pi_random, the tasks' reference scripts and the preset's planners (the
                       simulator oracle, the world-model planner) on the 8 tasks, from start-state seeds no
                       training run used; Tables 6.3 / 6.4, Fig. 6.8, GIFs
9. ``report``          ``<output_dir>/report.md`` with mean and 95 % confidence intervals over seeds
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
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
#: The reference planners a preset may evaluate (``Preset.planners``; lerobot_dough.planning).
PLANNERS: tuple[str, ...] = ("oracle", "wm_mpc")


@dataclass
class Preset:
    """The sizes and settings of one experiment: the ``settings:`` of ``configs/experiment/<preset>.yaml``."""

    #: Preset of `lerobot-dough collect` for D_src.
    collect_preset: str
    #: Dataset variants of Table 5.1 an IQL policy is trained on (keys of VARIANTS).
    variants: tuple[str, ...]
    #: D_all = D_crop_F + D_model_F with this F.
    all_factor: int
    #: Training steps of U_theta (train-world-model --steps_dynamics).
    world_model_steps: int
    #: Training steps of U_psi (train-world-model --steps_diffusion).
    diffusion_steps: int
    #: Base channels of U_theta.
    world_model_channels: int
    #: Base channels of U_psi.
    diffusion_channels: int
    #: Epochs of the contrastive encoder pre-training.
    pretrain_epochs: int
    #: Gradient steps of every IQL run.
    iql_steps: int
    #: Held-out action MAE every N IQL steps.
    iql_eval_freq: int
    #: Evaluation attempts per task and policy.
    n_attempts: int
    #: Torch device of the training stages ("cpu" / "cuda").
    device: str
    #: Measured or expected run time, shown in the log and the report.
    expected_time: str
    #: IQL batch size (the thesis: 64).
    iql_batch: int = 64
    #: Simulator fidelity used for the evaluation.
    eval_fidelity: str = "default"
    #: Image size of the world-model / diffusion training (the thesis: 128 px).
    world_model_image_size: int = 128
    #: Batch of the U_theta and U_psi training (the thesis: 32 / 64).
    world_model_batch: int = 32
    #: Stop U_theta's training after this many seconds even if steps remain (0: no limit).
    world_model_time_budget_s: float = 0.0
    #: Override the collect preset's number of episodes (used by small test runs).
    collect_episodes: int | None = None
    #: Override the collect preset's step limit per goal.
    collect_max_steps: int | None = None
    #: Scripted players hover over a new goal first (collect --warmup).
    collect_warmup: bool = True
    #: Practice episodes in D_src: the evaluation tasks' start states shifted sideways (collect
    #: --practice_episodes), so that D_src covers the states the tasks start from.
    practice_episodes: int = 0
    #: Step limit of a practice episode (None: its task's horizon).
    practice_max_steps: int | None = None
    #: Evaluate on these task ids only (empty: all 8).
    tasks: tuple[str, ...] = ()
    #: Training seeds of every IQL variant and of the BC baseline: the report gives their mean and 95 per cent
    #: confidence interval.
    seeds: tuple[int, ...] = (0,)
    #: IQL on the cached features of the frozen pre-trained encoder (the CPU route) instead of on images.
    frozen_encoder: bool = False
    #: "src": one encoder, pre-trained on D_src's training episodes, for every variant; "each": one per variant.
    pretrain_on: str = "each"
    #: IQLConfig.encoder_downsample of every IQL run (and of its pre-trained encoder).
    encoder_downsample: int = 1
    #: Cached views per frame with frozen_encoder (train --feature_views).
    feature_views: int = 4
    #: Further IQLConfig settings (rewards, discount, network sizes).
    iql_options: dict[str, Any] = field(default_factory=dict)
    #: torch.compile the IQL step (pays off from a few thousand steps).
    iql_compile: bool = False
    #: Steps of the goal-conditioned BC baseline (0 = none).
    bc_steps: int = 0
    #: Steps of stock ACT via lerobot-train (0 = none).
    act_steps: int = 0
    #: f_model's re-projection: DDPM steps K (0: U_theta alone).
    model_k: int = 20
    #: f_model's re-projection mode: none | all | outside_dough ("none": U_theta alone).
    model_reproject: str = "outside_dough"
    #: Start-state seeds of the evaluation begin here: far from every seed collection and training use.
    eval_seed: int = 1_000_000
    #: Reference planners evaluated next to the policies (docs/planning.md): ``oracle`` (CEM on copies of the
    #: simulator, the ceiling) and ``wm_mpc`` (the same search on this run's U_theta, from images alone), each
    #: optionally with its ``--policies`` options, e.g. ``oracle:budget=4x1x1``.
    planners: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if unknown := [v for v in self.variants if v not in VARIANTS]:
            raise ValueError(f"variants {unknown} are not among {list(VARIANTS)}")
        if self.pretrain_on not in ("src", "each"):
            raise ValueError(f"pretrain_on must be 'src' or 'each', got {self.pretrain_on!r}")
        if self.model_reproject not in ("none", "all", "outside_dough"):
            raise ValueError(
                f"model_reproject must be none | all | outside_dough, got {self.model_reproject!r}"
            )
        if unknown := [p for p in self.planners if p.split(":")[0] not in PLANNERS]:
            raise ValueError(f"planners {unknown} are not among {list(PLANNERS)}")


def _load_presets() -> dict[str, Preset]:
    """configs/experiment/<name>.yaml: ``preset: <name>`` and the Preset's fields under ``settings:``."""
    from lerobot_dough.utils.configs import config_file, config_names, decode_config, read_config
    from lerobot_dough.utils.errors import DoughUserError

    presets: dict[str, Preset] = {}
    for name in config_names("experiment"):
        path = config_file("experiment", name)
        data = read_config(path)
        if (
            set(data) != {"preset", "settings"}
            or data["preset"] != name
            or not isinstance(data["settings"], dict)
        ):
            raise DoughUserError(f"{path} must hold 'preset: {name}' and a 'settings:' mapping, nothing else")
        presets[name] = decode_config(Preset, data["settings"], path)
    return presets


#: The experiment presets, by name: configs/experiment/*.yaml (quick, study, thesis).
PRESETS: dict[str, Preset] = _load_presets()


@dataclass
class ExperimentConfig:
    #: Experiment preset: quick | study | thesis (quick: every stage at demo size, minutes on a CPU; study:
    #: the CPU study, under 2 h on 2 cores; thesis: the thesis's sizes, for a GPU); its settings are read
    #: from configs/experiment/<preset>.yaml. With --config_path, only the name the records and the report give.
    preset: str = "quick"
    #: The experiment's sizes and settings (default: those of --preset); one of them is changed with
    #: --settings.<field>=<value>, e.g. --settings.iql_steps=500.
    settings: Preset | None = None
    #: Where datasets, models, checkpoints, the evaluation and report.md go.
    output_dir: Path = Path("outputs/experiment")
    #: Redo every stage even if its record exists.
    force: bool = False
    #: Override the preset's device ("cpu" / "cuda").
    device: str | None = None
    #: Processes for collection, augmentation, IQL training runs and evaluation.
    workers: int = 2
    #: Seed of the collection, the split and the augmentations.
    seed: int = 0
    #: Skip the baselines (goal-conditioned behaviour cloning and ACT).
    skip_bc: bool = False
    #: Train only these of the preset's dataset variants, e.g. [src] (default: all of them).
    variants: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # Here rather than only in run_experiment: a bad flag then ends in one line (see run_command).
        if self.settings is None:
            if self.preset not in PRESETS:
                raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {self.preset!r}")
            self.settings = PRESETS[self.preset]
        offered = self.settings.variants
        if unknown := [v for v in self.variants if v not in offered]:
            raise ValueError(f"--variants: {unknown} not among preset {self.preset!r}'s {list(offered)}")


class _Stages:
    """Runs named stages once; a finished stage's outputs are kept as JSON so a rerun resumes."""

    def __init__(self, out: Path, force: bool) -> None:
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.force = force
        self.timings: dict[str, float] = {}

    def check_settings(self, settings: dict[str, Any]) -> None:
        """Resume only what the same settings made: the stage records are refused when the preset differs.

        The settings are kept in ``<output_dir>/settings.json``; ``--force=true`` redoes every stage with the new
        ones.
        """
        from lerobot_dough.utils.errors import DoughUserError
        from lerobot_dough.utils.files import write_json_atomic

        path = self.dir.parent / "settings.json"
        settings = json.loads(json.dumps(settings, default=str))  # as it reads back (tuples -> lists)
        records = sorted(p.stem for p in self.dir.glob("*.json"))
        if not self.force:
            for name in records:  # a damaged record is named first: it is what the user must fix
                self._read(self.dir / f"{name}.json", name)
        if not self.force and records:
            if not path.is_file():
                raise DoughUserError(
                    f"{self.dir} holds stage records ({', '.join(records[:3])}, ...) but no {path.name}, so "
                    "it cannot tell whether they were made with this preset; pass another --output_dir, or "
                    "--force=true to redo every stage."
                )
            stored = self._read(path, "settings")
            differ = sorted(k for k in set(stored) | set(settings) if stored.get(k) != settings.get(k))
            if not differ:
                return  # the same settings: nothing to rewrite
            detail = "; ".join(
                f"{k}: recorded {stored.get(k)!r}, now {settings.get(k)!r}" for k in differ[:4]
            )
            more = f" (and {len(differ) - 4} more)" if len(differ) > 4 else ""
            raise DoughUserError(
                f"{self.dir.parent} was made with other settings ({detail}{more}); pass another "
                "--output_dir, or --force=true to redo every stage with these."
            )
        write_json_atomic(path, settings, indent=1)

    def run(self, name: str, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        from lerobot_dough.utils.files import write_json_atomic

        record = self.dir / f"{name}.json"
        if record.is_file() and not self.force:
            data = self._read(record, name)
            self.timings[name] = data.get("_seconds", 0.0)
            log.info("stage %s: done earlier, skipped", name)
            return data
        log.info("stage %s: running", name)
        start = time.perf_counter()
        data = fn()
        data["_seconds"] = time.perf_counter() - start
        self.timings[name] = data["_seconds"]
        # Through a temporary file and a rename: a kill while writing leaves no half record behind.
        write_json_atomic(record, data, indent=1, default=str)
        log.info("stage %s: finished in %.0f s", name, data["_seconds"])
        return data

    @staticmethod
    def _read(record: Path, name: str) -> dict[str, Any]:
        """A finished stage's record; a damaged one (e.g. written by an older version when killed) is named."""
        from lerobot_dough.utils.errors import DoughUserError

        try:
            data = json.loads(record.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise DoughUserError(
                f"the record of stage {name!r}, {record}, is cut short or damaged ({err}): delete it to run "
                "that stage again (or pass --force to rerun every stage)"
            ) from None
        if not isinstance(data, dict):
            raise DoughUserError(
                f"the record of stage {name!r}, {record}, holds no JSON object: delete it to run that stage again"
            )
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
            warmup=preset.collect_warmup,
            practice_episodes=preset.practice_episodes,
            practice_max_steps=preset.practice_max_steps,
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
            # f_model without re-projection never reads the diffusion model: don't train one.
            which="dynamics" if preset.model_reproject == "none" else "both",
            time_budget_s=preset.world_model_time_budget_s,
            test_episodes=src["test_episodes"],
            device=device,
            seed=cfg.seed,
        )
    )
    return {"models_dir": str(models)}


def augment_factors(preset: Preset) -> dict[str, int]:
    """Method -> the largest factor a variant needs: the one dataset generated per method."""
    factors: dict[str, int] = {}
    for v in preset.variants:
        method, factor = VARIANTS[v]
        methods = ("crop", "model") if method == "all" else (method,) if method else ()
        for m in methods:
            f = preset.all_factor if method == "all" else factor
            factors[m] = max(factors.get(m, 0), f)
    return factors


def variant_datasets(variant: str, preset: Preset, src: dict, augmented: dict[str, dict]) -> list[dict]:
    """The datasets (repo id, root, episodes) a variant trains on: episode selections of the generated ones.

    An augmented dataset holds the source's episodes first (same indices), then copy 1 of every training
    episode, copy 2, ...: copy c is the same random draw at any factor, so factor F is a prefix.
    """
    method, factor = VARIANTS[variant]
    if method is None:
        return [{"repo_id": src["repo_id"], "root": src["root"], "episodes": None}]
    n_src, n_train = src["episodes"], src["episodes"] - len(src["test_episodes"])
    if method == "all":
        f = preset.all_factor
        crop, model = augmented["crop"], augmented["model"]
        return [
            {"repo_id": crop["repo_id"], "root": crop["root"], "episodes": list(range(n_src + f * n_train))},
            {
                "repo_id": model["repo_id"],
                "root": model["root"],
                "episodes": list(range(n_src, n_src + f * n_train)),
            },
        ]
    data = augmented[method]
    return [
        {"repo_id": data["repo_id"], "root": data["root"], "episodes": list(range(n_src + factor * n_train))}
    ]


def _size(datasets: list[dict]) -> tuple[int, int]:
    """(episodes, frames) of a variant's selection."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    episodes = frames = 0
    for d in datasets:
        lengths = LeRobotDatasetMetadata(d["repo_id"], root=d["root"]).episodes["length"]
        chosen = range(len(lengths)) if d["episodes"] is None else d["episodes"]
        episodes += len(chosen)
        frames += sum(int(lengths[e]) for e in chosen)
    return episodes, frames


def _stage_augment(
    method: str,
    factor: int,
    preset: Preset,
    src: dict,
    models_dir: str,
    out: Path,
    device: str,
    seed: int,
    workers: int = 1,
) -> dict:
    from lerobot_dough.augment.generate import AugmentConfig, augment

    root = out / "data" / f"{method}{factor}"
    repo_id = f"local/dough_{method}{factor}"
    train_eps = [e for e in range(src["episodes"]) if e not in set(src["test_episodes"])]
    path = augment(
        AugmentConfig(
            source_repo_id=src["repo_id"],
            source_root=src["root"],
            output_repo_id=repo_id,
            output_root=str(root),
            method=method,
            factor=factor,
            episodes=train_eps,  # test episodes stay unaugmented, so they remain a fair held-out set
            models_dir=models_dir,
            k=preset.model_k,
            reproject=preset.model_reproject,
            device=device,
            seed=seed,
            workers=workers if device == "cpu" else 1,  # on a GPU one process keeps the device busy
        )
    )
    return {"repo_id": repo_id, "root": str(path)}


def _dataset_cfgs(datasets: list[dict]):
    from lerobot_dough.training.data import FastDatasetConfig

    return [FastDatasetConfig(repo_id=d["repo_id"], root=d["root"], episodes=d["episodes"]) for d in datasets]


def _stage_pretrain(
    name: str, datasets: list[dict], preset: Preset, out: Path, device: str, seed: int
) -> dict:
    from lerobot_dough.policies.iql.configuration_iql import IQLConfig
    from lerobot_dough.training.pretrain import PretrainConfig, pretrain

    # The encoder's sizes must be those of the policies that load it; a named device spares LeRobot's
    # "no accelerated backend" warnings of a config without one.
    iql = IQLConfig(**preset.iql_options, device=device)
    path = pretrain(
        PretrainConfig(
            dataset=_dataset_cfgs(datasets)[0],
            output_dir=str(out / "pretrain" / name),
            epochs=preset.pretrain_epochs,
            feature_dim=iql.encoder_feature_dim,
            channels=iql.encoder_channels,
            goal_hidden_dim=iql.goal_hidden_dim,
            downsample=preset.encoder_downsample,
            device=device,
            seed=seed,
        )
    )
    return {"encoder": str(path)}


@dataclass(frozen=True)
class IQLRun:
    """One fast-trainer run of the experiment (a variant and seed, or the BC baseline)."""

    name: str
    datasets: tuple[dict, ...]
    encoder: str
    test_episodes: tuple[int, ...]
    seed: int
    bc: bool = False


def _train_cfg(run: IQLRun, preset: Preset, out: Path, device: str):
    from lerobot_dough.policies.iql.configuration_iql import IQLConfig
    from lerobot_dough.training.fast_train import FastTrainConfig

    options = dict(preset.iql_options)
    if run.bc:
        options["beta"] = 0.0  # exp(0 * advantage) = 1: the actor's loss is the plain log-likelihood (BC)
        options["policy_extraction"] = "awr"  # (the DDPG+BC rule's Q term is no part of the BC baseline)
    data = _dataset_cfgs(list(run.datasets))
    steps = preset.bc_steps if run.bc else preset.iql_steps
    return FastTrainConfig(
        dataset=data[0],
        extra_datasets=data[1:],
        policy=IQLConfig(
            pretrained_encoder_path=run.encoder,
            freeze_encoder=preset.frozen_encoder,
            encoder_downsample=preset.encoder_downsample,
            device=device,
            **options,
        ),
        output_dir=str(out / "train" / run.name),
        steps=steps,
        batch_size=preset.iql_batch,
        eval_freq=preset.iql_eval_freq,
        log_freq=max(1, steps // 50),
        test_episodes=list(run.test_episodes),
        seed=run.seed,
        compile=preset.iql_compile,
        feature_views=preset.feature_views,
        cache_dir=str(out / "features") if preset.frozen_encoder else "",
    )


def _run_iql(args: tuple[IQLRun, Preset, Path, str, bool]) -> dict:
    """One IQL run as a stage (in a worker process: one torch thread each)."""
    import torch

    from lerobot_dough.training.fast_train import train
    from lerobot_dough.utils.cli import init_logging

    run, preset, out, device, force = args
    if device == "cpu":
        torch.set_num_threads(1)
    init_logging(logging.WARNING)

    def fn() -> dict:
        train_dir = out / "train" / run.name
        if train_dir.exists():  # an interrupted run of this stage: its own output, started over
            import shutil

            shutil.rmtree(train_dir)
        ckpt = train(_train_cfg(run, preset, out, device))
        return {"checkpoint": str(Path(ckpt) / "pretrained_model"), "train_dir": str(train_dir)}

    return _Stages(out, force).run(run.name, fn)


def _stage_features(runs: list[IQLRun], preset: Preset, out: Path, device: str) -> dict:
    """Encode every dataset the runs use once (both threads), so the parallel runs only read the caches."""
    from lerobot_dough.training.fast_train import cache_features

    seen: set[tuple[str, str]] = set()
    for run in runs:
        keys = {(d["root"], run.encoder) for d in run.datasets}
        if keys <= seen:
            continue
        seen |= keys
        cache_features(_train_cfg(run, preset, out, device))
    return {"cache_dir": str(out / "features")}


def _stage_act(src: dict, preset: Preset, out: Path, device: str, seed: int) -> dict:
    """ACT trained with the stock ``lerobot-train`` on D_src (absolute actions, no goal input)."""
    from lerobot_dough.utils.configs import config_file

    run_dir = out / "train" / "act"
    steps = preset.act_steps
    # The model's sizes are configs/train/act.yaml's; this run's data, folders, length and device are set here.
    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"),
        f"--config_path={config_file('train', 'act')}",
        f"--policy.device={device}",
        f"--dataset.repo_id={src['repo_id']}",
        f"--dataset.root={src['root']}",
        f"--output_dir={run_dir}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--log_freq={max(1, steps // 5)}",
        "--num_workers=0",
        f"--seed={seed}",
    ]
    if run_dir.exists():  # an interrupted run of this stage: lerobot-train refuses an existing output dir
        import shutil

        shutil.rmtree(run_dir)
    subprocess.run(cmd, check=True)
    return {"checkpoint": str(run_dir / "checkpoints" / "last" / "pretrained_model")}


def resume_settings(cfg: ExperimentConfig, preset: Preset) -> dict[str, Any]:
    """What the stage records depend on: the preset's sizes and the seed. Not the variants (a subset run's
    records serve the full run), the device, the worker count or the expected time."""
    from dataclasses import asdict

    sizes = {k: v for k, v in asdict(preset).items() if k not in ("variants", "device", "expected_time")}
    if not preset.planners:  # a later field: folders recorded before it keep resuming
        del sizes["planners"]
    return {"preset": cfg.preset, "seed": cfg.seed, **sizes}


def run_experiment(cfg: ExperimentConfig) -> Path:
    preset = cfg.settings or PRESETS[cfg.preset]  # set by ExperimentConfig from --preset unless given
    if cfg.variants:
        preset = replace(preset, variants=tuple(cfg.variants))
    device = cfg.device or preset.device
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise RuntimeError(
                f"preset {cfg.preset!r} runs on {device!r} but no CUDA device is available; pass --device=cpu"
            )
    out = Path(cfg.output_dir)
    stages = _Stages(out, cfg.force)
    stages.check_settings(resume_settings(cfg, preset))
    records: dict[str, Any] = {}
    log.info("experiment preset %s (%s) -> %s", cfg.preset, preset.expected_time, out)

    src = records["src"] = stages.run("collect", lambda: _stage_collect(cfg, preset, out))
    factors = augment_factors(preset)
    models_dir = ""
    planners = {p.split(":")[0]: p.partition(":")[2] for p in preset.planners}
    if "model" in factors or "wm_mpc" in planners:
        records["world_models"] = stages.run(
            "world_models", lambda: _stage_world_models(cfg, preset, src, out, device)
        )
        models_dir = records["world_models"]["models_dir"]
    augmented = {
        m: stages.run(
            f"augment_{m}{f}",
            lambda m=m, f=f: _stage_augment(
                m, f, preset, src, models_dir, out, device, cfg.seed, cfg.workers
            ),
        )
        for m, f in factors.items()
    }
    selections = {v: variant_datasets(v, preset, src, augmented) for v in preset.variants}
    train_src = [e for e in range(src["episodes"]) if e not in set(src["test_episodes"])]
    src_train = [{"repo_id": src["repo_id"], "root": src["root"], "episodes": train_src}]
    encoders: dict[str, str] = {}
    if preset.pretrain_on == "src":
        enc = stages.run("pretrain", lambda: _stage_pretrain("src", src_train, preset, out, device, cfg.seed))
        encoders = {v: enc["encoder"] for v in preset.variants}
    else:
        for v in preset.variants:
            enc = stages.run(
                f"pretrain_{v}",
                lambda v=v: _stage_pretrain(v, selections[v], preset, out, device, cfg.seed),
            )
            encoders[v] = enc["encoder"]

    test = tuple(src["test_episodes"])
    runs = [
        IQLRun(f"iql_{v}_s{k}", tuple(selections[v]), encoders[v], test, seed=cfg.seed + 1000 + k)
        for v in preset.variants
        for k in preset.seeds
    ]
    if preset.bc_steps > 0 and not cfg.skip_bc:
        bc_data = tuple(selections.get("src", src_train))
        bc_encoder = encoders.get("src", next(iter(encoders.values())))
        runs += [
            IQLRun(f"bc_s{k}", bc_data, bc_encoder, test, seed=cfg.seed + 1000 + k, bc=True)
            for k in preset.seeds
        ]
    if preset.frozen_encoder:
        stages.run("features", lambda: _stage_features(runs, preset, out, device))
    jobs = [(r, preset, out, device, cfg.force) for r in runs]
    if cfg.workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=get_context("spawn")) as pool:
            done = list(pool.map(_run_iql, jobs))
    else:
        done = [_run_iql(j) for j in jobs]
    for run, rec in zip(runs, done, strict=True):
        records[run.name] = rec
        stages.timings[run.name] = rec.get("_seconds", 0.0)
    policies = [f"{r.name}={records[r.name]['checkpoint']}" for r in runs]
    if preset.act_steps > 0 and not cfg.skip_bc:
        act = stages.run("act", lambda: _stage_act(src, preset, out, device, cfg.seed))
        policies.append(f"act={act['checkpoint']}")
    policies += [f"random_s{k}=random" for k in preset.seeds] + ["scripted=scripted"]
    for kind, options in planners.items():
        spec = "oracle" if kind == "oracle" else f"wm_mpc:{models_dir}"
        policies.append(f"{kind}={spec}" + (f":{options}" if options else ""))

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
                seed=preset.eval_seed + cfg.seed,
                update_model_cards=True,  # each IQL / BC checkpoint's card gets its evaluation table
            )
        )
        return {"attempts": len(results)}

    stages.run("evaluate", _evaluate)
    from lerobot_dough.experiment.summary import write_report

    sizes = {v: _size(selections[v]) for v in preset.variants}
    report = write_report(
        out,
        title=f"lerobot-dough experiment ({cfg.preset} preset)",
        sizes=sizes,
        runs={r.name: str(out / "train" / r.name) for r in runs},
        timings=stages.timings,
        notes=_preset_notes(preset),
    )
    print(f"Report: {report.resolve()}")
    return report


def _preset_notes(preset: Preset) -> list[str]:
    route = (
        f"frozen contrastive encoder (pre-trained on {'D_src' if preset.pretrain_on == 'src' else 'each variant'}, "
        f"{preset.pretrain_epochs} epochs, images read at 1/{preset.encoder_downsample} side), IQL heads on its "
        f"cached features ({preset.feature_views} views)"
        if preset.frozen_encoder
        else "end-to-end image IQL"
    )
    return [
        f"- Policy route: {route}; {preset.iql_steps} IQL steps at batch {preset.iql_batch}, seeds "
        f"{list(preset.seeds)}; IQL settings {preset.iql_options or 'defaults'}.",
        f"- BC: IQL's actor with beta = 0 on the same encoder and D_src, {preset.bc_steps} steps.",
        f"- f_model: K = {preset.model_k}, re-projection {preset.model_reproject!r}.",
        f"- Evaluation: {preset.n_attempts} attempt(s) per task, fidelity {preset.eval_fidelity!r}, start-state "
        f"seeds from {preset.eval_seed}. `scripted` plays each task's reference script (a ceiling, not learned).",
    ]


def preset_file_args(argv: list[str]) -> tuple[list[str], None]:
    """``--preset=NAME`` reads configs/experiment/NAME.yaml as ``--config_path`` would, so that
    ``--settings.<field>=`` changes one of its settings; an explicit ``--config_path`` is read instead."""
    from lerobot_dough.utils.configs import config_file

    if any(a == "--config_path" or a.startswith("--config_path=") for a in argv):
        return argv, None
    name = ExperimentConfig.preset
    for i, arg in enumerate(argv):
        if arg.startswith("--preset="):
            name = arg.removeprefix("--preset=")
        elif arg == "--preset" and i + 1 < len(argv):
            name = argv[i + 1]
    path = config_file("experiment", name)
    if not path.is_file():  # an unknown preset: ExperimentConfig names the choices
        return argv, None
    return [f"--config_path={path}", *argv], None
