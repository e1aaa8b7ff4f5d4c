"""Cached features of a frozen pre-trained image encoder: IQL on images at the cost of an MLP.

With the contrastively pre-trained encoder frozen (thesis 5.3; the route of CoDER, R3M and VIP), an image's
features never change during IQL. They are computed once per frame and per augmented view, and IQL trains its
heads on them. Every network of the policy holds the same frozen weights, so one forward per view serves the
actor, both critics, their targets and V (``IQLPolicy.shared_frozen_encoder`` checks that).

Views: view 0 is the frame itself (what the policy sees at run time); views 1.. are DrQ random shifts of
``random_shift_pad`` px, the augmentation end-to-end training applies per batch. Each sampled transition draws
one view for s and an independent one for s', as end-to-end training shifts them independently.

The features of a dataset can be kept in a file (``--cache_dir``): a later run (another training seed, a
resumed run) loads it when the dataset, the encoder weights and the view settings match, and refuses with the
differing settings named when they don't.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor

from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder, random_shift

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FeatureViewConfig:
    """How the cached views are made: their number, the shift padding and the shifts' seed."""

    n_views: int = 4
    shift_pad: int = 4
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_views < 1:
            raise ValueError(
                f"feature_views must be >= 1 (view 0 is the unshifted image), got {self.n_views}."
            )
        if self.shift_pad < 0:
            raise ValueError(f"the shift padding must be >= 0, got {self.shift_pad}.")


class FeatureEncoder:
    """Encodes chunks of (image, goal) into ``(n_views, n, feature_dim)`` features with a frozen encoder."""

    def __init__(self, encoder: GoalConditionedEncoder, views: FeatureViewConfig) -> None:
        self.encoder = encoder
        self.views = views
        # The shifts come from their own generator, so the cache does not depend on the training seed.
        device = next(encoder.parameters()).device
        self.generator = torch.Generator(device=device).manual_seed(views.seed)

    @torch.no_grad()
    def __call__(self, images: Tensor, goals: Tensor | None) -> Tensor:
        was_training = self.encoder.training
        self.encoder.eval()
        # channels-last is about 1.4x faster for these small convolutions on a CPU, with the same result.
        images = images.contiguous(memory_format=torch.channels_last)
        out = [self.encoder(images, goals)]
        for _ in range(1, self.views.n_views):
            shifted = random_shift(images, self.views.shift_pad, generator=self.generator)
            out.append(self.encoder(shifted.contiguous(memory_format=torch.channels_last), goals))
        self.encoder.train(was_training)
        return torch.stack(out)


def encoder_digest(encoder: GoalConditionedEncoder) -> str:
    """SHA-256 over the encoder's weights (names, shapes and values): identifies the features it gives."""
    h = hashlib.sha256()
    for name, value in sorted(encoder.state_dict().items()):
        h.update(name.encode())
        h.update(str(tuple(value.shape)).encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def save_cache(path: Path, tensors: dict[str, Tensor], settings: dict[str, object]) -> None:
    """Write the buffer tensors and the settings they were made with (written to a temporary file first)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    save_file(
        {k: v.detach().cpu().contiguous() for k, v in tensors.items()},
        str(tmp),
        metadata={"settings": json.dumps(settings, sort_keys=True)},
    )
    tmp.replace(path)  # a killed run never leaves a half-written cache under the real name
    logger.info("Cache written: %s", path)


def load_cache(path: Path, settings: dict[str, object]) -> dict[str, Tensor] | None:
    """The cached tensors if ``path`` exists (None otherwise); raises if it was made with other settings."""
    if not path.is_file():
        return None
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            stored = json.loads((f.metadata() or {}).get("settings", "{}"))
    except Exception as e:  # a truncated or foreign file
        raise ValueError(f"cache {path} cannot be read ({e}); delete it or pass another path.") from e
    differ = sorted(k for k in set(stored) | set(settings) if stored.get(k) != settings.get(k))
    if differ:
        detail = ", ".join(f"{k}: cached {stored.get(k)!r}, now {settings.get(k)!r}" for k in differ)
        raise ValueError(
            f"cache {path} was made with other settings ({detail}); pass another --cache_dir "
            "(or delete this file) to compute them again."
        )
    logger.info("Cache reused: %s", path)
    return load_file(str(path))
