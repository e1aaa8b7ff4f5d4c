"""The experiment's stage adapters: each takes the stage's own config from the settings tree, fills in what
the experiment decides (datasets, folders, seeds, device; ``settings.SET_BY_EXPERIMENT``) and runs the stage's
library function. Inputs and outputs are typed (``variants.SourceData``, ``Selection``, :class:`IQLRun`); the
resume engine keeps their records as JSON.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from lerobot_dough.experiment.settings import ExperimentSettings
from lerobot_dough.experiment.variants import Dataset, Selection, SourceData

log = logging.getLogger(__name__)

#: Repo id of D_src; the augmented datasets are ``local/dough_<method><factor>``.
SRC_REPO_ID = "local/dough_src"


def collect_src(settings: ExperimentSettings, out: Path, seed: int, workers: int) -> SourceData:
    """D_src, with the train/test split that collect writes next to it (``meta/dough_splits.json``)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_dough.dataset.collect import collect
    from lerobot_dough.dataset.splits import load_splits

    root = out / "data" / "src"
    collect(replace(settings.collect, repo_id=SRC_REPO_ID, root=str(root), workers=workers, seed=seed))
    ds = LeRobotDataset(SRC_REPO_ID, root=root)
    test = load_splits(root)["test"]
    practice = episode_practice(root, ds.meta.total_episodes)
    return SourceData(
        SRC_REPO_ID, str(root), ds.meta.total_episodes, ds.meta.total_frames, tuple(test), practice
    )


def episode_practice(root: Path, episodes: int) -> tuple[str, ...]:
    """Per episode of the collection at ``root``, the task a practice episode imitates, ``""`` for a game
    session's episode (from ``meta/dough_episodes.jsonl``, which ``collect`` writes)."""
    import json

    from lerobot_dough.dataset.recorder import EPISODES_SIDECAR

    path = Path(root) / EPISODES_SIDECAR
    found: dict[int, str] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                record = json.loads(line)
                found[int(record["episode_index"])] = str(record.get("meta", {}).get("practice", ""))
    if missing := [e for e in range(episodes) if e not in found]:
        raise RuntimeError(f"{path} lists no record of episodes {missing[:5]} of the collection")
    return tuple(found[e] for e in range(episodes))


def train_world_models(
    settings: ExperimentSettings, src: SourceData, out: Path, device: str, seed: int
) -> str:
    """U_theta (and U_psi unless f_model skips the re-projection) on D_src's training episodes; their folder."""
    from lerobot_dough.augment.train_models import train_world_models as train

    models = train(
        replace(
            settings.world_models,
            repo_id=src.repo_id,
            root=src.root,
            output_dir=str(out / "models"),
            # f_model without re-projection never reads the diffusion model: don't train one.
            which="dynamics" if settings.augment.reproject == "none" else "both",
            test_episodes=list(src.test_episodes),
            device=device,
            seed=seed,
        )
    )
    return str(models)


def augment(
    settings: ExperimentSettings,
    method: str,
    factor: int,
    src: SourceData,
    models_dir: str,
    out: Path,
    device: str,
    seed: int,
    workers: int,
) -> Dataset:
    """f_crop or f_model of D_src's training episodes at ``factor`` copies each."""
    from lerobot_dough.augment.generate import augment as generate

    repo_id = f"local/dough_{method}{factor}"
    path = generate(
        replace(
            settings.augment,
            source_repo_id=src.repo_id,
            source_root=src.root,
            output_repo_id=repo_id,
            output_root=str(out / "data" / f"{method}{factor}"),
            method=method,
            factor=factor,
            episodes=src.train_episodes,  # test episodes stay unaugmented, so they remain a fair held-out set
            models_dir=models_dir,
            device=device,
            seed=seed,
            workers=workers if device == "cpu" else 1,  # on a GPU one process keeps the device busy
        )
    )
    return Dataset(repo_id, str(path))


def _dataset_cfgs(selections: list[Selection] | tuple[Selection, ...]):
    from lerobot_dough.training.data import FastDatasetConfig

    return [
        FastDatasetConfig(
            repo_id=s.dataset.repo_id,
            root=s.dataset.root,
            episodes=None if s.episodes is None else list(s.episodes),
        )
        for s in selections
    ]


def size(selections: list[Selection]) -> tuple[int, int]:
    """(episodes, frames) of a variant's selections."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    episodes = frames = 0
    for s in selections:
        lengths = LeRobotDatasetMetadata(s.dataset.repo_id, root=s.dataset.root).episodes["length"]
        chosen = range(len(lengths)) if s.episodes is None else s.episodes
        episodes += len(chosen)
        frames += sum(int(lengths[e]) for e in chosen)
    return episodes, frames


def pretrain(
    settings: ExperimentSettings, name: str, selections: list[Selection], out: Path, device: str, seed: int
) -> str:
    """The contrastive encoder, at the sizes of the policies that load it; its weights file."""
    from lerobot_dough.training.pretrain import pretrain as run

    policy = settings.train.policy
    path = run(
        replace(
            settings.pretrain,
            dataset=_dataset_cfgs(selections)[0],
            output_dir=str(out / "pretrain" / name),
            feature_dim=policy.encoder_feature_dim,
            channels=policy.encoder_channels,
            goal_hidden_dim=policy.goal_hidden_dim,
            downsample=policy.encoder_downsample,
            device=device,
            seed=seed,
        )
    )
    return str(path)


@dataclass(frozen=True)
class IQLRun:
    """One fast-trainer run of the experiment: a variant and training seed, or the BC baseline."""

    #: Its stage and folder name, ``iql_<variant>_s<seed>`` or ``bc_s<seed>``.
    name: str
    #: Its row in the report (``iql_<variant>``, ``bc``): the runs of one group differ only in their seed.
    group: str
    selections: tuple[Selection, ...]
    encoder: str
    test_episodes: tuple[int, ...]
    seed: int
    bc: bool = False


def train_config(run: IQLRun, settings: ExperimentSettings, out: Path, device: str):
    """The run's ``FastTrainConfig``: ``settings.train`` with the run's data, encoder, folder and seed."""
    train = settings.train
    policy = replace(train.policy, pretrained_encoder_path=run.encoder, device=device)
    steps = train.steps
    if run.bc:
        # exp(0 * advantage) = 1: the actor's loss is the plain log-likelihood (BC); the DDPG+BC rule's Q term is
        # no part of the BC baseline.
        policy = replace(policy, beta=0.0, policy_extraction="awr")
        steps = settings.bc_steps
    data = _dataset_cfgs(run.selections)
    return replace(
        train,
        dataset=data[0],
        extra_datasets=data[1:],
        policy=policy,
        output_dir=str(out / "train" / run.name),
        steps=steps,
        log_freq=max(1, steps // 50),
        test_episodes=list(run.test_episodes),
        seed=run.seed,
        cache_dir=str(out / "features") if train.policy.freeze_encoder else "",
    )


def train_iql(args: tuple[IQLRun, ExperimentSettings, Path, str, bool]) -> dict[str, Any]:
    """One IQL run as a stage (in a worker process: one torch thread each)."""
    import torch

    from lerobot_dough.experiment.stages import Stages
    from lerobot_dough.training.fast_train import train
    from lerobot_dough.utils.cli import init_logging

    run, settings, out, device, force = args
    if device == "cpu":
        torch.set_num_threads(1)
    init_logging(logging.WARNING)

    def fn() -> dict[str, Any]:
        train_dir = out / "train" / run.name
        if train_dir.exists():  # an interrupted run of this stage: its own output, started over
            import shutil

            shutil.rmtree(train_dir)
        ckpt = train(train_config(run, settings, out, device))
        return {"checkpoint": str(Path(ckpt) / "pretrained_model"), "train_dir": str(train_dir)}

    return Stages(out, force).run(run.name, fn)


def cache_features(runs: list[IQLRun], settings: ExperimentSettings, out: Path, device: str) -> str:
    """Encode every dataset the runs use once (both threads), so the parallel runs only read the caches."""
    from lerobot_dough.training.fast_train import cache_features as cache

    seen: set[tuple[str, str]] = set()
    for run in runs:
        keys = {(s.dataset.root, run.encoder) for s in run.selections}
        if keys <= seen:
            continue
        seen |= keys
        cache(train_config(run, settings, out, device))
    return str(out / "features")


def train_act(settings: ExperimentSettings, src: SourceData, out: Path, device: str, seed: int) -> str:
    """ACT trained with the stock ``lerobot-train`` on D_src (absolute actions, no goal input); its checkpoint."""
    from lerobot_dough.utils.configs import config_file

    run_dir = out / "train" / "act"
    steps = settings.act_steps
    # The model's sizes are configs/train/act.yaml's; this run's data, folders, length and device are set here.
    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"),
        f"--config_path={config_file('train', 'act')}",
        f"--policy.device={device}",
        f"--dataset.repo_id={src.repo_id}",
        f"--dataset.root={src.root}",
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
    return str(run_dir / "checkpoints" / "last" / "pretrained_model")


def evaluate(
    settings: ExperimentSettings,
    policies: list[str],
    src: SourceData,
    out: Path,
    seed: int,
    workers: int,
    practised_only: frozenset[str] = frozenset(),
) -> dict[str, Any]:
    """Every policy on both task sets of the preset's split (``<out>/evaluate/practised``, ``.../heldout``),
    from start-state seeds no training run used; the policies named in ``practised_only`` on the practised tasks
    alone. Returns the numbers of attempts."""
    from lerobot_dough.envs.task_variants import TASK_SETS
    from lerobot_dough.experiment.evaluate import evaluate as run
    from lerobot_dough.experiment.evaluate import start_seed

    counts = {}
    for task_set in TASK_SETS:
        attempts, chosen = settings.evaluate.n_attempts, policies
        if task_set == "heldout":
            attempts = settings.heldout_attempts or attempts
            chosen = [
                p
                for p in policies
                if not _planner_left_out(p, settings.heldout_planners)
                and p.partition("=")[0] not in practised_only
            ]
        results = run(
            replace(
                settings.evaluate,
                policies=chosen,
                n_attempts=attempts,
                task_set=task_set,
                random_repo_id=src.repo_id,
                random_root=src.root,
                output_dir=out / "evaluate" / task_set,
                workers=workers,
                seed=start_seed(settings.evaluate) + seed,
                # each IQL / BC checkpoint's card gets a table per task set it was evaluated on (thesis 6.3/6.4)
                update_model_cards=True,
                gifs="first_seed",  # GIFs of one policy per report group (encoding one costs as much as the attempt)
            )
        )
        counts[task_set] = len(results)
    return {"attempts": sum(counts.values()), "split": settings.evaluate.split, "task_sets": counts}


def _planner_left_out(policy: str, kinds: tuple[str, ...]) -> bool:
    """Whether ``policy`` (NAME=PATH) is a planner whose kind is not among ``kinds``."""
    from lerobot_dough.planning.spec import PlannerSpec

    path = policy.partition("=")[2]
    return PlannerSpec.is_planner(path) and PlannerSpec.parse(path).kind not in kinds
