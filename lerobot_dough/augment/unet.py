"""Conditional U-Net shared by the dynamics model U_theta and the re-projection model U_psi (thesis Fig. 5.4).

ResNet blocks operate on the image, strided convolutions halve the resolution, skip connections join encoder and
decoder levels. The conditioning vector (an action, or a diffusion time step) is sinusoidally encoded and every
ResNet block owns a 2-layer MLP whose outputs multiply its feature maps channel-wise. The multiplication is
``h * (1 + s)`` with the MLP's last layer initialised at zero, so an untrained network starts as an unconditioned
U-Net and conditioning grows in smoothly (plain ``h * s`` with random ``s`` makes early training unstable).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch
from torch import nn


@dataclass
class UNetConfig:
    """Shape of a :class:`ConditionalUNet`; ``base_channels`` is the width knob (tests use a tiny one)."""

    in_channels: int = 3
    out_channels: int = 3
    #: number of scalar conditioning inputs (e.g. 8 for action + state, 1 for a diffusion time step)
    cond_dim: int = 4
    base_channels: int = 32
    channel_mults: tuple[int, ...] = (1, 2, 4, 4)
    blocks_per_level: int = 1
    #: sinusoidal features per conditioning scalar
    embed_dim: int = 32
    #: the scalars are multiplied by this before encoding (1000 for values in [0, 1], 1 for time steps)
    cond_scale: float = 1000.0
    #: hidden width of the conditioning MLPs
    mlp_hidden: int = 128
    groups: int = 8


class SinusoidalEncoding(nn.Module):
    """Transformer-style sinusoidal encoding of each scalar of a (B, n) tensor into (B, n * dim) features."""

    def __init__(self, dim: int, scale: float = 1.0, max_period: float = 10_000.0) -> None:
        super().__init__()
        if dim % 2:
            raise ValueError(f"sinusoidal encoding needs an even dimension, got {dim}")
        half = dim // 2
        freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / half)
        self.register_buffer("freqs", freqs, persistent=False)
        self.scale = scale

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        if values.ndim == 1:
            values = values[:, None]
        args = values.float()[..., None] * self.scale * self.freqs  # (B, n, half)
        return torch.cat([torch.sin(args), torch.cos(args)], dim=-1).flatten(1)


def _groups(channels: int, groups: int) -> int:
    while channels % groups:
        groups //= 2
    return max(groups, 1)


class ResBlock(nn.Module):
    """GroupNorm-SiLU-Conv twice, feature maps scaled by the conditioning MLP after the first conv."""

    def __init__(self, in_ch: int, out_ch: int, cond_features: int, mlp_hidden: int, groups: int) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(_groups(in_ch, groups), in_ch)
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, padding=1)
        self.norm2 = nn.GroupNorm(_groups(out_ch, groups), out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, padding=1)
        self.act = nn.SiLU()
        self.cond_mlp = nn.Sequential(
            nn.Linear(cond_features, mlp_hidden), nn.SiLU(), nn.Linear(mlp_hidden, out_ch)
        )
        nn.init.zeros_(self.cond_mlp[-1].weight)
        nn.init.zeros_(self.cond_mlp[-1].bias)
        self.skip = nn.Conv2d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.conv1(self.act(self.norm1(x)))
        h = h * (1.0 + self.cond_mlp(cond))[:, :, None, None]
        h = self.conv2(self.act(self.norm2(h)))
        return h + self.skip(x)


class ConditionalUNet(nn.Module):
    """Image (B, in, H, W) + conditioning (B, cond_dim) -> image (B, out, H, W); H, W divisible by 2^levels."""

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        self.encode = SinusoidalEncoding(c.embed_dim, scale=c.cond_scale)
        cond_features = c.cond_dim * c.embed_dim
        widths = [c.base_channels * m for m in c.channel_mults]
        self.stem = nn.Conv2d(c.in_channels, widths[0], 3, padding=1)

        def block(i: int, o: int) -> ResBlock:
            return ResBlock(i, o, cond_features, c.mlp_hidden, c.groups)

        self.down_blocks = nn.ModuleList()
        self.downsamples = nn.ModuleList()
        skip_widths = []
        ch = widths[0]
        for level, width in enumerate(widths):
            blocks = nn.ModuleList()
            for _ in range(c.blocks_per_level):
                blocks.append(block(ch, width))
                ch = width
            self.down_blocks.append(blocks)
            skip_widths.append(ch)
            last = level == len(widths) - 1
            # strided convolution halves the resolution (no pooling), as in the thesis's network
            self.downsamples.append(nn.Identity() if last else nn.Conv2d(ch, ch, 3, stride=2, padding=1))
        self.mid = nn.ModuleList([block(ch, ch), block(ch, ch)])
        self.up_blocks = nn.ModuleList()
        self.upsamples = nn.ModuleList()
        for level in reversed(range(len(widths))):
            width = widths[level]
            blocks = nn.ModuleList()
            for j in range(c.blocks_per_level):
                blocks.append(block(ch + skip_widths[level] if j == 0 else ch, width))
                ch = width
            self.up_blocks.append(blocks)
            self.upsamples.append(
                nn.Identity()
                if level == 0
                else nn.Sequential(
                    nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(ch, ch, 3, padding=1)
                )
            )
        self.out = nn.Sequential(
            nn.GroupNorm(_groups(ch, c.groups), ch), nn.SiLU(), nn.Conv2d(ch, c.out_channels, 3, padding=1)
        )
        self.levels = len(widths)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        factor = 2 ** (self.levels - 1)
        if x.shape[-1] % factor or x.shape[-2] % factor:
            raise ValueError(f"image size {tuple(x.shape[-2:])} must be divisible by {factor} for this U-Net")
        if cond.ndim == 1:
            cond = cond[:, None]
        if cond.shape[-1] != self.config.cond_dim:
            raise ValueError(f"expected {self.config.cond_dim} conditioning values, got {cond.shape[-1]}")
        emb = self.encode(cond)
        h = self.stem(x)
        skips = []
        for blocks, down in zip(self.down_blocks, self.downsamples, strict=True):
            for blk in blocks:
                h = blk(h, emb)
            skips.append(h)
            h = down(h)
        for blk in self.mid:
            h = blk(h, emb)
        for blocks, up in zip(self.up_blocks, self.upsamples, strict=True):
            h = torch.cat([h, skips.pop()], dim=1)
            for blk in blocks:
                h = blk(h, emb)
            h = up(h)
        return self.out(h)


def widen_unet(
    model: ConditionalUNet, factor: int, noise: float = 0.01, generator: torch.Generator | None = None
) -> ConditionalUNet:
    """A ``factor`` times wider copy of ``model`` that computes the same function (Net2WiderNet).

    Every feature channel becomes ``factor`` adjacent copies; weights reading widened channels are split
    between the copies, so each sum is unchanged, and interleaved copies keep every GroupNorm group's
    statistics (the group count stays the same). Copies would stay identical under gradient descent, so the
    split carries zero-sum noise of relative size ``noise``: the function is still the same, the copies' outgoing
    weights differ and they learn apart. Lets a trained model grow instead of restarting at the larger width.
    """
    if factor < 1:
        raise ValueError(f"the widening factor must be >= 1, got {factor}")
    c = model.config
    wide = ConditionalUNet(UNetConfig(**{**asdict(c), "base_channels": c.base_channels * factor}))
    for (name, old_m), new_m in zip(model.named_modules(), wide.modules(), strict=True):
        if isinstance(old_m, nn.GroupNorm) and old_m.num_groups != new_m.num_groups:
            raise ValueError(
                f"cannot widen {name} by {factor}: its GroupNorm would go from {old_m.num_groups} to "
                f"{new_m.num_groups} groups; use a base width that is a multiple of {c.groups}"
            )
    old_sd, new_sd = model.state_dict(), wide.state_dict()
    for name, target in new_sd.items():
        w = old_sd[name].detach().clone()
        for dim in range(w.ndim):
            if target.shape[dim] == w.shape[dim]:
                continue
            if target.shape[dim] != factor * w.shape[dim]:
                raise ValueError(f"{name}: cannot map shape {tuple(w.shape)} onto {tuple(target.shape)}")
            w = w.repeat_interleave(factor, dim)
            if dim == 1:  # a weight reading widened input channels: split it between the copies
                w = w / factor
                if noise > 0 and factor > 1:
                    groups = w.unflatten(1, (-1, factor))
                    eps = noise * groups * torch.randn(groups.shape, generator=generator).to(w.device)
                    w = (groups + eps - eps.mean(dim=2, keepdim=True)).flatten(1, 2)
        new_sd[name] = w
    wide.load_state_dict(new_sd)
    return wide


def widen_model[M: nn.Module](
    model: M, factor: int, noise: float = 0.01, generator: torch.Generator | None = None
) -> M:
    """A world or re-projection model (anything with ``config.base_channels`` and a ``unet``) ``factor`` times
    wider, computing the same function (see :func:`widen_unet`)."""
    wide = type(model)(replace(model.config, base_channels=model.config.base_channels * factor))
    wide.unet = widen_unet(model.unet, factor, noise, generator)
    return wide


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
