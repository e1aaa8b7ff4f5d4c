"""``lerobot-dough pretrain``: contrastive pre-training of IQL's goal-conditioned image encoder (thesis 2.4, 5.3).

Two AutoAugment views of every frame (torchvision's ImageNet policy, on uint8 images) are encoded by the
goal-conditioned encoder (conditioned on the frame's own goal), mapped into an 8-d contrastive space by a
non-linear projection head, and pulled together with SimCLR's NT-Xent loss (default; Eq. 2.11) or a triplet
loss (the other view of another frame is the negative). The projection head is discarded: only the encoder is
written, as ``<output_dir>/encoder.safetensors``, which ``--policy.pretrained_encoder_path`` loads into every
IQL network (``--policy.freeze_encoder`` keeps it frozen). The per-epoch loss goes to ``loss.csv`` and
``loss.png``.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from lerobot.utils.random_utils import set_seed
from safetensors.torch import save_file
from torch import Tensor, nn
from torchvision.transforms import AutoAugment, AutoAugmentPolicy
from tqdm import tqdm

from lerobot_dough.constants import OBS_GOAL, OBS_IMAGE
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder
from lerobot_dough.training.data import FastDatasetConfig, open_dataset
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

ENCODER_FILE = "encoder.safetensors"
ENCODER_CONFIG_FILE = "encoder_config.json"
LOSSES = ("ntxent", "triplet")


@dataclass
class PretrainConfig:
    #: The dough dataset whose frames are pre-trained on (see --dataset.*).
    dataset: FastDatasetConfig = field(default_factory=FastDatasetConfig)
    #: Folder for encoder.safetensors, encoder_config.json and the loss curve (loss.csv, loss.png).
    output_dir: str = "outputs/iql_pretrain"
    #: Camera image the encoder learns from.
    image_key: str = OBS_IMAGE
    #: Goal vector conditioning the encoder; "" for an unconditioned encoder (dataset without goals).
    goal_key: str = OBS_GOAL
    #: Passes over the dataset's frames.
    epochs: int = 250
    #: Frames per batch (two augmented views each).
    batch_size: int = 64
    #: Adam learning rate.
    lr: float = 1e-3
    #: Contrastive loss: ntxent (SimCLR, default) | triplet.
    loss: str = "ntxent"
    #: NT-Xent temperature (--loss=ntxent).
    temperature: float = 0.5
    #: Margin of the triplet loss (--loss=triplet).
    triplet_margin: float = 1.0
    #: Output size of the projection head (the contrastive space; discarded after training).
    projection_dim: int = 8
    #: Hidden width of the projection head.
    projection_hidden_dim: int = 64
    #: Encoder sizes: must match the IQL policy that loads the weights (defaults are IQLConfig's).
    feature_dim: int = IQLConfig.encoder_feature_dim
    #: Channels of the encoder's conv blocks (IQLConfig.encoder_channels).
    channels: tuple[int, ...] = IQLConfig.encoder_channels
    #: Hidden width of the encoder's goal MLP (IQLConfig.goal_hidden_dim).
    goal_hidden_dim: int = IQLConfig.goal_hidden_dim
    #: The encoder reads images at 1/N of their side (IQLConfig.encoder_downsample).
    downsample: int = IQLConfig.encoder_downsample
    #: Torch device ("cpu", "cuda", "cuda:0", ...); default: cuda when available.
    device: str = "cuda" if torch.cuda.is_available() else "cpu"
    #: Seed of the augmentations, the initialisation and the batches.
    seed: int = 1000


def nt_xent(z1: Tensor, z2: Tensor, temperature: float) -> Tensor:
    """SimCLR's normalised-temperature cross entropy over 2N views (Eq. 2.11)."""
    z = F.normalize(torch.cat([z1, z2]), dim=-1)
    n = z1.shape[0]
    sim = z @ z.T / temperature
    sim.fill_diagonal_(float("-inf"))
    targets = torch.cat([torch.arange(n, 2 * n), torch.arange(0, n)]).to(z.device)
    return F.cross_entropy(sim, targets)


def triplet(z1: Tensor, z2: Tensor, margin: float) -> Tensor:
    """Anchor = view 1, positive = view 2 of the same frame, negative = view 2 of the next frame in the batch."""
    z1, z2 = F.normalize(z1, dim=-1), F.normalize(z2, dim=-1)
    return F.triplet_margin_loss(z1, z2, torch.roll(z2, 1, dims=0), margin=margin)


class ContrastiveModel(nn.Module):
    """Encoder f + projection head g (one hidden layer); z = g(f(x))."""

    def __init__(self, encoder: GoalConditionedEncoder, hidden: int, out: int) -> None:
        super().__init__()
        self.encoder = encoder
        self.projection = nn.Sequential(
            nn.Linear(encoder.feature_dim, hidden), nn.ReLU(), nn.Linear(hidden, out)
        )

    def forward(self, image: Tensor, goal: Tensor | None) -> Tensor:
        return self.projection(self.encoder(image, goal))


def _load_frames(cfg: PretrainConfig) -> tuple[Tensor, Tensor | None]:
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root, cfg.dataset.episodes)
    if cfg.image_key not in dataset.features:
        raise KeyError(
            f"dataset {cfg.dataset.repo_id} has no image {cfg.image_key!r}: contrastive pre-training needs one."
        )
    use_goal = bool(cfg.goal_key)
    if use_goal and cfg.goal_key not in dataset.features:
        raise KeyError(f"dataset has no {cfg.goal_key!r}; pass --goal_key='' for an unconditioned encoder.")
    loader = torch.utils.data.DataLoader(dataset, batch_size=256, shuffle=False)
    images, goals = [], []
    for batch in tqdm(loader, desc="decoding images", leave=False):
        # Back to uint8: AutoAugment's colour operations are defined on uint8 images.
        images.append((batch[cfg.image_key] * 255).round().clamp(0, 255).to(torch.uint8))
        if use_goal:
            goals.append(batch[cfg.goal_key].float())
    return torch.cat(images), (torch.cat(goals) if use_goal else None)


def pretrain(cfg: PretrainConfig) -> Path:
    """Train the encoder contrastively; returns the path of the written encoder weights."""
    if cfg.loss not in LOSSES:
        raise DoughUserError(f"loss must be one of {LOSSES}, got {cfg.loss!r}.")
    if cfg.batch_size < 2:
        raise DoughUserError(
            "contrastive learning needs batch_size >= 2 (the other frames are the negatives)."
        )
    set_seed(cfg.seed)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    images, goals = _load_frames(cfg)
    n = images.shape[0]
    if n < 2:
        raise DoughUserError(f"the dataset has {n} frame(s); contrastive learning needs at least 2.")
    device = torch.device(cfg.device)
    encoder = GoalConditionedEncoder(
        images.shape[1:],
        goal_dim=goals.shape[1] if goals is not None else 0,
        feature_dim=cfg.feature_dim,
        channels=cfg.channels,
        goal_hidden_dim=cfg.goal_hidden_dim,
        downsample=cfg.downsample,
    )
    model = ContrastiveModel(encoder, cfg.projection_hidden_dim, cfg.projection_dim).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    augment = AutoAugment(AutoAugmentPolicy.IMAGENET)

    def view(batch: Tensor) -> Tensor:
        # One random AutoAugment sub-policy per image (a batched call would share one across the batch).
        return torch.stack([augment(img) for img in batch]).to(device).float() / 255.0

    history: list[tuple[int, float]] = []
    for epoch in tqdm(range(1, cfg.epochs + 1), desc="pretrain", unit="epoch"):
        perm = torch.randperm(n)
        total, count = 0.0, 0
        for start in range(0, n - 1, cfg.batch_size):
            idx = perm[start : start + cfg.batch_size]
            if idx.numel() < 2:
                continue
            g = goals[idx].to(device) if goals is not None else None
            z1, z2 = model(view(images[idx]), g), model(view(images[idx]), g)
            loss = (
                nt_xent(z1, z2, cfg.temperature)
                if cfg.loss == "ntxent"
                else triplet(z1, z2, cfg.triplet_margin)
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * idx.numel()
            count += idx.numel()
        history.append((epoch, total / count))
        logger.info("epoch %d %s loss %.4f", epoch, cfg.loss, total / count)

    weights = out / ENCODER_FILE
    save_file({k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()}, str(weights))
    meta = {**asdict(cfg), "image_shape": list(images.shape[1:]), "goal_dim": encoder.goal_dim}
    (out / ENCODER_CONFIG_FILE).write_text(json.dumps(meta, indent=2, default=str))
    _write_curve(out, history, cfg.loss)
    logger.info("Encoder written to %s", weights)
    return weights


def _write_curve(out: Path, history: list[tuple[int, float]], loss_name: str) -> None:
    with open(out / "loss.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["epoch", "loss"])
        writer.writerows(history)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([e for e, _ in history], [v for _, v in history])
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"{loss_name} loss")
    ax.set_title("Contrastive pre-training")
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=120)
    plt.close(fig)
