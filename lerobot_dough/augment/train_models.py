"""``lerobot-dough train-world-model``: train U_theta (dynamics) and/or U_psi (re-projection) on a dough dataset.

Writes to ``--output_dir``: ``world_model.pt`` / ``diffusion.pt`` checkpoints (refreshed at every evaluation),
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

from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.episodes import Episode, iter_episodes
from lerobot_dough.augment.generate import DIFFUSION_FILE, WORLD_MODEL_FILE
from lerobot_dough.augment.imaging import to_model
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig
from lerobot_dough.dataset.schema import load_dough_dataset
from lerobot_dough.dataset.splits import SPLITS_FILE, load_splits
from lerobot_dough.utils.cli import run_command

logger = logging.getLogger(__name__)
SPLIT_FILE = "split.json"


@dataclass
class TrainWorldModelConfig:
    repo_id: str = ""
    root: str | None = None
    output_dir: str = "outputs/world_model"
    #: both | dynamics | diffusion
    which: str = "both"
    #: model resolution (dataset images are resized; predictions are resized back for rewards)
    image_size: int = 128
    dynamics_channels: int = 36
    diffusion_channels: int = 26
    channel_mults: tuple[int, ...] = (1, 2, 4, 4)
    residual: bool = True
    #: extra loss weight on U_theta's dough pixels (0 = plain MSE as in the thesis; see world_model.py)
    dough_weight: float = 0.0
    #: paired random-resize-crop regularisation of U_theta (lower scale bound; 1 disables)
    dynamics_crop_min: float = 1.0
    #: random-resize-crop of U_psi's training images (the thesis's setting; causes magnification, 1 disables)
    diffusion_crop_min: float = 1.0
    steps_dynamics: int = 2000
    steps_diffusion: int = 2000
    batch_size: int = 32
    diffusion_batch_size: int = 64
    lr: float = 2e-4
    eval_every: int = 100
    #: stop each model's training after this many seconds (0 = no limit)
    time_budget_s: float = 0.0
    test_fraction: float = 0.17
    test_episodes: list[int] | None = None
    k: int = 20
    device: str = "cpu"
    seed: int = 0


def split_episodes(
    n: int, cfg: TrainWorldModelConfig, root: str | Path | None = None
) -> tuple[list[int], list[int], str]:
    """(train, test, where the split came from): ``--test_episodes``, else the dataset's split file under
    ``root``, else a seeded hold-out fraction."""
    if cfg.test_episodes is not None:
        test, source = sorted(set(cfg.test_episodes)), "--test_episodes"
    elif root is not None and (Path(root) / SPLITS_FILE).is_file():
        test, source = sorted(int(e) for e in load_splits(root)["test"]), SPLITS_FILE
    else:
        perm = np.random.default_rng(cfg.seed).permutation(n)
        n_test = min(n - 1, max(1, round(cfg.test_fraction * n))) if n > 1 else 0
        test, source = sorted(int(e) for e in perm[n - n_test :]), f"seeded {cfg.test_fraction:.0%} hold-out"
    bad = [e for e in test if not 0 <= e < n]
    if bad:
        raise ValueError(f"test episodes {bad} (from {source}) out of range: the dataset has {n} episodes")
    train = [e for e in range(n) if e not in set(test)]
    if not train:
        raise ValueError("no training episodes left after the test split")
    return train, test, source


@dataclass
class TransitionSet:
    """All (s, a, state, s') of some episodes at model resolution, as uint8 tensors (memory: n * 3 * h * w)."""

    images: torch.Tensor  # (n_frames, 3, h, w) uint8
    actions: torch.Tensor  # (n_frames, 4)
    states: torch.Tensor  # (n_frames, 4)
    src: torch.Tensor  # (n_transitions,) frame index of s_t; s_{t+1} is src + 1

    @classmethod
    def from_episodes(cls, episodes: list[Episode], size: int) -> TransitionSet:
        imgs, acts, sts, src = [], [], [], []
        offset = 0
        for ep in episodes:
            x = ((to_model(ep.images, size) + 1.0) * 127.5).round().to(torch.uint8)
            imgs.append(x)
            acts.append(torch.as_tensor(ep.actions))
            sts.append(torch.as_tensor(ep.states))
            src.append(torch.arange(offset, offset + ep.length - 1))
            offset += ep.length
        return cls(torch.cat(imgs), torch.cat(acts).float(), torch.cat(sts).float(), torch.cat(src))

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
    """A plain Adam loop: random batches, test loss every ``eval_every`` steps, checkpoint via ``save``."""
    gen = torch.Generator().manual_seed(cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    rows: list[dict] = []
    running: list[float] = []
    t0 = time.monotonic()
    from tqdm import tqdm

    bar = tqdm(range(1, steps + 1), desc=f"train {name}", unit="step", disable=None)
    for step in bar:
        model.train()
        idx = torch.randint(0, n_train, (min(batch_size, n_train),), generator=gen)
        loss = loss_fn(idx, "train", gen)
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
                        losses.append(float(loss_fn(tidx, "test", eval_gen)) * len(tidx))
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


def load_episodes(repo_id: str, root: str | None) -> list[Episode]:
    ds = load_dough_dataset(repo_id, root=root)
    return list(iter_episodes(ds))


def train_world_models(cfg: TrainWorldModelConfig) -> Path:
    if cfg.which not in ("both", "dynamics", "diffusion"):
        raise ValueError(f"--which must be both, dynamics or diffusion, got {cfg.which!r}")
    if not cfg.repo_id:
        raise ValueError("--repo_id is required")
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
        crop = (cfg.dynamics_crop_min, 1.0) if cfg.dynamics_crop_min < 1.0 else None
        world = WorldModel(
            WorldModelConfig(
                image_size=cfg.image_size,
                base_channels=cfg.dynamics_channels,
                channel_mults=tuple(cfg.channel_mults),
                residual=cfg.residual,
                crop_scale=crop,
                dough_weight=cfg.dough_weight,
            )
        ).to(device)

        def dyn_loss(idx, split, gen):
            data = train if split == "train" else test
            s, a, st, s2 = data.batch(idx, device)
            return world.loss(s, a, st, s2, generator=gen if split == "train" else None)

        rows = fit(
            world,
            dyn_loss,
            len(train),
            len(test) if test else 0,
            cfg.steps_dynamics,
            cfg.batch_size,
            cfg,
            lambda: torch.save(world.checkpoint(), wm_path),
            "dynamics",
        )
        _write_curve(rows, out, "dynamics", "U_theta (dynamics)")
    if cfg.which in ("both", "diffusion"):
        crop = (cfg.diffusion_crop_min, 1.0) if cfg.diffusion_crop_min < 1.0 else None
        diffusion = ReprojectionModel(
            DiffusionConfig(
                image_size=cfg.image_size,
                base_channels=cfg.diffusion_channels,
                channel_mults=tuple(cfg.channel_mults),
                crop_scale=crop,
            )
        ).to(device)

        def diff_loss(idx, split, gen):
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
            lambda: torch.save(diffusion.checkpoint(), dm_path),
            "diffusion",
        )
        _write_curve(rows, out, "diffusion", "U_psi (re-projection)")
    if world is None and wm_path.is_file():
        world = WorldModel.from_checkpoint(torch.load(wm_path, map_location="cpu", weights_only=False))
    if diffusion is None and dm_path.is_file():
        diffusion = ReprojectionModel.from_checkpoint(
            torch.load(dm_path, map_location="cpu", weights_only=False)
        )
    if world is not None:
        fig_ep = episodes[test_eps[0] if test_eps else train_eps[0]]
        _prediction_figure(
            fig_ep, world.cpu(), diffusion.cpu() if diffusion else None, cfg, out / "prediction.png"
        )
    logger.info("models and curves in %s", out)
    return out


def main(argv: list[str] | None = None) -> None:
    run_command(TrainWorldModelConfig, train_world_models, argv)


if __name__ == "__main__":
    main()
