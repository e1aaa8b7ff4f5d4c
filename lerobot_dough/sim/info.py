"""``lerobot-dough sim-info``: print the simulated cell's parameters and write a preview of the display render."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from lerobot_dough.sim.cell import DoughCell, grid_shape
from lerobot_dough.sim.config import CellConfig

logger = logging.getLogger(__name__)


@dataclass
class SimInfoConfig:
    #: Where to write the preview PNG of the display image.
    output: Path = Path("outputs/sim_preview.png")
    #: Seed of the cell's dough sampling and appearance.
    seed: int = 0
    #: The simulated cell's parameters (see --cell.*; the defaults are the "default" fidelity).
    cell: CellConfig = field(default_factory=CellConfig)


def sim_info(cfg: SimInfoConfig) -> Path:
    cell_cfg = cfg.cell.validate()
    nx, nz = grid_shape(cell_cfg)
    lines = [f"{f.name} = {getattr(cell_cfg, f.name)!r}" for f in dataclasses.fields(cell_cfg)]
    lines += [
        f"dx = {cell_cfg.dx * 1000:.2f} mm, grid nodes = {nx} x {nz}",
        f"P-wave speed = {cell_cfg.wave_speed:.2f} m/s, CFL = {cell_cfg.wave_speed * cell_cfg.dt / cell_cfg.dx:.2f}",
        f"closed blade = {cell_cfg.blade_width * 1000:.1f} mm = {cell_cfg.blade_width / cell_cfg.dx:.1f} cells",
    ]
    cell = DoughCell(cell_cfg, seed=cfg.seed)
    cell.reset()
    lines.append(f"particles = {len(cell.particles())}, dough area = {cell.dough_area() * 1e4:.2f} cm^2")
    print("\n".join(lines))
    cfg.output.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(cfg.output), cell.render_display()[..., ::-1]):
        raise OSError(f"could not write the preview image to {cfg.output}")
    logger.info("wrote the display preview to %s", cfg.output)
    return cfg.output
