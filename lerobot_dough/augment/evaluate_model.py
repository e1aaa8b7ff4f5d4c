"""``lerobot-dough evaluate-model``: thesis Table 6.1 on held-out test trajectories.

Every test trajectory is predicted from its s_0 and its *unperturbed* actions, autoregressively (each prediction
is the next input); the IoU between the dough masks (the reward pipeline's ``dough_mask`` at the policy image
size) of each predicted state and the true state is collected for t = 1..T (s_0 is not predicted, so it is left
out, as in the thesis). Reported: min / mean / median / max over all predicted states and over the last state of
each trajectory, for U_theta alone and with re-projection (the whole image, and with the dough kept).

Reference rows put the numbers in context:

* ``copy`` - the no-change baseline ``s_hat_t = s_0``: what a model that never moves the dough scores;
* ``previous`` - the one-step no-change baseline ``s_hat_t = s_{t-1}`` (true), the reference for ``one_step``;
* ``resize`` - the true states sent through the model resolution and back: what a perfect model below the
  policy image size would score if every image went through its resolution (``--keep_detail=false``; with the
  default ``true`` only the pixels the model changes do, so a model can beat this row);
* ``one_step`` - U_theta from the *true* s_t (teacher forcing): its one-step accuracy without compounding errors.

Failure-mode indicators (thesis 5.2.2 / 7.2), per row: ``area_ratio`` - dough area predicted / true of the last
states (> 1: magnification, < 1: shrinkage); ``light_drift`` - mean grey level predicted minus true outside the
dough masks, last states (lighting drift); ``static_change`` - on steps where the true dough does not change
(mask IoU of s_t and s_{t+1} >= 0.95), the mean 1 - IoU between consecutive *predicted* masks (the dough
changing without cause, e.g. a dent vanishing). Output: ``table_6_1.md`` and ``table_6_1.csv``.

``--static_repeats=N`` adds a probe of U_psi alone: every test s_0 is re-projected N times in a row (no action,
no U_theta), so the truth is the unchanged s_0 and any change - magnification (thesis 7.2: U_psi trained on
random-resize-crops), lighting drift, the dough reshaping - comes from the re-projection itself
(``static_reprojection.md``, the same columns).
"""

from __future__ import annotations

import csv
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lerobot_dough.augment.checkpoints import DIFFUSION_FILE, load_diffusion, load_world_model
from lerobot_dough.augment.diffusion import ReprojectionModel
from lerobot_dough.augment.episodes import Episode, read_episode
from lerobot_dough.augment.imaging import dough_masks, to_model, to_uint8
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.train_models import SPLIT_FILE
from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.reward import dough_mask, iou
from lerobot_dough.reward.iou import resize_for_reward

logger = logging.getLogger(__name__)
MODEL_MODES = ("none", "one_step", "all", "outside_dough")
REFERENCE_MODES = ("copy", "previous", "resize")
MODE_LABELS = {
    "copy": "no change (s_0 copied)",
    "previous": "no change, one step (true s_t-1)",
    "resize": "true states at model resolution",
    "none": "U_theta",
    "one_step": "U_theta one step from true s_t",
    "all": "U_theta + U_psi",
    "outside_dough": "U_theta + U_psi (dough kept)",
}
#: true steps whose dough mask IoU is at least this count as "nothing happened to the dough"
STATIC_IOU = 0.95


@dataclass
class EvaluateModelConfig:
    #: Repo id of the dough dataset whose test trajectories are predicted (required).
    repo_id: str = ""
    #: Local dataset folder; None = the LeRobot home / Hub cache.
    root: str | None = None
    #: Folder with world_model.safetensors (and diffusion.safetensors) from `lerobot-dough train-world-model`.
    models_dir: str = "outputs/world_model"
    #: Folder for the table (.md / .csv); defaults to models_dir.
    output_dir: str | None = None
    #: test episodes; default: the test split saved by train-world-model
    episodes: list[int] | None = None
    #: Rows of the table, some of: copy | previous | resize | none | one_step | all | outside_dough;
    #: default: copy, previous, resize, none, one_step and (with U_psi) all, outside_dough.
    modes: list[str] | None = None
    #: Re-projection depth K of U_psi (forward diffusion to step K, then K reverse steps).
    k: int = 20
    #: snap every predicted state to the colours of its trajectory's s_0 before feeding it back (model_aug.py)
    snap: bool = False
    #: keep the images at the dataset's resolution between steps (ModelAugConfig.keep_detail); false: the
    #: model's resolution, every step shrunk and enlarged
    keep_detail: bool = True
    #: Test trajectories predicted together.
    batch_size: int = 16
    #: Torch device of the models ("cpu", "cuda", "cuda:0", ...).
    device: str = "cpu"
    #: Seed of the re-projection noise.
    seed: int = 0
    #: re-project each test s_0 this many times in a row without U_theta (0 = skip this U_psi probe)
    static_repeats: int = 0


def _mask(image: np.ndarray) -> np.ndarray:
    return dough_mask(resize_for_reward(image, POLICY_IMAGE_SIZE))


def _grey(image: np.ndarray) -> np.ndarray:
    return resize_for_reward(image, POLICY_IMAGE_SIZE).astype(np.float64).mean(axis=-1)


def trajectory_metrics(true: np.ndarray, pred: np.ndarray) -> dict[str, object]:
    """Per-trajectory metrics of a predicted image sequence ``pred`` against ``true`` (both (n, H, W, 3), the
    first image being s_0): IoUs for t = 1..T, last-state area ratio and light drift, and the dough changes
    between consecutive predictions on the steps where the true dough stays put."""
    if len(true) != len(pred) or len(true) < 2:
        raise ValueError(f"need two aligned sequences of >= 2 images, got {len(true)} and {len(pred)}")
    masks_t = [_mask(im) for im in true]
    masks_p = [_mask(im) for im in pred]
    ious = np.array([iou(a, b) for a, b in zip(masks_t[1:], masks_p[1:], strict=True)])
    area_t = masks_t[-1].sum()
    ratio = float(masks_p[-1].sum() / area_t) if area_t else float("nan")
    outside = ~(masks_t[-1] | masks_p[-1])
    drift = float((_grey(pred[-1]) - _grey(true[-1]))[outside].mean()) if outside.any() else float("nan")
    static = [
        1.0 - iou(masks_p[t], masks_p[t + 1])
        for t in range(1, len(true) - 1)  # t = 0 is s_0 itself, identical in every row
        if iou(masks_t[t], masks_t[t + 1]) >= STATIC_IOU
    ]
    return {"ious": ious, "area_ratio": ratio, "light_drift": drift, "static_change": static}


def _stats(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return {"min": float("nan"), "mean": float("nan"), "median": float("nan"), "max": float("nan")}
    return {
        "min": float(values.min()),
        "mean": float(values.mean()),
        "median": float(np.median(values)),
        "max": float(values.max()),
    }


def summarise(metrics: list[dict[str, object]]) -> dict[str, object]:
    """Table 6.1 statistics over the trajectories' metrics."""
    ious = [m["ious"] for m in metrics]
    static = [v for m in metrics for v in m["static_change"]]  # type: ignore[attr-defined]
    return {
        "all": _stats(np.concatenate(ious)),
        "last": _stats(np.asarray([v[-1] for v in ious])),
        "area_ratio_last": float(np.nanmean([m["area_ratio"] for m in metrics])),
        "light_drift_last": float(np.nanmean([m["light_drift"] for m in metrics])),
        "static_change": float(np.mean(static)) if static else float("nan"),
        "static_steps": len(static),
        "states": int(sum(len(v) for v in ious)),
        "trajectories": len(metrics),
    }


def reference_predictions(mode: str, episode: Episode, size: int) -> np.ndarray:
    """The image sequence of a reference row: ``copy`` (s_0 repeated), ``previous`` (the true images shifted by
    one step) or ``resize`` (the truth via ``size`` px)."""
    if mode == "copy":
        return np.repeat(episode.images[:1], episode.length, axis=0)
    if mode == "previous":
        return np.concatenate([episode.images[:1], episode.images[:-1]])
    if mode == "resize":
        return to_uint8(to_model(episode.images, size), episode.images.shape[1])
    raise ValueError(f"not a reference mode: {mode!r}")


def one_step_predictions(augmenter: ModelAugmenter, episode: Episode) -> np.ndarray:
    """U_theta applied to every *true* s_t of the episode (teacher forcing); the first image is s_0."""
    pred = augmenter.one_step(episode.images[:-1], episode.actions[:-1], episode.states[:-1])
    return np.concatenate([episode.images[:1], pred])


def evaluate_rollouts(augmenter: ModelAugmenter, episodes: list[Episode], seed: int = 0) -> dict[str, object]:
    """Autoregressive rollouts of ``episodes`` (batched) scored against the truth."""
    gen = torch.Generator().manual_seed(seed)
    metrics = []
    bs = augmenter.config.batch_size
    for start in range(0, len(episodes), bs):
        batch = episodes[start : start + bs]
        preds = augmenter.rollout(
            np.stack([ep.images[0] for ep in batch]),
            [ep.actions for ep in batch],
            [ep.states for ep in batch],
            gen,
        )
        metrics += [trajectory_metrics(ep.images, pred) for ep, pred in zip(batch, preds, strict=True)]
    return summarise(metrics)


@torch.inference_mode()
def static_reprojection(
    diffusion: ReprojectionModel,
    images: np.ndarray,
    repeats: int,
    k: int,
    reproject: str,
    seed: int = 0,
) -> dict[str, object]:
    """Re-project ``images`` (B, H, W, 3) ``repeats`` times in a row with U_psi alone and score the sequences
    against the unchanged images (see the module docstring)."""
    if repeats < 1:
        raise ValueError(f"static_repeats must be >= 1, got {repeats}")
    if reproject not in ("all", "outside_dough"):
        raise ValueError(f"reproject must be 'all' or 'outside_dough', got {reproject!r}")
    device = next(diffusion.parameters()).device
    gen = torch.Generator().manual_seed(seed)
    size = diffusion.config.image_size
    x = to_model(images, size, device)
    seqs = [[im] for im in images]
    for _ in range(repeats):
        keep = dough_masks(x, 1) if reproject == "outside_dough" else None
        x = diffusion.reproject(x, k, generator=gen, keep_mask=keep)
        for seq, im in zip(seqs, to_uint8(x, images.shape[1]), strict=True):
            seq.append(im)
    true = [np.repeat(im[None], repeats + 1, axis=0) for im in images]
    return summarise([trajectory_metrics(t, np.stack(p)) for t, p in zip(true, seqs, strict=True)])


def evaluate_model(cfg: EvaluateModelConfig) -> dict[str, dict]:
    if not cfg.repo_id:
        raise ValueError("--repo_id is required")
    models = Path(cfg.models_dir)
    out = Path(cfg.output_dir or models)
    out.mkdir(parents=True, exist_ok=True)
    ds = load_dough_dataset(cfg.repo_id, root=cfg.root)
    episodes = cfg.episodes
    if episodes is None:
        split = models / SPLIT_FILE
        if not split.is_file():
            raise FileNotFoundError(f"no --episodes given and no {SPLIT_FILE} in {models}")
        episodes = json.loads(split.read_text())["test"]
    if not episodes:
        raise ValueError("no test episodes to evaluate")
    test = [read_episode(ds, e) for e in episodes]
    short = [ep.index for ep in test if ep.length < 2]
    if short:
        raise ValueError(f"episodes {short} have no transition to predict")
    world = load_world_model(models)
    diffusion = load_diffusion(models)
    default = [*REFERENCE_MODES, "none", "one_step"] + (["all", "outside_dough"] if diffusion else [])
    modes = cfg.modes or default
    unknown = [m for m in modes if m not in MODE_LABELS]
    if unknown:
        raise ValueError(f"unknown mode(s) {unknown}; expected some of {list(MODE_LABELS)}")
    results: dict[str, dict] = {}
    for mode in modes:
        t0 = time.monotonic()
        if mode in REFERENCE_MODES:
            size = world.config.image_size
            results[mode] = summarise(
                [trajectory_metrics(ep.images, reference_predictions(mode, ep, size)) for ep in test]
            )
        else:
            aug = ModelAugmenter(
                world,
                diffusion,
                ModelAugConfig(
                    k=cfg.k,
                    reproject="none" if mode == "one_step" else mode,  # type: ignore[arg-type]
                    batch_size=cfg.batch_size,
                    snap=cfg.snap,
                    keep_detail=cfg.keep_detail,
                ),
                device=cfg.device,
            )
            if mode == "one_step":
                results[mode] = summarise(
                    [trajectory_metrics(ep.images, one_step_predictions(aug, ep)) for ep in test]
                )
            else:
                results[mode] = evaluate_rollouts(aug, test, cfg.seed)
        results[mode]["seconds"] = round(time.monotonic() - t0, 1)
        logger.info(
            "%s: mean IoU all %.4f, last %.4f (%.0f s)",
            mode,
            results[mode]["all"]["mean"],
            results[mode]["last"]["mean"],
            results[mode]["seconds"],
        )
    write_table(results, out)
    if cfg.static_repeats > 0:
        if diffusion is None:
            raise FileNotFoundError(f"--static_repeats needs {DIFFUSION_FILE} in {models}")
        diffusion = diffusion.to(cfg.device).eval()
        s0 = np.stack([ep.images[0] for ep in test])
        static = {
            mode: static_reprojection(diffusion, s0, cfg.static_repeats, cfg.k, mode, cfg.seed)
            for mode in ("all", "outside_dough")
        }
        write_table(static, out, name="static_reprojection", labels=STATIC_LABELS)
    return results


STATIC_LABELS = {"all": "U_psi, whole image", "outside_dough": "U_psi, dough kept"}


def write_table(
    results: dict[str, dict], out: Path, name: str = "table_6_1", labels: dict[str, str] = MODE_LABELS
) -> None:
    lines = [
        "| model | IoU over | n | min | mean | median | max | area ratio (last) | light drift (last) "
        "| static change |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    rows = []
    for mode, res in results.items():
        for which, label in (("all", "all states"), ("last", "last state")):
            s = res[which]
            n = res["states"] if which == "all" else res["trajectories"]
            lines.append(
                f"| {labels[mode]} | {label} | {n} | "
                f"{s['min']:.4f} | {s['mean']:.4f} | {s['median']:.4f} | {s['max']:.4f} | "
                f"{res['area_ratio_last']:.3f} | {res['light_drift_last']:+.1f} | {res['static_change']:.3f} |"
            )
            rows.append(
                {
                    "model": mode,
                    "iou": which,
                    "n": n,
                    **s,
                    "area_ratio_last": res["area_ratio_last"],
                    "light_drift_last": res["light_drift_last"],
                    "static_change": res["static_change"],
                    "static_steps": res["static_steps"],
                }
            )
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    with open(out / f"{name}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print("\n".join(lines))
