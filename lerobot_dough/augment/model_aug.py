"""f_model: Algorithm 1 of the thesis, batched over trajectories.

For each source trajectory: start from its s_0; for every action, perturb translation and opening with Gaussian
noise (line 3), predict the next image with U_theta (line 4), re-project it with U_psi by forward diffusion to K
and K reverse steps (lines 5-8), recompute the reward with the package's reward pipeline on the predicted image
(line 9, at the policy image size) and emit the transition (line 10). All trajectories of a batch advance one
step together (shorter ones drop out), so each U-Net call sees a whole batch.

Perturbed states: the robot reaches its commanded target, so the state after an action is the source's next
state shifted by the same action noise (``s_{t+1} + (a_hat_t - a_t)``), clipped to the workspace; gamma is never
perturbed (it is discrete). The terminal frame holds the last predicted image and a hold action (= its state).

Re-projection modes (``reproject``): ``"none"`` (U_theta alone), ``"all"`` (the thesis: the whole image),
``"outside_dough"`` (mask-preserving guidance: the dough pixels of U_theta's prediction are kept, see
diffusion.py). ``blend`` mixes the re-projected image with U_theta's, a second knob against lighting drift.

``keep_detail`` (on by default) keeps each trajectory's image at the dataset's resolution, not the model's:
every step shrinks it for U_theta and adds the predicted change back at full resolution, so the parts of the
scene the model leaves alone keep their sharp edges instead of being blurred by a shrink-and-enlarge round trip
per step (:func:`~lerobot_dough.augment.imaging.carry_detail`).

``snap`` replaces every predicted pixel by the nearest colour of the trajectory's own s_0 (at model resolution)
before it becomes the next input: a rendered scene only ever shows the colours of its curtain, table, dough and
gripper, so the blur a regression model adds at each step (a green-blue haze that spreads and is read as dough)
cannot build up over the rollout.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from lerobot_dough.augment.crop import augment_params_vector
from lerobot_dough.augment.diffusion import ReprojectionModel
from lerobot_dough.augment.episodes import Episode, check_episode
from lerobot_dough.augment.imaging import carry_detail, dough_masks, resize_input, to_model, to_uint8
from lerobot_dough.augment.world_model import WorldModel
from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    ACTION,
    AUGMENT_PARAMS,
    GAMMA_INDEX,
    OBS_IMAGE,
    OBS_IOU,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    REWARD,
    SOURCE,
    SOURCE_CODES,
)
from lerobot_dough.reward import compute_reward

logger = logging.getLogger(__name__)

Reproject = Literal["none", "all", "outside_dough"]
REPROJECT_CODES: dict[str, int] = {"none": 0, "all": 1, "outside_dough": 2}


@dataclass
class ModelAugConfig:
    #: standard deviation of the action noise on x and y (normalised image units) and on the opening d
    sigma_xy: float = 0.02
    sigma_d: float = 0.05
    #: re-projection depth K (forward diffusion to K, K reverse steps)
    k: int = 20
    reproject: Reproject = "outside_dough"
    #: weight of the re-projected image against U_theta's prediction (1 = re-projected only)
    blend: float = 1.0
    #: trajectories advanced together
    batch_size: int = 16
    #: bf16 autocast for the U-Nets on CUDA
    bf16: bool = False
    #: snap each prediction to the colours of s_0 before it is fed back (see the module docstring)
    snap: bool = False
    #: colours are grouped into bins of this many grey levels per channel to build the s_0 palette
    snap_bin: int = 4
    #: keep the images at the dataset's resolution between steps (see the module docstring)
    keep_detail: bool = True
    #: a pixel the model changes by less than this (in [-1, 1] units, 0.1 = 13 grey levels) keeps its detail
    detail_tol: float = 0.1

    def validate(self) -> None:
        if self.sigma_xy < 0 or self.sigma_d < 0:
            raise ValueError(
                f"action noise must be >= 0, got sigma_xy={self.sigma_xy}, sigma_d={self.sigma_d}"
            )
        if self.reproject not in REPROJECT_CODES:
            raise ValueError(f"reproject must be one of {sorted(REPROJECT_CODES)}, got {self.reproject!r}")
        if not 0.0 <= self.blend <= 1.0:
            raise ValueError(f"blend must be in [0, 1], got {self.blend}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not 1 <= self.snap_bin <= 128:
            raise ValueError(f"snap_bin must be in [1, 128] grey levels, got {self.snap_bin}")
        if not 0.0 <= self.detail_tol <= 2.0:
            raise ValueError(f"detail_tol must be in [0, 2] (model units), got {self.detail_tol}")


def perturb_actions(
    actions: np.ndarray, states: np.ndarray, rng: np.random.Generator, sigma_xy: float, sigma_d: float
) -> tuple[np.ndarray, np.ndarray]:
    """Line 3 for one trajectory of n frames (n-1 transitions + terminal): returns (actions, states) perturbed."""
    n = len(actions)
    noise = np.zeros((n - 1, actions.shape[1]), dtype=np.float64)
    noise[:, 0:2] = rng.normal(0.0, sigma_xy, size=(n - 1, 2)) if sigma_xy > 0 else 0.0
    noise[:, 3] = rng.normal(0.0, sigma_d, size=n - 1) if sigma_d > 0 else 0.0
    lo, hi = ABS_ACTION_LOW.astype(np.float64), ABS_ACTION_HIGH.astype(np.float64)
    new_actions = actions.astype(np.float64).copy()
    new_actions[:-1] = np.clip(new_actions[:-1] + noise, lo, hi)
    applied = new_actions[:-1] - actions[:-1]  # noise actually applied after clipping
    new_states = states.astype(np.float64).copy()
    new_states[1:] = np.clip(new_states[1:] + applied, lo, hi)
    new_states[:, GAMMA_INDEX] = states[:, GAMMA_INDEX]
    new_actions[:, GAMMA_INDEX] = actions[:, GAMMA_INDEX]
    new_actions[-1] = new_states[-1]  # terminal hold action
    return new_actions.astype(np.float32), new_states.astype(np.float32)


def palettes(images: torch.Tensor, bin_size: int) -> list[torch.Tensor]:
    """Per image (B, 3, h, w) in [-1, 1]: its distinct colours (n_b, 3), binned by ``bin_size`` grey levels
    per channel (bin centres), the palette :func:`snap_to_palette` snaps to."""
    q = ((images + 1.0) * 127.5).round().clamp(0, 255).long() // bin_size
    out = []
    for img in q:
        codes = torch.unique((img[0] * 256 + img[1]) * 256 + img[2])
        rgb = torch.stack([codes // 65536, (codes // 256) % 256, codes % 256], dim=1).float()
        out.append((rgb * bin_size + (bin_size - 1) / 2.0) / 127.5 - 1.0)
    return out


def snap_to_palette(images: torch.Tensor, palette: list[torch.Tensor]) -> torch.Tensor:
    """Every pixel of ``images`` (B, 3, h, w) replaced by the nearest (RGB distance) colour of its palette."""
    out = torch.empty_like(images)
    for b, (img, pal) in enumerate(zip(images, palette, strict=True)):
        pix = img.flatten(1).T  # (h * w, 3)
        # Exact differences, not cdist's matrix-product route: that one's rounding (up to ~5e-4 near a distance
        # of 0) depends on the CPU's BLAS kernels, so near ties would snap differently on another machine.
        dist = torch.cdist(pix, pal.to(pix), compute_mode="donot_use_mm_for_euclid_dist")
        nearest = dist.argmin(dim=1)
        out[b] = pal.to(pix)[nearest].T.reshape(img.shape)
    return out


def dough_keep_mask(images: torch.Tensor, dilate: int = 1) -> torch.Tensor:
    """(B, 1, h, w) float mask of the dough in model images, slightly dilated to cover its blurred rim."""
    return dough_masks(images, dilate)


class ModelAugmenter:
    """Runs Algorithm 1 with a trained U_theta and (optionally) U_psi on a device."""

    def __init__(
        self,
        world: WorldModel,
        diffusion: ReprojectionModel | None,
        config: ModelAugConfig | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        self.config = config or ModelAugConfig()
        self.config.validate()
        if self.config.reproject != "none" and diffusion is None:
            raise ValueError(f"reproject={self.config.reproject!r} needs a diffusion model (U_psi)")
        if diffusion is not None and diffusion.config.image_size != world.config.image_size:
            raise ValueError(
                f"U_theta works at {world.config.image_size}px but U_psi at {diffusion.config.image_size}px"
            )
        self.device = torch.device(device)
        self.world = world.to(self.device).eval()
        self.diffusion = diffusion.to(self.device).eval() if diffusion is not None else None
        self.size = world.config.image_size

    def _autocast(self):
        if self.config.bf16 and self.device.type == "cuda":
            return torch.autocast("cuda", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    @torch.inference_mode()
    def step(
        self, images: torch.Tensor, actions: torch.Tensor, states: torch.Tensor, generator
    ) -> torch.Tensor:
        """Lines 4-8 for a batch: U_theta prediction, then re-projection per ``config.reproject``."""
        cfg = self.config
        with self._autocast():
            pred = self.world(images, actions, states).float().clamp(-1.0, 1.0)
        if cfg.reproject == "none" or self.diffusion is None or cfg.k == 0:
            return pred
        keep = dough_keep_mask(pred) if cfg.reproject == "outside_dough" else None
        with self._autocast():
            rep = self.diffusion.reproject(pred, cfg.k, generator=generator, keep_mask=keep).float()
        return (cfg.blend * rep + (1.0 - cfg.blend) * pred).clamp(-1.0, 1.0)

    def _working(self, images: np.ndarray) -> torch.Tensor:
        """Dataset images (n, H, W, 3) as the tensors a rollout carries between steps: at their own resolution
        with ``keep_detail`` (when above the model's), else at the model's."""
        size = images.shape[1]
        return to_model(
            images, size if self.config.keep_detail and size > self.size else self.size, self.device
        )

    @torch.inference_mode()
    def advance(
        self,
        images: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor,
        generator: torch.Generator | None = None,
        palette: list[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """One step of a batch of images (B, 3, h, w) at the model's or (``keep_detail``) the dataset's
        resolution: shrunk to the model's if needed, :meth:`step`, snapped to ``palette`` if given, and brought
        back to the input's resolution with its unchanged detail kept."""
        x = images if images.shape[-1] == self.size else resize_input(images, self.size)
        pred = self.step(x, actions, states, generator)
        if palette is not None:
            pred = snap_to_palette(pred, palette)
        return pred if x is images else carry_detail(images, x, pred, self.config.detail_tol)

    @torch.inference_mode()
    def one_step(self, images: np.ndarray, actions: np.ndarray, states: np.ndarray) -> np.ndarray:
        """One :meth:`advance` (U_theta, then U_psi per ``config.reproject``) from each *true* image
        (n, H, W, 3) uint8 with its action and state: the predicted next images, (n, H, W, 3) uint8."""
        a = torch.as_tensor(actions, device=self.device)
        s = torch.as_tensor(states, device=self.device)
        return to_uint8(self.advance(self._working(images), a, s), images.shape[1])

    @torch.inference_mode()
    def rollout(
        self,
        s0: np.ndarray,
        actions: list[np.ndarray],
        states: list[np.ndarray],
        generator: torch.Generator | None = None,
    ) -> list[np.ndarray]:
        """Predict image sequences for B trajectories: ``s0`` (B, H, W, 3) uint8, per-trajectory (n_b, 4)
        actions/states of n_b frames (n_b - 1 transitions). Returns per trajectory (n_b, H, W, 3) uint8 images,
        the first being ``s0`` itself."""
        out_size = s0.shape[1]
        lengths = [len(a) - 1 for a in actions]
        horizon = max(lengths)
        x = self._working(s0)
        palette = (
            palettes(to_model(s0, self.size, self.device), self.config.snap_bin) if self.config.snap else None
        )
        frames: list[list[np.ndarray]] = [[s0[b]] for b in range(len(lengths))]
        for t in range(horizon):
            active = np.array([b for b in range(len(lengths)) if lengths[b] > t])
            rows = torch.as_tensor(active, device=self.device)
            a = torch.as_tensor(np.stack([actions[b][t] for b in active]), device=self.device)
            s = torch.as_tensor(np.stack([states[b][t] for b in active]), device=self.device)
            nxt = self.advance(x[rows], a, s, generator, [palette[b] for b in active] if palette else None)
            x = x.clone()
            x[rows] = nxt
            imgs = to_uint8(nxt, out_size)
            for j, b in enumerate(active):
                frames[b].append(imgs[j])
        return [np.stack(f) for f in frames]

    def augment_batch(
        self, episodes: list[Episode], rngs: list[np.random.Generator], copy_indices: list[int], seed: int
    ) -> list[Episode]:
        """Algorithm 1 for one batch; trajectory i draws its action noise from ``rngs[i]``."""
        cfg = self.config
        for ep in episodes:
            check_episode(ep)
        if len({ep.images.shape[1:] for ep in episodes}) != 1:
            raise ValueError("all episodes of a batch must share one image size")
        perturbed = [
            perturb_actions(ep.actions, ep.states, r, cfg.sigma_xy, cfg.sigma_d)
            for ep, r in zip(episodes, rngs, strict=True)
        ]
        s0 = np.stack([ep.images[0] for ep in episodes])
        generator = torch.Generator().manual_seed(seed)
        images = self.rollout(s0, [p[0] for p in perturbed], [p[1] for p in perturbed], generator)
        return [
            self._episode(ep, images[i], *perturbed[i], copy_indices[i], seed)
            for i, ep in enumerate(episodes)
        ]

    def augment(
        self,
        episodes: list[Episode],
        rng: np.random.Generator,
        copy_indices: list[int] | None = None,
        seed: int = 0,
    ) -> Iterator[Episode]:
        """Algorithm 1 for every episode, in batches of ``config.batch_size``; yields augmented episodes."""
        copy_indices = copy_indices or [1] * len(episodes)
        bs = self.config.batch_size
        for start in range(0, len(episodes), bs):
            batch = episodes[start : start + bs]
            yield from self.augment_batch(
                batch, [rng] * len(batch), copy_indices[start : start + bs], seed + start
            )

    def _episode(
        self,
        ep: Episode,
        images: np.ndarray,
        actions: np.ndarray,
        states: np.ndarray,
        copy_index: int,
        seed: int,
    ) -> Episode:
        cfg = self.config
        n = ep.length
        # line 9: reward of every predicted state, at the policy image size the reward pipeline expects
        ious = np.array(
            [compute_reward(images[i], ep.goals[i], size=POLICY_IMAGE_SIZE).iou for i in range(n)]
        )
        ious[0] = float(ep.frames[OBS_IOU][0, 0]) if OBS_IOU in ep.frames else ious[0]
        rewards = np.empty((n, 1), dtype=np.float32)
        rewards[:-1, 0] = ious[1:]
        rewards[-1, 0] = ious[-1]
        frames = dict(ep.frames)
        frames.update({OBS_IMAGE: images, ACTION: actions, OBS_STATE: states, REWARD: rewards})
        if OBS_IOU in frames:
            frames[OBS_IOU] = ious.astype(np.float32)[:, None]
        if SOURCE in frames:
            frames[SOURCE] = np.full((n, 1), SOURCE_CODES["model"], dtype=np.int64)
        if AUGMENT_PARAMS in frames:
            vec = augment_params_vector(
                copy_index,
                ep.index,
                [
                    cfg.sigma_xy,
                    cfg.sigma_d,
                    cfg.k,
                    REPROJECT_CODES[cfg.reproject],
                    cfg.blend,
                    seed % (1 << 24),
                ],
            )
            frames[AUGMENT_PARAMS] = np.repeat(vec[None], n, axis=0)
        return Episode(index=ep.index, task=ep.task, frames=frames)
