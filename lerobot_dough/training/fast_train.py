"""Fast IQL training for small offline datasets (the command: ``lerobot-dough train``, ``scripts/train.py``).

Same policy, losses and processors as ``lerobot-train --policy.type=iql``, but the whole dataset is decoded
once into a pre-processed tensor replay buffer on the training device, batches are gathered with device-side
random indices, and the loop never waits for the device between log intervals (metrics accumulate as
tensors). ``--compile=true`` compiles the whole gradient step (see ``train_step.py``);
``--compile_mode=reduce-overhead`` adds CUDA graphs on a GPU. Checkpoints use lerobot-train's layout, so
``lerobot-eval --policy.path=<output_dir>/checkpoints/last/pretrained_model`` loads them:

    <output_dir>/checkpoints/<step>/pretrained_model/   config.json, model.safetensors, processors
    <output_dir>/checkpoints/<step>/training_state/     optimizer, rng, step (for --resume=true)

Frozen pre-trained encoder (``--policy.pretrained_encoder_path=... --policy.freeze_encoder=true``): the encoder's
features are computed once per frame and per random-shift view (``--feature_views``) and IQL trains its heads on
them, at the speed of a state-only MLP policy (``features.py``); ``--cache_dir=<folder>`` keeps them for the next
run. The checkpoint is the same image policy (the encoder is inside it). ``--cache_features=false`` trains on
the images instead, as ``lerobot-train`` does.

Held-out evaluation (thesis Fig. 5.11): every ``eval_freq`` steps the per-dimension mean absolute error of the
deterministic actions on the test episodes (and on the ``keyframes``) is logged and appended to
``<output_dir>/eval_mae.csv``; the training metrics go to ``<output_dir>/train_metrics.csv``. A state-only
policy can also be run in a gymnasium env at each evaluation (``--eval_env=<id>``, returns in ``eval_env.csv``).

Decoding a dataset into the buffer takes about a minute per 100k frames; ``--cache_dir=<folder>`` keeps the
decoded buffer (and, with a frozen encoder, its features) for the next run on the same dataset and settings.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
import torch
from lerobot.common.train_utils import (
    get_step_checkpoint_dir,
    load_training_state,
    save_training_state,
    update_last_checkpoint,
)
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.constants import CHECKPOINTS_DIR, LAST_CHECKPOINT_LINK, PRETRAINED_MODEL_DIR
from lerobot.utils.random_utils import set_seed
from tqdm import tqdm

from lerobot_dough.constants import TRUNCATED
from lerobot_dough.dataset.hub import POLICY_NO_PUSH, check_hub_push, push_policy_folder
from lerobot_dough.dataset.splits import SPLIT_SEED, TEST_FRACTION, choose_test_episodes
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.data import FastDatasetConfig, open_dataset
from lerobot_dough.training.features import (
    FeatureEncoder,
    FeatureViewConfig,
    encoder_digest,
    load_cache,
    save_cache,
)
from lerobot_dough.training.replay_buffer import ReplayBuffer
from lerobot_dough.training.train_step import TrainStep

logger = logging.getLogger(__name__)


@dataclass
class FastTrainConfig:
    #: The offline dough dataset to train on (see --dataset.*).
    dataset: FastDatasetConfig = field(default_factory=FastDatasetConfig)
    #: The IQL policy's hyper-parameters (see --policy.*).
    policy: IQLConfig = field(default_factory=IQLConfig)
    #: Run folder: checkpoints/<step>/ (lerobot-train's layout), train_metrics.csv and eval_mae.csv.
    output_dir: str = "outputs/iql"
    #: Gradient steps.
    steps: int = 100_000
    #: Transitions per gradient step.
    batch_size: int = 64
    #: Seed of the policy's initialisation and the batches.
    seed: int = 1000
    #: Log (and write a train_metrics.csv row) every N steps.
    log_freq: int = 1000
    #: Checkpoint every N steps (0 = only at the end).
    save_freq: int = 0
    #: Held-out action MAE every N steps (0 = only at the end).
    eval_freq: int = 5000
    #: Episodes held out for the action MAE (never trained on); None = the dataset's split
    #: (meta/dough_splits.json), else a seeded random ``test_fraction`` of the episodes; [] = none (train on all
    #: the data, e.g. a benchmark).
    test_episodes: list[int] | None = None
    #: Fraction of the episodes held out (random, the same for every --seed) without --test_episodes or a split
    #: file (the thesis's 20 of 116, as train-world-model); 0 = none.
    test_fraction: float = TEST_FRACTION
    #: Frame indices evaluated separately as keyframes (thesis appendix Fig. 5); empty = the frames flagged in
    #: the dataset's ``keyframe`` column, if it has one.
    keyframes: list[int] = field(default_factory=list)
    #: torch.compile the whole gradient step as one graph (loss, gradients, clipping, Adam, target update;
    #: 25-50 s of compiling an MLP policy on a CPU, then about 2x the eager rate); compile_mode
    #: "reduce-overhead" adds CUDA graphs.
    compile: bool = False
    #: torch.compile mode with --compile=true: default | reduce-overhead (CUDA graphs) | max-autotune.
    compile_mode: str = "default"
    #: Continue the run in output_dir from its last checkpoint (false refuses a folder that has checkpoints).
    resume: bool = False
    #: DataLoader worker processes reading the dataset into memory (0 = this process).
    num_workers: int = 0
    #: Train IQL's heads on cached features of the frozen pre-trained encoder instead of on images (the same
    #: policy; see the module docstring). None = whenever the encoder is pre-trained and frozen.
    cache_features: bool | None = None
    #: Cached views per frame: the image itself and ``feature_views - 1`` random shifts of
    #: ``policy.random_shift_pad`` px.
    feature_views: int = 4
    #: Seed of the cached views' shifts (apart from ``seed``, so that training seeds can share one cache).
    feature_seed: int = 0
    #: Folder keeping each dataset's decoded buffer for later runs: a state-only dataset's pre-processed frames,
    #: an image dataset's features with a frozen encoder (reused when the dataset, the encoder and the views
    #: match, refused with the difference named when they don't); "" = decode each run.
    cache_dir: str = ""
    #: A gymnasium env id (e.g. Pendulum-v1) to run the policy in at every evaluation, for a state-only dataset
    #: whose observation.state is the env's observation: its returns go to <output_dir>/eval_env.csv.
    #: "" = no env (dough policies: lerobot-dough evaluate).
    eval_env: str = ""
    #: Episodes per evaluation in --eval_env (deterministic actions).
    eval_episodes: int = 5
    #: Reset seed of the first --eval_env episode (the next ones count up).
    eval_env_seed: int = 10_000
    #: More datasets trained on together with ``dataset`` (its statistics normalise them all; their episodes are
    #: numbered after its own, so ``test_episodes`` refer to ``dataset``'s).
    extra_datasets: list[FastDatasetConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError(
                f"--steps and --batch_size must be >= 1, got steps={self.steps}, batch_size={self.batch_size}."
            )
        if not 0.0 <= self.test_fraction < 1.0:
            raise ValueError(f"--test_fraction must lie in [0, 1), got {self.test_fraction}.")
        if self.log_freq < 1:
            raise ValueError(f"--log_freq must be >= 1, got {self.log_freq}.")
        if self.save_freq < 0 or self.eval_freq < 0:
            raise ValueError("--save_freq and --eval_freq must be >= 0 (0 = only at the end).")
        if self.eval_episodes < 1:
            raise ValueError(f"--eval_episodes must be >= 1, got {self.eval_episodes}.")
        if self.feature_views < 1:
            raise ValueError(f"--feature_views must be >= 1 (the unshifted image), got {self.feature_views}.")


def _split_episodes(
    buffer: ReplayBuffer, cfg: FastTrainConfig
) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
    """(train frames, test frames, test episodes) by the shared rule (``dataset.splits.choose_test_episodes``):
    ``--test_episodes``, else the dataset's split file, else a random ``--test_fraction`` of the episodes,
    seeded by ``SPLIT_SEED`` rather than ``--seed`` so that every training seed holds out the same ones."""
    episodes = torch.unique(buffer.episode_index).tolist()
    train, test, source = choose_test_episodes(
        episodes, cfg.test_episodes, cfg.dataset.root, cfg.test_fraction, SPLIT_SEED
    )
    if test:
        logger.info(
            "Held out %d of %d episodes for the action MAE, not trained on (%s); --test_episodes=[] trains on "
            "all of them",
            len(test),
            len(episodes),
            source,
        )
    else:
        logger.info(
            "No held-out episode (%s): training on all %d episodes; the held-out action MAE is not computed",
            source,
            len(episodes),
        )
    return buffer.episode_frames(train), buffer.episode_frames(test), test


def _training_transitions(
    buffer: ReplayBuffer, train_idx: torch.Tensor, policy_cfg: IQLConfig
) -> torch.Tensor:
    """The training frames that are transitions (``ReplayBuffer.transitions``), said in one log line."""
    episodes = torch.unique(buffer.episode_index[train_idx]).numel()
    kept = buffer.transitions(train_idx, policy_cfg.time_limits_as_terminals)
    if buffer.time_limit is None:
        logger.info(
            "No %s column: every episode end is a terminal, as before time limits were stored", TRUNCATED
        )
    elif policy_cfg.time_limits_as_terminals:
        logger.info("Time limits read as terminals (--policy.time_limits_as_terminals=true)")
    else:
        logger.info(
            "Time limits: %d of %d training episodes end by one (%s): the transition into their last frame "
            "bootstraps from it, the frame itself is left out (--policy.time_limits_as_terminals=true: terminals)",
            train_idx.numel() - kept.numel(),
            episodes,
            TRUNCATED,
        )
    if kept.numel() == 0:
        raise ValueError("no transition to train on: every training episode is a single time-limited frame.")
    return kept


def _use_features(cfg: FastTrainConfig, policy: IQLPolicy) -> bool:
    frozen = bool(policy.config.pretrained_encoder_path and policy.config.freeze_encoder)
    if cfg.cache_features is None:
        return frozen and policy.config.image_key is not None
    return cfg.cache_features


def _feature_settings(
    data: FastDatasetConfig, dataset: LeRobotDataset, policy: IQLPolicy, cfg: FastTrainConfig, digest: str
) -> dict:
    """What the cached features depend on: a cache made with anything else is refused."""
    pc = policy.config
    settings = {
        "dataset": data.repo_id,
        "root": str(Path(data.root).resolve()) if data.root else None,
        "frames": int(dataset.meta.total_frames),
        "files": dataset_fingerprint(dataset.root),
        "encoder_sha256": digest,
        "views": cfg.feature_views,
        "shift_pad": pc.random_shift_pad,
        "view_seed": cfg.feature_seed,
        "relief": pc.relief_frame if pc.relief_input else None,
        "preprocessing": {
            "dough_actions": bool(pc.dough_actions),
            "relative_actions": pc.relative_actions,
            "relative_rewards": pc.relative_rewards,
            "normalization": {str(k): str(v) for k, v in pc.normalization_mapping.items()},
        },
    }
    if TRUNCATED in dataset.features:
        # A cache holds the buffer's time-limit flags since they were stored; an older one would lack them
        # (only set here, so that the caches of datasets without the column stay valid).
        settings["time_limits"] = True
    return settings


def dataset_fingerprint(root: str | Path) -> str:
    """What a cached buffer of the dataset at ``root`` depends on in its files: ``meta/info.json`` and the name
    and size of every data file (a dataset written again with other frames has other ones)."""
    root = Path(root)
    h = hashlib.sha256((root / "meta" / "info.json").read_bytes())
    for path in sorted((root / "data").rglob("*.parquet")):
        h.update(f"{path.relative_to(root)}:{path.stat().st_size}".encode())
    return h.hexdigest()[:16]


def _cache_path(cfg: FastTrainConfig, data: FastDatasetConfig, digest: str) -> Path | None:
    """One file per dataset folder and encoder: ``<repo>-<folder hash>-<encoder hash>.safetensors`` (a
    state-only buffer: ``...-buffer.safetensors``)."""
    if not cfg.cache_dir:
        return None
    where = str(Path(data.root).resolve()) if data.root else data.repo_id
    tag = hashlib.sha256(where.encode()).hexdigest()[:10]
    return Path(cfg.cache_dir) / f"{data.repo_id.replace('/', '__')}-{tag}-{digest[:10]}.safetensors"


def _plain_buffer(
    cfg: FastTrainConfig,
    data: FastDatasetConfig,
    dataset: LeRobotDataset | None,
    policy: IQLPolicy,
    preprocessor,
    device: torch.device,
) -> ReplayBuffer:
    """The pre-processed frames of ``data`` (its chosen episodes); a state-only one kept in ``cache_dir``."""
    if not cfg.cache_dir or policy.config.image_key is not None:  # images: float frames too big to keep
        ds = dataset if dataset is not None and data.episodes is None else None
        ds = ds or open_dataset(data.repo_id, data.root, data.episodes)
        return ReplayBuffer.from_dataset(
            ds, policy._input_keys(), preprocessor, device, num_workers=cfg.num_workers
        )
    ds = dataset or open_dataset(data.repo_id, data.root)
    settings = _feature_settings(data, ds, policy, cfg, "buffer")
    for key in ("views", "shift_pad", "view_seed"):
        settings.pop(key)
    settings["inputs"] = policy._input_keys()
    cache = _cache_path(cfg, data, "buffer")
    tensors = load_cache(cache, settings)
    if tensors is not None:
        buffer = ReplayBuffer.from_tensors(tensors, device)
    else:
        t0 = time.perf_counter()
        buffer = ReplayBuffer.from_dataset(
            ds, policy._input_keys(), preprocessor, device, num_workers=cfg.num_workers
        )
        logger.info("Decoded %d frames of %s in %.1f s", len(buffer), data.repo_id, time.perf_counter() - t0)
        save_cache(cache, buffer.tensors(), settings)
    return buffer.select_episodes(data.episodes) if data.episodes is not None else buffer


def _feature_buffer(
    cfg: FastTrainConfig,
    data: FastDatasetConfig,
    dataset: LeRobotDataset,
    policy: IQLPolicy,
    preprocessor,
    device: torch.device,
) -> ReplayBuffer:
    """All frames of ``dataset`` with their images replaced by the frozen encoder's features (cached)."""
    encoder = policy.shared_frozen_encoder()
    digest = encoder_digest(encoder)
    settings = _feature_settings(data, dataset, policy, cfg, digest)
    cache = _cache_path(cfg, data, digest)
    if cache is not None and (tensors := load_cache(cache, settings)) is not None:
        return ReplayBuffer.from_tensors(tensors, device)
    views = FeatureViewConfig(cfg.feature_views, policy.config.random_shift_pad, cfg.feature_seed)
    t0 = time.perf_counter()
    buffer = ReplayBuffer.from_dataset(
        dataset,
        policy._input_keys(),
        preprocessor,
        device,
        num_workers=cfg.num_workers,
        feature_encoder=FeatureEncoder(encoder, views),
        image_key=policy.config.image_key,
        goal_key=policy.config.goal_key,
    )
    logger.info(
        "Encoded %d frames x %d views of %s with the frozen encoder in %.1f s",
        len(buffer),
        views.n_views,
        data.repo_id,
        time.perf_counter() - t0,
    )
    if cache is not None:
        save_cache(cache, buffer.tensors(), settings)
    return buffer


def build_buffer(
    cfg: FastTrainConfig, dataset: LeRobotDataset, policy: IQLPolicy, preprocessor, device: torch.device
) -> ReplayBuffer:
    """The replay buffer of ``cfg.dataset`` (already opened as ``dataset``) and ``cfg.extra_datasets``:
    pre-processed frames, with the images replaced by cached features when enabled."""
    use_features = _use_features(cfg, policy)
    buffers = []
    for i, data in enumerate([cfg.dataset, *cfg.extra_datasets]):
        if use_features:
            ds = dataset if i == 0 else open_dataset(data.repo_id, data.root)
            buffer = _feature_buffer(cfg, data, ds, policy, preprocessor, device)
            if data.episodes is not None:
                buffer = buffer.select_episodes(data.episodes)
        else:
            buffer = _plain_buffer(cfg, data, dataset if i == 0 else None, policy, preprocessor, device)
        buffers.append(buffer)
    return ReplayBuffer.concat(buffers)


def cache_features(cfg: FastTrainConfig) -> None:
    """Compute and keep the frozen encoder's features of ``cfg``'s datasets in ``cfg.cache_dir``
    (no training), so that later runs, several in parallel, only read them."""
    if not cfg.cache_dir:
        raise ValueError("cache_features needs --cache_dir.")
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root)
    policy: IQLPolicy = make_policy(cfg.policy, ds_meta=dataset.meta)
    if not _use_features(cfg, policy):
        raise ValueError("cache_features needs a frozen pre-trained encoder (--policy.freeze_encoder=true).")
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=dataset.meta.stats)
    build_buffer(cfg, dataset, policy, preprocessor, torch.device(policy.config.device))


def build_optimizer(policy: IQLPolicy, fused: bool = True) -> torch.optim.Optimizer:
    """The policy's optimiser preset (as lerobot-train builds it), as the fused Adam kernel where it applies.

    Same update rule and state-dict layout (so checkpoints resume in either trainer), but one kernel per
    parameter instead of a Python loop over element-wise ops: about 1.5x the whole eager IQL step on CPU.
    ``fused=False`` is for the compiled step, which writes Adam out in its graph on the optimiser's state
    (``adam.adam_update_``); on a GPU its step counters then live on the device (``capturable``), so
    the graph reads no host memory.
    """
    optimizer = policy.config.get_optimizer_preset().build(policy.get_optim_params())
    if (
        type(optimizer) not in (torch.optim.Adam, torch.optim.AdamW)
        or optimizer.defaults.get("fused") is not None
    ):
        return optimizer  # another optimiser, or the preset chose its kernel itself
    if fused:
        defaults = {**optimizer.defaults, "foreach": None, "fused": True}
    elif torch.device(policy.config.device).type != "cpu":
        defaults = {**optimizer.defaults, "capturable": True}
    else:
        return optimizer
    return type(optimizer)(policy.get_optim_params(), **defaults)


def build_scheduler(
    policy: IQLPolicy, optimizer: torch.optim.Optimizer, steps: int
) -> torch.optim.lr_scheduler.LRScheduler | None:
    """The policy's scheduler preset over ``steps`` steps (as lerobot-train builds it), or None."""
    preset = policy.config.get_scheduler_preset()
    return None if preset is None else preset.build(optimizer, steps)


def _save(
    policy: IQLPolicy,
    preprocessor,
    postprocessor,
    optimizer,
    scheduler,
    cfg: FastTrainConfig,
    step: int,
) -> Path:
    ckpt = get_step_checkpoint_dir(Path(cfg.output_dir), cfg.steps, step)
    pretrained = ckpt / PRETRAINED_MODEL_DIR
    pretrained.mkdir(parents=True, exist_ok=True)
    # The training config first: the model card written with the weights reads its steps, batch and seed.
    with open(pretrained / "fast_train_config.json", "w") as f:
        json.dump(draccus.encode(cfg), f, indent=2)
    policy.save_pretrained(pretrained)
    preprocessor.save_pretrained(pretrained)
    postprocessor.save_pretrained(pretrained)
    save_training_state(ckpt, step, optimizer, scheduler, batch_size=cfg.batch_size)
    update_last_checkpoint(ckpt)
    logger.info("Checkpoint at step %d: %s", step, ckpt)
    return ckpt


def _append_csv(path: Path, row: dict[str, float]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def _evaluate(
    policy: IQLPolicy, buffer: ReplayBuffer, sets: dict[str, torch.Tensor], step: int
) -> dict[str, float]:
    policy.eval()
    row: dict[str, float] = {"step": step}
    names = policy.config.action_feature_names or [str(i) for i in range(policy.action_dim)]
    for set_name, idx in sets.items():
        if idx.numel() == 0:
            continue
        maes = []
        for chunk in torch.split(idx, 1024):
            obs, action = buffer.frames(chunk)
            maes.append(policy.action_mae(obs, action) * chunk.numel())
        mae = (torch.stack(maes).sum(0) / idx.numel()).tolist()
        for name, value in zip(names, mae, strict=False):
            row[f"{set_name}_mae_{name}"] = value
        row[f"{set_name}_mae"] = sum(mae) / len(mae)
    policy.train()
    return row


def _evaluate_env(
    policy: IQLPolicy, preprocessor, postprocessor, env, cfg: FastTrainConfig, step: int
) -> dict:
    from lerobot_dough.training.gym_eval import env_returns

    returns = env_returns(policy, preprocessor, postprocessor, env, cfg.eval_episodes, cfg.eval_env_seed)
    row = {"step": step, "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns))}
    logger.info(
        "eval %s: return %.4g +- %.3g over %d episodes",
        cfg.eval_env,
        row["return_mean"],
        row["return_std"],
        len(returns),
    )
    return row


def _step_scheduler(scheduler: torch.optim.lr_scheduler.LRScheduler, first: bool) -> None:
    """The rate for the next step (the compiled step reads it from the optimiser). The compiled step updates
    the parameters without ``optimizer.step()``, so torch's check that it ran before the first scheduler
    step would warn, wrongly: the schedule loses no value."""
    if not first:
        scheduler.step()
        return
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Detected call of `lr_scheduler\.step\(\)` before")
        scheduler.step()


def _check_schedule_length(policy_cfg: IQLConfig, pretrained: Path, steps: int) -> None:
    """A learning-rate schedule spans the run's --steps: a resume with other steps would change its rate."""
    if policy_cfg.get_scheduler_preset() is None:
        return
    with open(pretrained / "fast_train_config.json") as f:
        planned = json.load(f)["steps"]
    if planned != steps:
        raise ValueError(
            f"--steps={steps} but the run being resumed planned {planned} steps, and its "
            f"optimizer_lr_schedule={policy_cfg.optimizer_lr_schedule!r} spans them: resume with "
            f"--steps={planned}, or start a new output_dir."
        )


def _push_repo(cfg: FastTrainConfig) -> str | None:
    """The Hub repo the trained policy goes to (``--policy.push_to_hub`` with ``--policy.repo_id``), or None.

    Checked here, before any work; without a repo id nothing is pushed (``push_to_hub`` is LeRobot's field,
    true by default, and ``lerobot-dough train`` needs no repo to train).
    """
    if not (cfg.policy.push_to_hub and cfg.policy.repo_id):
        return None
    check_hub_push(cfg.policy.repo_id, "--policy.repo_id", POLICY_NO_PUSH)
    return cfg.policy.repo_id


def _push(policy: IQLPolicy, cfg: FastTrainConfig, dataset: LeRobotDataset, ckpt: Path, repo_id: str) -> None:
    """Push the last checkpoint's policy, its card naming the Hub repo (the local card names the folder)."""
    try:  # LeRobot's card check asks the Hub; if it cannot, the upload below says so
        card = policy.generate_model_card(
            cfg.dataset.repo_id,
            policy.config.type,
            policy.config.license,
            policy.config.tags,
            cfg=cfg,
            dataset_meta=dataset.meta,
        )
    except Exception as err:
        logger.warning("model card for the Hub not built (%s); pushing the checkpoint's own card", err)
        card = None
    url = push_policy_folder(
        repo_id, ckpt / PRETRAINED_MODEL_DIR, private=bool(policy.config.private), card=card
    )
    logger.info("Pushed the policy to %s", url)


def train(cfg: FastTrainConfig) -> Path:
    """Train IQL on ``cfg.dataset`` and return the last checkpoint folder (pushed when asked: ``_push_repo``)."""
    push_repo = _push_repo(cfg)
    output_dir = Path(cfg.output_dir)
    last = output_dir / CHECKPOINTS_DIR / LAST_CHECKPOINT_LINK
    if cfg.resume and not last.exists():
        raise FileNotFoundError(f"--resume=true but there is no checkpoint at {last}.")
    if not cfg.resume and last.exists():
        raise FileExistsError(
            f"{output_dir} already holds checkpoints: pass --resume=true or a new output_dir."
        )
    output_dir.mkdir(parents=True, exist_ok=True)
    set_seed(cfg.seed)
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root)
    if cfg.resume:
        policy_cfg = IQLConfig.from_pretrained(last / PRETRAINED_MODEL_DIR)
        policy_cfg.pretrained_path = last / PRETRAINED_MODEL_DIR
        policy_cfg.device = cfg.policy.device
        # This run's command line decides the push, not the run being resumed.
        policy_cfg.push_to_hub, policy_cfg.repo_id = cfg.policy.push_to_hub, cfg.policy.repo_id
        policy_cfg.private = cfg.policy.private
        _check_schedule_length(policy_cfg, last / PRETRAINED_MODEL_DIR, cfg.steps)
    else:
        policy_cfg = cfg.policy
    policy: IQLPolicy = make_policy(policy_cfg, ds_meta=dataset.meta)
    device = torch.device(policy.config.device)
    preprocessor, postprocessor = make_pre_post_processors(
        policy.config,
        pretrained_path=str(last / PRETRAINED_MODEL_DIR) if cfg.resume else None,
        dataset_stats=None if cfg.resume else dataset.meta.stats,
    )
    buffer = build_buffer(cfg, dataset, policy, preprocessor, device)
    train_idx, test_idx, _ = _split_episodes(buffer, cfg)
    train_idx = _training_transitions(buffer, train_idx, policy.config)
    eval_sets = {"test": test_idx}
    if cfg.keyframes:
        if max(cfg.keyframes) >= len(buffer) or min(cfg.keyframes) < 0:
            raise ValueError(f"keyframes must be frame indices in [0, {len(buffer)}), got {cfg.keyframes}.")
        eval_sets["keyframes"] = torch.as_tensor(cfg.keyframes, device=device)
    elif buffer.keyframes is not None and buffer.keyframes.numel() > 0:
        eval_sets["keyframes"] = buffer.keyframes

    env = None
    if cfg.eval_env:
        from lerobot_dough.training.gym_eval import check_env_matches, make_eval_env

        env = make_eval_env(cfg.eval_env)
        check_env_matches(policy, env, cfg.eval_env)

    optimizer = build_optimizer(policy, fused=not cfg.compile)
    scheduler = build_scheduler(policy, optimizer, cfg.steps)
    step = 0
    if cfg.resume:
        step, optimizer, scheduler = load_training_state(last.resolve(), optimizer, scheduler)
        logger.info("Resumed from %s at step %d", last.resolve(), step)
    train_step = TrainStep(
        policy,
        optimizer,
        grad_clip_norm=policy.config.optimizer_grad_clip_norm,
        compile=cfg.compile,
        compile_mode=cfg.compile_mode,
    )

    policy.train()
    n_train = train_idx.numel()
    acc: torch.Tensor | None = None
    acc_steps = 0
    t0 = time.perf_counter()
    ckpt = last
    start = step
    with tqdm(total=cfg.steps, initial=step, desc="IQL", unit="step") as bar:
        while step < cfg.steps:
            idx = train_idx[torch.randint(n_train, (cfg.batch_size,), device=device)]
            metrics = train_step(*buffer.batch(idx))
            if scheduler is not None:
                _step_scheduler(scheduler, first=step == start)
            step += 1
            bar.update(1)
            acc = metrics.clone() if acc is None else acc + metrics
            acc_steps += 1
            if step % cfg.log_freq == 0 or step == cfg.steps:
                names = train_step.metric_names
                means = (acc / acc_steps).tolist()  # the one host sync of the log interval
                row = {"step": step, **dict(zip(names, means, strict=True))}
                row["steps_per_s"] = acc_steps / (time.perf_counter() - t0)
                row["lr"] = optimizer.param_groups[0]["lr"]
                logger.info(" ".join(f"{k}:{v:.4g}" for k, v in row.items()))
                _append_csv(output_dir / "train_metrics.csv", row)
                acc, acc_steps, t0 = None, 0, time.perf_counter()
            if (cfg.eval_freq > 0 and step % cfg.eval_freq == 0) or step == cfg.steps:
                row = _evaluate(policy, buffer, eval_sets, step)
                if len(row) > 1:
                    logger.info("eval " + " ".join(f"{k}:{v:.4g}" for k, v in row.items()))
                    _append_csv(output_dir / "eval_mae.csv", row)
                if env is not None:
                    _append_csv(
                        output_dir / "eval_env.csv",
                        _evaluate_env(policy, preprocessor, postprocessor, env, cfg, step),
                    )
            if (cfg.save_freq > 0 and step % cfg.save_freq == 0) or step == cfg.steps:
                ckpt = _save(policy, preprocessor, postprocessor, optimizer, scheduler, cfg, step)
    if env is not None:
        env.close()
    if push_repo is not None:
        _push(policy, cfg, dataset, ckpt, push_repo)
    return ckpt
