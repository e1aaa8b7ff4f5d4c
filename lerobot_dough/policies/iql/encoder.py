"""Networks of the IQL policy: the goal-conditioned image encoder (thesis Fig. 5.9), MLPs, random shifts.

The image encoder is four stride-2 conv blocks (128 px -> 8 px), each modulated by FiLM (a per-channel scale
and shift) computed from the goal relief vector by a small MLP, so that the same image is read differently for
different goal shapes. A linear layer + LayerNorm + tanh (DrQ-v2's trunk) gives ``feature_dim`` (16) features.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class GoalConditionedEncoder(nn.Module):
    """Conv encoder for square images, FiLM-conditioned on an optional goal vector.

    Args:
        image_shape: (C, H, W) of the input (H == W, a multiple of 2**len(channels)).
        goal_dim: length of the goal vector, or 0 for an unconditioned encoder.
        feature_dim: number of output features.
        channels: output channels of the stride-2 conv blocks.
        goal_hidden_dim: hidden width of the goal MLP.
        downsample: read the image at 1/``downsample`` of its side (area average) before the convolutions;
            2 makes a 128 px encoder about 4x cheaper, which is what CPU training affords.
    """

    def __init__(
        self,
        image_shape: Sequence[int],
        goal_dim: int,
        feature_dim: int = 16,
        channels: Sequence[int] = (32, 32, 64, 64),
        goal_hidden_dim: int = 128,
        downsample: int = 1,
    ) -> None:
        super().__init__()
        c, h, w = image_shape
        if h != w:
            raise ValueError(f"GoalConditionedEncoder takes square images, got {tuple(image_shape)}.")
        if downsample < 1 or h % downsample:
            raise ValueError(f"downsample must be >= 1 and divide the image side {h}, got {downsample}.")
        self.downsample = int(downsample)
        self.image_shape = (int(c), int(h), int(w))
        self.goal_dim = int(goal_dim)
        self.feature_dim = int(feature_dim)
        self.convs = nn.ModuleList()
        in_ch = c
        for out_ch in channels:
            self.convs.append(nn.Conv2d(in_ch, out_ch, kernel_size=3, stride=2, padding=1))
            in_ch = out_ch
        self.channels = tuple(int(x) for x in channels)
        if self.goal_dim > 0:
            # One MLP emits (scale, shift) for every conv block's channels.
            self.film = nn.Sequential(
                nn.Linear(self.goal_dim, goal_hidden_dim),
                nn.ReLU(),
                nn.Linear(goal_hidden_dim, 2 * sum(self.channels)),
            )
            # Start as the identity modulation so an untrained goal MLP does not scramble features.
            nn.init.zeros_(self.film[-1].weight)
            nn.init.zeros_(self.film[-1].bias)
        else:
            self.film = None
        side = h // self.downsample
        for _ in self.channels:
            side = (side + 1) // 2  # 3x3, stride 2, padding 1
        flat = self.channels[-1] * side * side
        self.trunk = nn.Sequential(nn.Linear(flat, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())

    def _conv_trunk(self, image: Tensor, goal: Tensor | None) -> Tensor:
        if self.downsample > 1:
            image = F.avg_pool2d(image, self.downsample)
        x = image - 0.5
        films = None
        if self.film is not None:
            if goal is None:
                raise ValueError("this encoder is goal-conditioned: pass the goal vector.")
            films = torch.split(self.film(goal), [2 * ch for ch in self.channels], dim=-1)
        for i, conv in enumerate(self.convs):
            x = conv(x)
            if films is not None:
                scale, shift = films[i].chunk(2, dim=-1)
                x = x * (1.0 + scale[:, :, None, None]) + shift[:, :, None, None]
            x = F.relu(x)
        return x.flatten(1)

    def forward(self, image: Tensor, goal: Tensor | None = None) -> Tensor:
        """(B, C, H, W) float images in [0, 1] (+ (B, goal_dim) goals) -> (B, feature_dim) features."""
        if image.shape[1:] != self.image_shape:
            raise ValueError(f"expected images of shape (B, {self.image_shape}), got {tuple(image.shape)}.")
        return self.trunk(self._conv_trunk(image, goal))


def _conv_side(side: int, blocks: int) -> int:
    for _ in range(blocks):
        side = (side + 1) // 2  # 3x3, stride 2, padding 1
    return side


def encoder_sizes(state: Mapping[str, Tensor]) -> dict[str, object]:
    """The sizes a :class:`GoalConditionedEncoder` state dict was built with, read from its tensor shapes.

    ``encoder_channels``, ``encoder_feature_dim``, ``goal_hidden_dim`` and ``goal_dim`` (0: unconditioned) as
    ``IQLConfig`` names them, plus ``trunk_inputs`` (channels x side x side of the last conv block, which the image
    size and the downsampling set).
    """
    convs = sorted(
        (int(k.split(".")[1]), v)
        for k, v in state.items()
        if k.startswith("convs.") and k.endswith(".weight")
    )
    sizes: dict[str, object] = {"encoder_channels": tuple(int(v.shape[0]) for _, v in convs)}
    if "trunk.0.weight" in state:
        sizes["encoder_feature_dim"] = int(state["trunk.0.weight"].shape[0])
        sizes["trunk_inputs"] = int(state["trunk.0.weight"].shape[1])
    film = state.get("film.0.weight")
    sizes["goal_dim"] = int(film.shape[1]) if film is not None else 0
    if film is not None:
        sizes["goal_hidden_dim"] = int(film.shape[0])
    return sizes


def _flag_value(value: object) -> str:
    return f"[{','.join(map(str, value))}]" if isinstance(value, tuple) else str(value)


def size_mismatch(encoder: GoalConditionedEncoder, state: Mapping[str, Tensor]) -> str | None:
    """One line naming how pre-trained weights ``state`` differ from ``encoder`` and the flags that fit them.

    None when every tensor's shape matches (what is left then is for ``load_state_dict`` to say).
    """
    ours = encoder.state_dict()
    if set(ours) == set(state) and all(ours[k].shape == state[k].shape for k in ours):
        return None
    theirs, mine = encoder_sizes(state), encoder_sizes(ours)
    # The trunk's inputs follow from the channels and the image side: named only when nothing else differs.
    differ = [k for k in theirs if k != "trunk_inputs" and k in mine and theirs[k] != mine[k]]
    said = [f"{k}={_flag_value(theirs[k])} (this policy: {_flag_value(mine[k])})" for k in differ]
    fixes = [f"--policy.{k}={_flag_value(theirs[k])}" for k in differ if k != "goal_dim"]
    if not differ and theirs.get("trunk_inputs") != mine.get("trunk_inputs"):
        # The same layers on another image side: the downsampling that gives the weights' trunk size.
        side, blocks = encoder.image_shape[1], len(encoder.channels)
        fits = [
            d
            for d in range(1, side + 1)
            if side % d == 0
            and encoder.channels[-1] * _conv_side(side // d, blocks) ** 2 == theirs["trunk_inputs"]
        ]
        said.append(f"another image side at the trunk (this policy: encoder_downsample={encoder.downsample})")
        fixes.append(
            f"--policy.encoder_downsample={fits[0]}" if fits else "the image size it was pre-trained on"
        )
    if not said:
        return f"its tensors differ from this policy's encoder's in {sorted(set(state) ^ set(ours))}"
    again = "pre-train it again with this policy's sizes on a dataset with this goal width"
    fix = f"pass {' '.join(fixes)}, or {again}" if fixes else again
    return f"it was pre-trained with {', '.join(said)}: {fix}"


def mlp(in_dim: int, hidden_dims: Sequence[int], out_dim: int, layer_norm: bool = False) -> nn.Sequential:
    """Linear-(LayerNorm)-ReLU stack ending in a linear layer of ``out_dim``."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden_dims:
        layers.append(nn.Linear(d, h))
        if layer_norm:
            layers.append(nn.LayerNorm(h))
        layers.append(nn.ReLU())
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def random_shift(images: Tensor, pad: int, generator: torch.Generator | None = None) -> Tensor:
    """DrQ random shift: replicate-pad by ``pad`` px and crop back at a random offset per sample.

    Implemented with one ``grid_sample`` (DrQ-v2) so it runs batched on any device without host syncs;
    ``generator`` draws the offsets (default: the global generator).
    """
    if pad <= 0:
        return images
    n, _, h, w = images.shape
    if h != w:
        raise ValueError(f"random_shift takes square images, got {h}x{w}.")
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    eps = 1.0 / (h + 2 * pad)
    arange = torch.linspace(-1.0 + eps, 1.0 - eps, h + 2 * pad, device=images.device, dtype=images.dtype)[:h]
    arange = arange.unsqueeze(0).repeat(h, 1).unsqueeze(2)
    base_grid = torch.cat([arange, arange.transpose(1, 0)], dim=2).unsqueeze(0).repeat(n, 1, 1, 1)
    shift = torch.randint(0, 2 * pad + 1, size=(n, 1, 1, 2), device=images.device, generator=generator).to(
        images.dtype
    )
    shift *= 2.0 / (h + 2 * pad)
    return F.grid_sample(padded, base_grid + shift, padding_mode="zeros", align_corners=False)
