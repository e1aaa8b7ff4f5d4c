"""``lerobot-dough evaluate-model``: thesis Table 6.1 on held-out test trajectories.

Every test trajectory is predicted from its s_0 and its *unperturbed* actions; the IoU between the dough masks
(the reward pipeline's ``dough_mask`` at the policy image size) of each predicted state and the true state is
collected for t = 1..T (s_0 is not predicted, so it is left out, as in the thesis). Reported: min / mean /
median / max over all predicted states and over the last state of each trajectory, for U_theta alone and with
re-projection (the whole image, and with the dough kept), plus the dough-area ratio predicted / true of the last
states as a magnification / shrinkage indicator. Output: ``table_6_1.md`` and ``table_6_1.csv``.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lerobot_dough.augment.diffusion import ReprojectionModel
from lerobot_dough.augment.episodes import Episode, read_episode
from lerobot_dough.augment.generate import DIFFUSION_FILE, WORLD_MODEL_FILE
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.train_models import SPLIT_FILE
from lerobot_dough.augment.world_model import WorldModel
from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.dataset.schema import load_dough_dataset
from lerobot_dough.reward import dough_mask, iou
from lerobot_dough.reward.iou import resize_for_reward
from lerobot_dough.utils.cli import run_command

logger = logging.getLogger(__name__)
MODE_LABELS = {"none": "U_theta", "all": "U_theta + U_psi", "outside_dough": "U_theta + U_psi (dough kept)"}


@dataclass
class EvaluateModelConfig:
    repo_id: str = ""
    root: str | None = None
    models_dir: str = "outputs/world_model"
    #: defaults to models_dir
    output_dir: str | None = None
    #: test episodes; default: the test split saved by train-world-model
    episodes: list[int] | None = None
    modes: list[str] | None = None
    k: int = 20
    batch_size: int = 16
    device: str = "cpu"
    seed: int = 0


def _mask(image: np.ndarray) -> np.ndarray:
    return dough_mask(resize_for_reward(image, POLICY_IMAGE_SIZE))


def trajectory_ious(true: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, float]:
    """IoU of dough masks for t = 1..T and the last state's area ratio predicted / true."""
    masks_t = [_mask(im) for im in true[1:]]
    masks_p = [_mask(im) for im in pred[1:]]
    ious = np.array([iou(a, b) for a, b in zip(masks_t, masks_p, strict=True)])
    area_t = masks_t[-1].sum()
    ratio = float(masks_p[-1].sum() / area_t) if area_t else float("nan")
    return ious, ratio


def _stats(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return {"min": float("nan"), "mean": float("nan"), "median": float("nan"), "max": float("nan")}
    return {
        "min": float(values.min()),
        "mean": float(values.mean()),
        "median": float(np.median(values)),
        "max": float(values.max()),
    }


def evaluate_rollouts(augmenter: ModelAugmenter, episodes: list[Episode], seed: int = 0) -> dict[str, object]:
    gen = torch.Generator().manual_seed(seed)
    all_ious, last_ious, ratios = [], [], []
    bs = augmenter.config.batch_size
    for start in range(0, len(episodes), bs):
        batch = episodes[start : start + bs]
        preds = augmenter.rollout(
            np.stack([ep.images[0] for ep in batch]),
            [ep.actions for ep in batch],
            [ep.states for ep in batch],
            gen,
        )
        for ep, pred in zip(batch, preds, strict=True):
            ious, ratio = trajectory_ious(ep.images, pred)
            all_ious.append(ious)
            last_ious.append(ious[-1])
            ratios.append(ratio)
    return {
        "all": _stats(np.concatenate(all_ious)),
        "last": _stats(np.asarray(last_ious)),
        "area_ratio_last": float(np.nanmean(ratios)),
        "states": int(sum(len(a) for a in all_ious)),
        "trajectories": len(episodes),
    }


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
    world = WorldModel.from_checkpoint(
        torch.load(models / WORLD_MODEL_FILE, map_location="cpu", weights_only=False)
    )
    dm_path = models / DIFFUSION_FILE
    diffusion = (
        ReprojectionModel.from_checkpoint(torch.load(dm_path, map_location="cpu", weights_only=False))
        if dm_path.is_file()
        else None
    )
    modes = cfg.modes or (["none", "all", "outside_dough"] if diffusion is not None else ["none"])
    results: dict[str, dict] = {}
    for mode in modes:
        if mode not in MODE_LABELS:
            raise ValueError(f"unknown mode {mode!r}; expected one of {sorted(MODE_LABELS)}")
        aug = ModelAugmenter(
            world,
            diffusion,
            ModelAugConfig(k=cfg.k, reproject=mode, batch_size=cfg.batch_size),
            device=cfg.device,
        )
        results[mode] = evaluate_rollouts(aug, test, cfg.seed)
        logger.info(
            "%s: mean IoU all %.4f, last %.4f",
            mode,
            results[mode]["all"]["mean"],
            results[mode]["last"]["mean"],
        )
    write_table(results, out)
    return results


def write_table(results: dict[str, dict], out: Path) -> None:
    lines = [
        "| model | states | IoU | min | mean | median | max | area ratio (last) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    rows = []
    for mode, res in results.items():
        for which, label in (("all", "all states"), ("last", "last state")):
            s = res[which]
            lines.append(
                f"| {MODE_LABELS[mode]} | {res['states'] if which == 'all' else res['trajectories']} | {label} | "
                f"{s['min']:.4f} | {s['mean']:.4f} | {s['median']:.4f} | {s['max']:.4f} | "
                f"{res['area_ratio_last']:.3f} |"
            )
            rows.append({"model": mode, "iou": which, **s, "area_ratio_last": res["area_ratio_last"]})
    (out / "table_6_1.md").write_text("\n".join(lines) + "\n")
    with open(out / "table_6_1.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> None:
    run_command(EvaluateModelConfig, evaluate_model, argv)


if __name__ == "__main__":
    main()
