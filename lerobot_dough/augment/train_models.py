"""``lerobot-dough train-world-model``: train U_theta (dynamics) and/or U_psi (re-projection) on a dough dataset.

Writes to ``--output_dir``: the U_theta and U_psi checkpoints, ``world_model.safetensors`` + ``world_model.json``
and ``diffusion.safetensors`` + ``diffusion.json`` (see checkpoints.py; refreshed at every evaluation),
``losses_dynamics.csv|png`` and ``losses_diffusion.csv|png`` (train and test loss: thesis Figs. 5.5, 5.8),
``split.json`` (the train/test episodes, reused by ``evaluate-model``) and ``prediction.png``: a test trajectory
predicted from s_0 and its actions by U_theta alone and with re-projection, under the ground truth (Figs. 5.6,
5.7). The test split is, in this order: ``--test_episodes``; the dataset's goal-stratified split file
(``meta/dough_splits.json``, written by ``lerobot-dough collect``), so that the world models and the policies hold
out the same episodes; else the last ``test_fraction`` of a seeded permutation of the episodes.

On a GPU, thesis-scale training (``--steps_dynamics=193000 --steps_diffusion=50000 --device=cuda``) reaches the
reported converged losses; on a CPU, ``--image_size=64 --time_budget_s=...`` gives a small model in minutes.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lerobot_dough.augment.checkpoints import (
    DIFFUSION_FILE,
    WORLD_MODEL,
    WORLD_MODEL_FILE,
    load_diffusion,
    load_model,
    load_world_model,
    model_file,
    save_model,
)
from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.episodes import Episode, iter_episodes
from lerobot_dough.augment.imaging import mirror_batch, to_model
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.unet import widen_model
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.splits import SPLIT_SEED, TEST_FRACTION, choose_test_episodes
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

#: Linear learning-rate warm-up over this many first steps of each model's training.
WARMUP_STEPS = 20
SPLIT_FILE = "split.json"


@dataclass
class TrainWorldModelConfig:
    #: Repo id of the dough dataset the models learn from (required).
    repo_id: str = ""
    #: Local dataset folder; None = the LeRobot home / Hub cache.
    root: str | None = None
    #: Folder for the checkpoints (world_model.safetensors/.json, diffusion.safetensors/.json), the loss curves,
    #: split.json and prediction.png.
    output_dir: str = "outputs/world_model"
    #: Models to train: both | dynamics (U_theta) | diffusion (U_psi).
    which: str = "both"
    #: Model resolution in px (dataset images are resized to it; predictions are resized back for rewards).
    image_size: int = 128
    #: Base channel count of U_theta, the dynamics U-Net.
    dynamics_channels: int = 36
    #: Base channel count of U_psi, the re-projection diffusion U-Net.
    diffusion_channels: int = 26
    #: Channel multiplier of each U-Net level (one level per entry; the image halves once per extra level).
    channel_mults: tuple[int, ...] = (1, 2, 4, 4)
    #: Extra loss weight w on U_theta's dough pixels: their squared error counts 1 + w times (0 = plain MSE).
    dough_weight: float = 0.0
    #: Lower scale bound of U_theta's paired random-resize-crop (s_t and s_{t+1} share the window; 1 = off).
    dynamics_crop_min: float = 1.0
    #: Mirror each U_theta training window left-right with probability 0.5 (x -> 1 - x, gamma -> -gamma); for
    #: a mirror-symmetric cell such as the simulator's, not for a real cell with one-sided light.
    dynamics_flip: bool = False
    #: Training steps of U_theta.
    steps_dynamics: int = 2000
    #: Training steps of U_psi.
    steps_diffusion: int = 2000
    #: Batch size of U_theta's training (windows of transitions).
    batch_size: int = 32
    #: Batch size of U_psi's training (images).
    diffusion_batch_size: int = 64
    #: Peak AdamW learning rate of both models (20 warm-up steps, then a cosine to 0 at the end of the steps or
    #: of the time budget, whichever comes first).
    lr: float = 2e-4
    #: U_theta's loss unrolls this many steps from the true s_t with the true actions, each prediction being
    #: the next input (1 = the thesis's one-step loss).
    unroll_steps: int = 4
    #: Push-forward variant of the unroll: no gradient through its earlier steps (false: through all of them).
    unroll_detach: bool = False
    #: Fraction of the run (steps or time budget) trained one-step before the unroll starts.
    unroll_from: float = 0.5
    #: Test loss (and a loss-curve row) every N steps.
    eval_every: int = 100
    #: Stop each model's training after this many seconds (0 = no limit).
    time_budget_s: float = 0.0
    #: Fraction of episodes held out for testing when neither --test_episodes nor a split file is given (the
    #: thesis's 20 of 116, drawn with the fixed split seed, as the policy trainer).
    test_fraction: float = TEST_FRACTION
    #: Test episodes; default: the dataset's meta/dough_splits.json, else a seeded --test_fraction hold-out.
    test_episodes: list[int] | None = None
    #: Fine-tune U_theta from this world_model.safetensors: its architecture and crop settings replace the size
    #: flags; a fresh optimiser and schedule run over the new steps or budget.
    init_dynamics: str | None = None
    #: Grow the --init_dynamics checkpoint this many times wider before training, computing the same function
    #: at the start (Net2WiderNet).
    widen: int = 1
    #: prediction.png: re-projection depth K of U_psi.
    k: int = 20
    #: Torch device for training ("cpu", "cuda", "cuda:0", ...).
    device: str = "cpu"
    #: Seed of the initialisation and the batches.
    seed: int = 0


def split_episodes(
    n: int, cfg: TrainWorldModelConfig, root: str | Path | None = None
) -> tuple[list[int], list[int], str]:
    """(train, test, where the split came from) of ``n`` episodes by the shared rule
    (``dataset.splits.choose_test_episodes``): ``--test_episodes``, else the dataset's split file under ``root``,
    else a ``--test_fraction`` hold-out seeded by ``SPLIT_SEED`` (not ``--seed``: every seed holds out the same)."""
    return choose_test_episodes(range(n), cfg.test_episodes, root, cfg.test_fraction, SPLIT_SEED)


@dataclass
class TransitionSet:
    """All (s, a, state, s') of some episodes at model resolution, as uint8 tensors (memory: n * 3 * h * w)."""

    images: torch.Tensor  # (n_frames, 3, h, w) uint8
    actions: torch.Tensor  # (n_frames, 4)
    states: torch.Tensor  # (n_frames, 4)
    src: torch.Tensor  # (n_transitions,) frame index of s_t; s_{t+1} is src + 1
    last: torch.Tensor  # (n_frames,) frame index of the last (terminal) frame of each frame's episode

    @classmethod
    def from_episodes(cls, episodes: list[Episode], size: int) -> TransitionSet:
        imgs, acts, sts, src, last = [], [], [], [], []
        offset = 0
        for ep in episodes:
            x = ((to_model(ep.images, size) + 1.0) * 127.5).round().to(torch.uint8)
            imgs.append(x)
            acts.append(torch.as_tensor(ep.actions))
            sts.append(torch.as_tensor(ep.states))
            src.append(torch.arange(offset, offset + ep.length - 1))
            last.append(torch.full((ep.length,), offset + ep.length - 1))
            offset += ep.length
        return cls(
            torch.cat(imgs), torch.cat(acts).float(), torch.cat(sts).float(), torch.cat(src), torch.cat(last)
        )

    def __len__(self) -> int:
        return len(self.src)

    def frames(self, idx: torch.Tensor, device: torch.device) -> torch.Tensor:
        return self.images[idx].to(device).float() / 127.5 - 1.0

    def batch(self, idx: torch.Tensor, device: torch.device):
        i = self.src[idx]
        return (
            self.frames(i, device),
            self.actions[i].to(device),
            self.states[i].to(device),
            self.frames(i + 1, device),
        )

    def windows(self, idx: torch.Tensor, k: int, device: torch.device):
        """k consecutive transitions of one episode from each s_t = ``src[idx]``: frames (B, k + 1, 3, h, w),
        actions and states (B, k, 4), and valid (B, k). Steps past the episode's end are invalid and repeat its
        last frame, so a window never reaches into the next episode."""
        if k < 1:
            raise ValueError(f"unroll_steps must be >= 1, got {k}")
        start = self.src[idx]
        steps = torch.arange(k + 1)
        frame = torch.minimum(start[:, None] + steps, self.last[start][:, None])  # (B, k + 1)
        valid = (start[:, None] + steps[1:]) <= self.last[start][:, None]
        b = len(idx)
        images = self.frames(frame.flatten(), device).reshape(b, k + 1, *self.images.shape[1:])
        src = frame[:, :k]
        return images, self.actions[src].to(device), self.states[src].to(device), valid.to(device)


def _plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = [r["step"] for r in rows]
    ax.plot(steps, [r["train_loss"] for r in rows], label="train")
    test = [(r["step"], r["test_loss"]) for r in rows if not math.isnan(r["test_loss"])]
    if test:
        ax.plot(*zip(*test, strict=True), label="test")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("MSE loss")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _write_curve(rows: list[dict], out: Path, name: str, title: str) -> None:
    with open(out / f"losses_{name}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["step", "epoch", "train_loss", "test_loss", "seconds"])
        writer.writeheader()
        writer.writerows(rows)
    _plot(rows, out / f"losses_{name}.png", title)


def progress(cfg: TrainWorldModelConfig, step: int, steps: int, elapsed_s: float) -> float:
    """How far a run is, in [0, 1]: through its steps or its time budget, whichever is further."""
    frac = step / steps
    if cfg.time_budget_s > 0:
        frac = max(frac, elapsed_s / cfg.time_budget_s)
    return min(frac, 1.0)


def learning_rate(cfg: TrainWorldModelConfig, step: int, frac: float) -> float:
    """Linear warm-up, then cosine decay to 0 at the end of the run (``frac`` = :func:`progress`), so that a
    budget-limited run still ends on a small step size instead of stopping mid-plateau."""
    warm = min(1.0, step / WARMUP_STEPS)
    return cfg.lr * warm * 0.5 * (1.0 + math.cos(math.pi * frac))


def fit(
    model: torch.nn.Module,
    loss_fn,
    n_train: int,
    n_test: int,
    steps: int,
    batch_size: int,
    cfg: TrainWorldModelConfig,
    save,
    name: str,
) -> list[dict]:
    """An AdamW loop: random batches, test loss every ``eval_every`` steps, checkpoint via ``save``.
    ``loss_fn(idx, split, generator, frac)`` gets the run's :func:`progress` (``frac``; 1 for test losses)."""
    gen = torch.Generator().manual_seed(cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    rows: list[dict] = []
    running: list[float] = []
    t0 = time.monotonic()
    from tqdm import tqdm

    bar = tqdm(range(1, steps + 1), desc=f"train {name}", unit="step", disable=None)
    for step in bar:
        model.train()
        frac = progress(cfg, step - 1, steps, time.monotonic() - t0)
        for group in opt.param_groups:
            group["lr"] = learning_rate(cfg, step, frac)
        idx = torch.randint(0, n_train, (min(batch_size, n_train),), generator=gen)
        loss = loss_fn(idx, "train", gen, frac)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        running.append(float(loss.detach()))
        out_of_time = cfg.time_budget_s > 0 and time.monotonic() - t0 > cfg.time_budget_s
        if step % cfg.eval_every == 0 or step == steps or out_of_time:
            test_loss = float("nan")
            if n_test:
                model.eval()
                eval_gen = torch.Generator().manual_seed(cfg.seed + 1)  # same noise at every evaluation
                with torch.no_grad():
                    losses = []
                    for start in range(0, min(n_test, 256), batch_size):
                        tidx = torch.arange(start, min(start + batch_size, n_test, 256))
                        losses.append(float(loss_fn(tidx, "test", eval_gen, 1.0)) * len(tidx))
                    test_loss = sum(losses) / min(n_test, 256)
            rows.append(
                {
                    "step": step,
                    "epoch": round(step * batch_size / n_train, 3),
                    "train_loss": float(np.mean(running)),
                    "test_loss": test_loss,
                    "seconds": round(time.monotonic() - t0, 1),
                }
            )
            running = []
            bar.set_postfix(train=f"{rows[-1]['train_loss']:.4f}", test=f"{test_loss:.4f}")
            if bar.disable:  # no terminal (e.g. output sent to a log file): progress as log lines instead
                logger.info(
                    "%s step %d/%s: train loss %.5f, test loss %.5f, %.0f s",
                    name,
                    step,
                    steps,
                    rows[-1]["train_loss"],
                    test_loss,
                    rows[-1]["seconds"],
                )
            save()
        if out_of_time:
            logger.info("%s: time budget reached after %d steps", name, step)
            break
    return rows


def _prediction_figure(
    episode: Episode,
    world: WorldModel,
    diffusion: ReprojectionModel | None,
    cfg: TrainWorldModelConfig,
    path: Path,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = {"ground truth": episode.images}
    modes = ["none"] + (["all", "outside_dough"] if diffusion is not None else [])
    labels = {"none": "U_theta", "all": "U_theta + U_psi", "outside_dough": "U_theta + U_psi (dough kept)"}
    for mode in modes:
        aug = ModelAugmenter(world, diffusion, ModelAugConfig(k=cfg.k, reproject=mode), device="cpu")
        gen = torch.Generator().manual_seed(cfg.seed)
        rows[labels[mode]] = aug.rollout(episode.images[:1], [episode.actions], [episode.states], gen)[0]
    n = episode.length
    cols = min(n, 12)
    pick = np.linspace(0, n - 1, cols).round().astype(int)
    fig, axes = plt.subplots(len(rows), cols, figsize=(1.3 * cols, 1.4 * len(rows)), squeeze=False)
    for r, (label, imgs) in enumerate(rows.items()):
        for c, t in enumerate(pick):
            ax = axes[r][c]
            ax.imshow(imgs[t])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t={t}", fontsize=8)
            if c == 0:
                ax.set_ylabel(label, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _init_dynamics(cfg: TrainWorldModelConfig) -> WorldModel:
    """U_theta from ``--init_dynamics``, grown ``--widen`` times; it must work at the run's ``--image_size`` (the
    data is resized to it)."""
    model = load_model(cfg.init_dynamics, WORLD_MODEL)
    if model.config.image_size != cfg.image_size:
        raise DoughUserError(
            f"{cfg.init_dynamics} works at {model.config.image_size} px but --image_size is {cfg.image_size}"
        )
    if cfg.widen > 1:
        model = widen_model(model, cfg.widen, generator=torch.Generator().manual_seed(cfg.seed))
    return model  # type: ignore[return-value]


def check_sizes(cfg: TrainWorldModelConfig) -> None:
    """Sizes and counts that would otherwise fail deep inside the first training step, named by flag."""
    positive = ("image_size", "batch_size", "diffusion_batch_size", "dynamics_channels", "diffusion_channels")
    for name in positive:
        if getattr(cfg, name) < 1:
            raise DoughUserError(f"--{name} must be >= 1, got {getattr(cfg, name)}")
    for name in ("steps_dynamics", "steps_diffusion", "time_budget_s"):
        if getattr(cfg, name) < 0:
            raise DoughUserError(f"--{name} must be >= 0, got {getattr(cfg, name)}")
    if cfg.eval_every < 1 or cfg.k < 1:
        raise DoughUserError(f"--eval_every and --k must be >= 1, got {cfg.eval_every} and {cfg.k}")
    if not 0.0 <= cfg.test_fraction < 1.0:
        raise DoughUserError(f"--test_fraction must be in [0, 1), got {cfg.test_fraction}")
    factor = 2 ** (len(cfg.channel_mults) - 1)  # the U-Net halves the image once per extra level
    if not cfg.init_dynamics and cfg.image_size % factor:
        raise DoughUserError(
            f"--image_size={cfg.image_size} must be a multiple of {factor} for --channel_mults="
            f"{list(cfg.channel_mults)} (the U-Net halves the image {factor.bit_length() - 1} times)"
        )


def train_world_models(cfg: TrainWorldModelConfig) -> Path:
    check_sizes(cfg)
    if cfg.which not in ("both", "dynamics", "diffusion"):
        raise DoughUserError(f"--which must be both, dynamics or diffusion, got {cfg.which!r}")
    if not cfg.repo_id:
        raise DoughUserError("--repo_id is required")
    if cfg.unroll_steps < 1 or not 0.0 <= cfg.unroll_from <= 1.0:
        raise DoughUserError(
            f"need --unroll_steps >= 1 and --unroll_from in [0, 1], got {cfg.unroll_steps} and {cfg.unroll_from}"
        )
    if cfg.widen < 1 or (cfg.widen > 1 and not cfg.init_dynamics):
        raise DoughUserError(
            f"--widen={cfg.widen} needs to be >= 1, and > 1 only with --init_dynamics (it grows a trained "
            "checkpoint; a fresh model takes its width from --dynamics_channels)"
        )
    try:  # read before the data is, so that a wrong path or size fails at once
        init_world = _init_dynamics(cfg) if cfg.init_dynamics else None
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"--init_dynamics: {exc}") from None
    torch.manual_seed(cfg.seed)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds = load_dough_dataset(cfg.repo_id, root=cfg.root)
    episodes = list(iter_episodes(ds))
    train_eps, test_eps, split_source = split_episodes(len(episodes), cfg, ds.root)
    logger.info("test split (%s): episodes %s", split_source, test_eps)
    (out / SPLIT_FILE).write_text(json.dumps({"train": train_eps, "test": test_eps, "source": split_source}))
    device = torch.device(cfg.device)
    train = TransitionSet.from_episodes([episodes[i] for i in train_eps], cfg.image_size)
    test = TransitionSet.from_episodes([episodes[i] for i in test_eps], cfg.image_size) if test_eps else None
    logger.info(
        "%d train / %d test transitions at %d px", len(train), len(test) if test else 0, cfg.image_size
    )
    world = diffusion = None
    wm_path, dm_path = out / WORLD_MODEL_FILE, out / DIFFUSION_FILE
    if cfg.which in ("both", "dynamics"):
        if init_world is not None:
            world = init_world
        else:
            crop = (cfg.dynamics_crop_min, 1.0) if cfg.dynamics_crop_min < 1.0 else None
            world = WorldModel(
                WorldModelConfig(
                    image_size=cfg.image_size,
                    base_channels=cfg.dynamics_channels,
                    channel_mults=tuple(cfg.channel_mults),
                    crop_scale=crop,
                    dough_weight=cfg.dough_weight,
                )
            )
        world = world.to(device)

        def dyn_loss(idx, split, gen, frac):
            data = train if split == "train" else test
            k = cfg.unroll_steps if frac >= cfg.unroll_from else 1
            frames, a, st, valid = data.windows(idx, k, device)
            if split == "train" and cfg.dynamics_flip:
                flip = torch.rand(len(idx), generator=gen) < 0.5
                frames, (a, st) = mirror_batch(frames, [a, st], flip.to(device))
            return world.unrolled_loss(
                frames, a, st, valid, generator=gen if split == "train" else None, detach=cfg.unroll_detach
            )

        rows = fit(
            world,
            dyn_loss,
            len(train),
            len(test) if test else 0,
            cfg.steps_dynamics,
            cfg.batch_size,
            cfg,
            lambda: save_model(world, wm_path),
            "dynamics",
        )
        _write_curve(rows, out, "dynamics", "U_theta (dynamics)")
    if cfg.which in ("both", "diffusion"):
        diffusion = ReprojectionModel(
            DiffusionConfig(
                image_size=cfg.image_size,
                base_channels=cfg.diffusion_channels,
                channel_mults=tuple(cfg.channel_mults),
            )
        ).to(device)

        def diff_loss(idx, split, gen, frac):
            data = train if split == "train" else test
            return diffusion.loss(data.frames(idx % len(data.images), device), generator=gen)

        rows = fit(
            diffusion,
            diff_loss,
            len(train.images),
            len(test.images) if test else 0,
            cfg.steps_diffusion,
            cfg.diffusion_batch_size,
            cfg,
            lambda: save_model(diffusion, dm_path),
            "diffusion",
        )
        _write_curve(rows, out, "diffusion", "U_psi (re-projection)")
    # A run of one model draws prediction.png with the other one from an earlier run into the same folder.
    if world is None and model_file(out, WORLD_MODEL) is not None:
        world = load_world_model(out)
    if diffusion is None:
        diffusion = load_diffusion(out)
    if world is not None:
        fig_ep = episodes[test_eps[0] if test_eps else train_eps[0]]
        _prediction_figure(
            fig_ep, world.cpu(), diffusion.cpu() if diffusion else None, cfg, out / "prediction.png"
        )
    logger.info("models and curves in %s", out)
    return out
