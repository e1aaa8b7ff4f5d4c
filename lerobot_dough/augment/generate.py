"""``lerobot-dough augment``: a source dough dataset -> a new LeRobot dataset with N augmented copies (Table 5.1).

The output holds the unmodified source episodes followed by ``factor`` augmented copies of every source episode
per method (``crop``, ``model``, or ``all`` = both: D_all). Each augmented episode records its method in the
``source`` column, its parameters in ``augment.params`` (layout in docs/augment.md) and in the episode sidecar
``meta/dough_episodes.jsonl``.

Work is split into *parts* of ``part_size`` episodes; each part is written as its own small LeRobot dataset
under ``<output_root>.parts/`` and marked done once finalized. A rerun skips finished parts (resumable after a
crash or kill), and the parts of a run are spread over ranks: launched with ``torchrun`` or ``accelerate
launch`` (which set ``RANK`` / ``WORLD_SIZE``) every rank takes parts ``rank, rank + W, ...``; rank 0 then waits
for all parts and merges source + parts with LeRobot's ``aggregate_datasets``. On one machine, ``--workers=N``
does the same with N local processes (LeRobot's per-episode writer, not the augmentation, bounds one process).

    lerobot-dough augment --method=crop --factor=3 --source_repo_id=me/dough --source_root=data/dough \\
        --output_repo_id=me/dough_crop3 --output_root=data/dough_crop3
    torchrun --standalone --nproc_per_node=8 -m lerobot_dough.augment.generate --method=model --factor=9 ...
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset
from tqdm import tqdm

from lerobot_dough.augment.checkpoints import (
    DIFFUSION_FILE,
    WORLD_MODEL_FILE,
    load_diffusion,
    load_world_model,
)
from lerobot_dough.augment.crop import random_crop_episode
from lerobot_dough.augment.episodes import Episode, EpisodeWriter, feature_dict, read_episode
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.constants import (
    AUGMENT_PARAMS,
    KEYFRAME,
    PLAYER_ID,
    SESSION,
    SOURCE_CODES,
)
from lerobot_dough.dataset.aggregate import aggregate_dough_datasets
from lerobot_dough.dataset.hub import check_hub_push, push_dough_dataset, write_dataset_card
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
from lerobot_dough.utils.errors import DoughUserError
from lerobot_dough.utils.files import write_json_atomic
from lerobot_dough.utils.resume import check_same_settings

logger = logging.getLogger(__name__)

METHODS: dict[str, tuple[str, ...]] = {"crop": ("crop",), "model": ("model",), "all": ("crop", "model")}
DONE_FILE = "augment_done.json"


@dataclass
class AugmentConfig:
    #: Repo id of the dough dataset to augment (required).
    source_repo_id: str = ""
    #: Repo id of the augmented dataset written (required).
    output_repo_id: str = ""
    #: Folder of the source dataset; None = $HF_LEROBOT_HOME/<source_repo_id>.
    source_root: str | None = None
    #: Folder the augmented dataset is written to; None = $HF_LEROBOT_HOME/<output_repo_id>.
    output_root: str | None = None
    #: Augmentation: crop | model | all (crop and model).
    method: str = "crop"
    #: augmented copies per source episode and method (Table 5.1: 1, 3, 9)
    factor: int = 1
    #: Seed of the augmentations (every episode draws from its own stream, whatever the sharding).
    seed: int = 0
    #: augment only these source episodes (the whole source is still copied into the output)
    episodes: list[int] | None = None
    #: f_crop: smallest crop window side as a fraction of the image (magnification up to 1 / this).
    crop_scale_min: float = 0.5
    #: f_crop: largest crop window side as a fraction of the image (1 = no crop).
    crop_scale_max: float = 1.0
    #: f_crop window placement: table (the table row stays put, goals stay exact) | random.
    crop_vertical: str = "table"
    #: f_crop: draw the window so that every state and action position stays in view (false: clamp them).
    crop_keep_in_view: bool = True
    #: f_model: checkpoints written by `lerobot-dough train-world-model` (needed by --method=model/all).
    models_dir: str | None = None
    #: f_model: std of the noise added to the actions' x and y (normalised image units).
    sigma_xy: float = 0.02
    #: f_model: std of the noise added to the actions' gripper opening d.
    sigma_d: float = 0.05
    #: f_model: re-projection depth K (forward diffusion to step K, then K reverse steps).
    k: int = 20
    #: f_model re-projection with U_psi: none | all (whole image) | outside_dough (dough pixels kept).
    reproject: str = "outside_dough"
    #: f_model: weight of the re-projected image against U_theta's prediction (1 = re-projected only).
    blend: float = 1.0
    #: keep the generated images at the source's resolution between steps (ModelAugConfig.keep_detail)
    keep_detail: bool = True
    #: f_model: trajectories advanced together through the U-Nets.
    batch_size: int = 16
    #: Torch device of the world models ("cpu", "cuda", "cuda:0", ...; launchers use cuda:LOCAL_RANK).
    device: str = "cpu"
    #: bf16 autocast for the U-Nets (CUDA only).
    bf16: bool = False
    #: Episodes per part: the unit of work that is written, marked done and resumed.
    part_size: int = 64
    #: local processes generating parts side by side (1: this process only); each takes one shard
    workers: int = 1
    #: this process's shard; defaults to the launcher's RANK / WORLD_SIZE (0 / 1 without a launcher)
    shard_index: int | None = None
    #: Number of shards the parts are split over; defaults to the launcher's WORLD_SIZE (1 without one).
    num_shards: int | None = None
    #: only merge already generated parts (e.g. after shards ran as separate jobs)
    merge_only: bool = False
    #: Seconds shard 0 waits for the other shards' parts before it gives up (a rerun resumes).
    merge_timeout_s: float = 3600.0
    #: Push the merged dataset to the Hugging Face Hub (repo id, offline mode and token are checked first,
    #: before any episode is generated).
    push_to_hub: bool = False

    def validate(self) -> None:
        if not self.source_repo_id or not self.output_repo_id:
            raise DoughUserError("--source_repo_id and --output_repo_id are required")
        if self.method not in METHODS:
            raise DoughUserError(f"--method must be one of {sorted(METHODS)}, got {self.method!r}")
        if self.factor < 1:
            raise DoughUserError(f"--factor must be >= 1, got {self.factor}")
        if self.part_size < 1:
            raise DoughUserError(f"--part_size must be >= 1, got {self.part_size}")
        if self.workers < 1:
            raise DoughUserError(f"--workers must be >= 1, got {self.workers}")
        if self.workers > 1 and (self.num_shards is not None or "WORLD_SIZE" in os.environ):
            raise DoughUserError(
                "--workers runs local shards itself: leave out --num_shards / a launcher's WORLD_SIZE, or "
                "pass --workers=1"
            )
        if not 0.0 < self.crop_scale_min <= self.crop_scale_max <= 1.0:
            raise DoughUserError(
                "--crop_scale_min and --crop_scale_max must satisfy 0 < min <= max <= 1, got "
                f"{self.crop_scale_min} and {self.crop_scale_max}"
            )
        if self.k < 0 or self.batch_size < 1 or self.sigma_xy < 0 or self.sigma_d < 0:
            raise DoughUserError(
                f"need --k >= 0, --batch_size >= 1 and --sigma_xy, --sigma_d >= 0, got {self.k}, "
                f"{self.batch_size}, {self.sigma_xy} and {self.sigma_d}"
            )
        if self.crop_vertical not in ("table", "random"):
            raise DoughUserError(f"--crop_vertical must be 'table' or 'random', got {self.crop_vertical!r}")
        if "model" in METHODS[self.method] and not self.models_dir:
            raise DoughUserError(
                f"--method=model/all needs --models_dir with {WORLD_MODEL_FILE} (and {DIFFUSION_FILE})"
            )


@dataclass(frozen=True)
class Job:
    method: str
    copy: int
    source_episode: int


def plan_jobs(n_episodes: int, cfg: AugmentConfig) -> list[Job]:
    """All augmented episodes in output order: per method, per copy, per source episode."""
    episodes = list(range(n_episodes)) if cfg.episodes is None else list(cfg.episodes)
    bad = [e for e in episodes if not 0 <= e < n_episodes]
    if bad:
        raise DoughUserError(f"--episodes {bad} out of range: the source has {n_episodes} episodes")
    return [Job(m, c, e) for m in METHODS[cfg.method] for c in range(1, cfg.factor + 1) for e in episodes]


def shard_of(cfg: AugmentConfig) -> tuple[int, int]:
    world = cfg.num_shards if cfg.num_shards is not None else int(os.environ.get("WORLD_SIZE", "1"))
    rank = cfg.shard_index if cfg.shard_index is not None else int(os.environ.get("RANK", "0"))
    if not (world >= 1 and 0 <= rank < world):
        raise ValueError(f"invalid shard {rank} of {world}")
    return rank, world


def _roots(cfg: AugmentConfig) -> tuple[Path, Path, Path]:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    src = Path(cfg.source_root) if cfg.source_root else HF_LEROBOT_HOME / cfg.source_repo_id
    out = Path(cfg.output_root) if cfg.output_root else HF_LEROBOT_HOME / cfg.output_repo_id
    return src, out, out.with_name(out.name + ".parts")


def _job_rng(cfg: AugmentConfig, job: Job) -> np.random.Generator:
    # One stream per augmented episode: results do not depend on sharding, part size or resumption.
    return np.random.default_rng([cfg.seed, SOURCE_CODES[job.method], job.copy, job.source_episode])


def _device(cfg: AugmentConfig) -> str:
    if cfg.device.startswith("cuda") and ":" not in cfg.device and "LOCAL_RANK" in os.environ:
        return f"cuda:{os.environ['LOCAL_RANK']}"
    return cfg.device


def load_augmenter(cfg: AugmentConfig) -> ModelAugmenter:
    models = Path(cfg.models_dir or "")
    world = load_world_model(models)
    diffusion = None
    if cfg.reproject != "none":
        diffusion = load_diffusion(models, required_by=f"--reproject={cfg.reproject}")
    mcfg = ModelAugConfig(
        sigma_xy=cfg.sigma_xy,
        sigma_d=cfg.sigma_d,
        k=cfg.k,
        reproject=cfg.reproject,  # type: ignore[arg-type]
        blend=cfg.blend,
        keep_detail=cfg.keep_detail,
        batch_size=cfg.batch_size,
        bf16=cfg.bf16,
    )
    return ModelAugmenter(world, diffusion, mcfg, device=_device(cfg))


def _sidecar_record(ep: Episode, job: Job, cfg: AugmentConfig) -> dict:
    frames = ep.frames
    params = frames[AUGMENT_PARAMS][0].tolist() if AUGMENT_PARAMS in frames else []
    method_params = (
        {
            "x0": params[2],
            "y0": params[3],
            "u": params[4],
            "clamped": params[5],
            "vertical": cfg.crop_vertical,
        }
        if job.method == "crop" and params
        else {"sigma_xy": cfg.sigma_xy, "sigma_d": cfg.sigma_d, "k": cfg.k, "reproject": cfg.reproject}
    )
    return {
        "task": ep.task,
        "source": SOURCE_CODES[job.method],
        "player_id": str(frames[PLAYER_ID][0]) if PLAYER_ID in frames else "",
        "session": int(frames[SESSION][0, 0]) if SESSION in frames else -1,
        "length": ep.length,
        "keyframes": np.flatnonzero(frames[KEYFRAME][:, 0]).tolist() if KEYFRAME in frames else [],
        "meta": {
            "method": job.method,
            "copy": job.copy,
            "source_episode": job.source_episode,
            **method_params,
        },
    }


def generate_part(
    src: LeRobotDataset,
    jobs: list[Job],
    cfg: AugmentConfig,
    part_root: Path,
    repo_id: str,
    augmenter_cache: dict,
) -> list[dict]:
    """Write one part dataset for ``jobs``; returns its sidecar records."""
    writer = EpisodeWriter(
        repo_id, part_root, feature_dict(src), fps=src.meta.fps, robot_type=src.meta.robot_type
    )
    records: list[dict] = []
    cache: dict[int, Episode] = {}

    def source(e: int) -> Episode:
        if e not in cache:
            cache[e] = read_episode(src, e)
        return cache[e]

    crop_jobs = [j for j in jobs if j.method == "crop"]
    model_jobs = [j for j in jobs if j.method == "model"]
    out: dict[Job, Episode] = {}
    for job in crop_jobs:
        ep, _ = random_crop_episode(
            source(job.source_episode),
            _job_rng(cfg, job),
            copy_index=job.copy,
            scale=(cfg.crop_scale_min, cfg.crop_scale_max),
            vertical=cfg.crop_vertical,  # type: ignore[arg-type]
            keep_in_view=cfg.crop_keep_in_view,
        )
        out[job] = ep
    if model_jobs:
        if "model" not in augmenter_cache:
            augmenter_cache["model"] = load_augmenter(cfg)
        aug: ModelAugmenter = augmenter_cache["model"]
        bs = aug.config.batch_size
        for start in range(0, len(model_jobs), bs):
            batch = model_jobs[start : start + bs]
            # action noise from each job's own stream; the diffusion noise from the batch's first job
            seed = int(_job_rng(cfg, batch[0]).integers(1 << 31))
            results = aug.augment_batch(
                [source(j.source_episode) for j in batch],
                [_job_rng(cfg, j) for j in batch],
                [j.copy for j in batch],
                seed,
            )
            out.update(dict(zip(batch, results, strict=True)))
    for job in jobs:
        ep = out[job]
        writer.write(ep)
        records.append(_sidecar_record(ep, job, cfg))
    writer.finalize()
    return records


def _read_plan(plan_file: Path) -> dict | None:
    try:
        return json.loads(plan_file.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # written before plans were atomic and cut short: nothing can depend on it


def _plan_replaceable(plan_file: Path, plan: dict, parts_root: Path) -> bool:
    """A missing plan, or one no finished part was generated under (a start that failed at once, e.g. on a
    bad flag), is (re)written; a plan with finished parts stays, so a resume cannot mix two settings."""
    if not plan_file.exists():
        return True
    current = _read_plan(plan_file)
    if current == plan:
        return False
    if current is None or not any(parts_root.glob("part-*.done.json")):
        logger.info(
            "%s: no part was finished under the earlier settings; starting with the new ones", parts_root
        )
        for stale in parts_root.glob("part-*"):
            if stale.is_dir():
                shutil.rmtree(stale)
            else:
                stale.unlink()
        return True
    return False


def _part_name(i: int) -> str:
    return f"part-{i:05d}"


def merge(cfg: AugmentConfig, n_parts: int) -> Path:
    """Aggregate source + all parts into the output dataset (and merge the episode sidecars)."""
    src_root, out_root, parts_root = _roots(cfg)
    if out_root.exists():
        shutil.rmtree(out_root)  # an interrupted merge of our own (the finished case returned earlier)
    repo_ids = [cfg.source_repo_id] + [f"{cfg.output_repo_id}-{_part_name(i)}" for i in range(n_parts)]
    roots = [src_root] + [parts_root / _part_name(i) for i in range(n_parts)]
    logger.info("merging the source and %d parts into %s", n_parts, out_root)
    # No packing: LeRobot's packing merge re-reads and re-writes the growing destination file for every source
    # file, quadratic in the size (the source alone has one file per episode): minutes at the quick preset.
    aggregate_dough_datasets(repo_ids, cfg.output_repo_id, roots=roots, aggr_root=out_root, concatenate=False)
    src_meta = LeRobotDataset(cfg.source_repo_id, root=src_root).meta
    lines: list[str] = []
    sidecar = src_root / EPISODES_SIDECAR
    if sidecar.is_file():
        lines += [ln for ln in sidecar.read_text().splitlines() if ln.strip()]
    offset = src_meta.total_episodes
    for i in range(n_parts):
        done = json.loads((parts_root / f"{_part_name(i)}.done.json").read_text())
        for rec in done["records"]:
            lines.append(json.dumps({"episode_index": offset, **rec}))
            offset += 1
    (out_root / EPISODES_SIDECAR).write_text("\n".join(lines) + ("\n" if lines else ""))
    (out_root / DONE_FILE).write_text(json.dumps({"config": asdict(cfg), "parts": n_parts}, indent=1))
    return out_root


def augment(cfg: AugmentConfig) -> Path:
    """Generate (this rank's share of) the augmented dataset; the merging rank returns the output root."""
    cfg.validate()
    if cfg.push_to_hub:
        check_hub_push(cfg.output_repo_id, "--output_repo_id")  # before any generation, not after it
    src_root, out_root, parts_root = _roots(cfg)
    if (out_root / DONE_FILE).is_file():
        logger.info("%s is already complete; nothing to do", out_root)
        return out_root
    if out_root.exists() and not parts_root.exists():
        raise FileExistsError(
            f"{out_root} exists and is not an augmentation in progress; choose another output"
        )
    src = load_dough_dataset(cfg.source_repo_id, root=src_root)  # checks the files and the dough schema
    jobs = plan_jobs(src.meta.total_episodes, cfg)
    parts = [jobs[i : i + cfg.part_size] for i in range(0, len(jobs), cfg.part_size)]
    rank, world = shard_of(cfg)
    parts_root.mkdir(parents=True, exist_ok=True)
    plan = {
        "config": {
            k: v
            for k, v in asdict(cfg).items()
            # how the work is spread does not change the output (one random stream per episode)
            if k not in ("shard_index", "num_shards", "merge_only", "workers")
        }
    }
    plan_file = parts_root / "plan.json"
    if rank == 0 and _plan_replaceable(plan_file, plan, parts_root):
        write_json_atomic(plan_file, plan, indent=1)
    else:  # the one resume check of every command (a shard that starts before shard 0 wrote the plan: none)
        check_same_settings(
            _read_plan(plan_file),
            plan,
            f"{parts_root} holds parts generated ({plan_file})",
            f"rerun with those settings to resume, or delete {parts_root} to start over",
        )
    helpers = None
    if cfg.workers > 1 and not cfg.merge_only:
        # Shards 1..N-1 in spawned processes (fresh interpreters, one BLAS thread each); shard 0 here.
        helpers = ProcessPoolExecutor(cfg.workers - 1, mp_context=get_context("spawn"))
        futures = [
            helpers.submit(_worker_shard, replace(cfg, workers=1, shard_index=k, num_shards=cfg.workers))
            for k in range(1, cfg.workers)
        ]
        rank, world = 0, cfg.workers
        torch.set_num_threads(1)
    # One bar over all parts (those of earlier runs and of the other shards count as they finish).
    bar = tqdm(total=len(parts), initial=_count_done(parts_root), desc="augment", unit="part", disable=None)
    finished = False
    try:
        if not cfg.merge_only:
            _generate_shard(cfg, src, parts, parts_root, rank, world, bar)
        if helpers is not None:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=2.0, return_when=FIRST_EXCEPTION)
                for fut in done:
                    fut.result()  # a worker's error is this command's error, at once
                bar.update(_count_done(parts_root) - bar.n)
        finished = True
    finally:
        bar.close()
        if helpers is not None:  # after an error, don't wait for the other shards (a rerun resumes them)
            helpers.shutdown(wait=finished, cancel_futures=True)
    if rank != 0:
        return parts_root
    deadline = time.monotonic() + cfg.merge_timeout_s
    while True:
        missing = [i for i in range(len(parts)) if not (parts_root / f"{_part_name(i)}.done.json").is_file()]
        if not missing:
            break
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"parts {missing[:5]}... not finished after {cfg.merge_timeout_s} s; rerun to resume"
            )
        time.sleep(1.0)
    out = merge(cfg, len(parts))
    shutil.rmtree(parts_root)
    dataset = LeRobotDataset(cfg.output_repo_id, root=out)
    if cfg.push_to_hub:
        push_dough_dataset(dataset)  # writes the card too
    else:
        write_dataset_card(dataset)
    logger.info("wrote %s: %d source + %d augmented episodes", out, src.meta.total_episodes, len(jobs))
    return out


def _count_done(parts_root: Path) -> int:
    return sum(1 for _ in parts_root.glob("part-*.done.json"))


def _generate_shard(
    cfg: AugmentConfig,
    src: LeRobotDataset,
    parts: list[list[Job]],
    parts_root: Path,
    rank: int,
    world: int,
    bar: tqdm | None = None,
) -> None:
    """Generate the parts ``rank, rank + world, ...`` that are not finished yet; ``bar`` counts every shard's."""
    cache: dict = {}
    for i in range(rank, len(parts), world):
        done = parts_root / f"{_part_name(i)}.done.json"
        if done.is_file():
            continue  # resumed: finished earlier
        part_root = parts_root / _part_name(i)
        if part_root.exists():
            shutil.rmtree(part_root)  # unfinished part from an interrupted run
        records = generate_part(src, parts[i], cfg, part_root, f"{cfg.output_repo_id}-{_part_name(i)}", cache)
        done.write_text(json.dumps({"jobs": [asdict(j) for j in parts[i]], "records": records}))
        if bar is not None:
            bar.update(_count_done(parts_root) - bar.n)


def _worker_shard(cfg: AugmentConfig) -> None:
    """One ``--workers`` shard in a spawned process: generate its parts, leave the merge to shard 0."""
    torch.set_num_threads(1)  # its libraries are quieted on import (lerobot_dough.utils.console.quiet_worker)
    src_root, _, parts_root = _roots(cfg)
    src = load_dough_dataset(cfg.source_repo_id, root=src_root)
    jobs = plan_jobs(src.meta.total_episodes, cfg)
    parts = [jobs[i : i + cfg.part_size] for i in range(0, len(jobs), cfg.part_size)]
    _generate_shard(cfg, src, parts, parts_root, cfg.shard_index or 0, cfg.num_shards or 1)
