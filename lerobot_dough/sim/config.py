"""Configuration of the simulated dough cell: physics, workspace, gripper geometry, motion and rendering.

All lengths are metres, times seconds, stresses pascal (2-D: per metre of depth), densities kg/m^3. The
defaults are the "default" fidelity; :meth:`CellConfig.preset` gives the "fast" and "high" variants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

from lerobot_dough.constants import TABLE_ROW_FRACTION

Fidelity = Literal["fast", "default", "high"]

#: Std of the Gaussian that smooths the particles' density into the rendered dough outline, in particle spacings:
#: wide enough that the density inside the dough is flat (a particle lattice's ripple is about 1 % at 0.6), and
#: as narrow as that allows, so that edges and small features stay sharp.
DOUGH_SMOOTHING: float = 0.6
#: Pores of the rendered dough narrower than this many particle spacings are closed: where the particles of
#: worked dough drift apart, the sampling leaves gaps that the material does not have.
DOUGH_PORE_CLOSING: float = 1.6

#: Per-preset overrides: grid cells across the field of view, particles per cell side, substep length.
_PRESETS: dict[str, dict[str, float | int]] = {
    "fast": {"grid_res": 48, "particles_per_cell_side": 2, "dt": 6e-4},
    "default": {},
    "high": {"grid_res": 96, "particles_per_cell_side": 3, "dt": 2.5e-4},
}


@dataclass
class CellConfig:
    """Everything that defines one simulated cell.

    Physics (MLS-MPM with a von Mises yield on the Hencky strain, as PlasticineLab):
        grid_res: grid cells across the camera's horizontal field of view (sets dx and cost).
        particles_per_cell_side: particles per grid cell along each axis when sampling a layout.
        dt: substep length; it must respect the elastic CFL limit (checked by :meth:`validate`).
        youngs_modulus, poisson_ratio, yield_stress, density: dough material.
        gravity: m/s^2 (pointing down, -z).
        table_friction: Coulomb coefficient of the foil on the table.
        finger_friction: Coulomb coefficient between fingertips and dough (low: the printed tips hardly stick, thesis 4.1;
            lifting comes from the grip model, see kernels.grid_update).
        finger_skin: contact band outside the fingertips, in grid cells (keeps a node column in contact).
        push_out: fraction of its depth by which material inside a fingertip is pushed out per substep.
        motion_damping: viscous damping rate (1/s) applied to grid velocities while the tool moves.
        settle_damping: stronger damping rate (1/s) of the settling phase after each motion.
        settle_speed: the settling phase ends once every particle is slower than this (m/s) ...
        settle_max_time: ... or after this many seconds of settling.
        settle_check_every: substeps between two convergence checks of the settling phase.
    Workspace (the camera's field of view on the base's y/z plane; the image is 4:3):
        fov_width, fov_height: metres covered by the image horizontally / vertically.
        table_row_fraction: image row of the table surface as a fraction of the height (shared constant).
    Gripper (Robotiq 3-Finger, outer fingers in pinch mode, seen from the side):
        finger_width: width of one finger group's fingertip in the image at gamma = 0; closed, the two groups
            form a blade of twice this width, which must span >= 3 grid cells to cut.
        finger_depth: fingertip extent along the viewing axis: the tool's image width at gamma = +-1.
        finger_height: fingertip height (the part that touches dough).
        max_opening: gap between the two finger groups at d = 1.
    Motion (straight line in Cartesian space at bounded speed, like MoveIt's Cartesian paths):
        tool_speed (m/s), opening_speed (m/s of gap), rotation_speed (rad/s).
        contact_margin: distance (m) beyond the dough's bounding box at which the path starts to be simulated;
            farther away the tool moves kinematically, without substeps.
    Rendering:
        randomize_lighting, randomize_colors: per-reset seeded appearance changes.
        camera_noise_std: std of additive Gaussian pixel noise (0 = off), in 8-bit units.
    device: Warp device ("cpu" or "cuda", "cuda:0", ...).
    """

    fidelity: Fidelity = "default"
    # --- physics
    grid_res: int = 64
    particles_per_cell_side: int = 2
    dt: float = 4e-4
    youngs_modulus: float = 2.0e4
    poisson_ratio: float = 0.3
    yield_stress: float = 1200.0
    density: float = 1200.0
    gravity: float = 9.81
    table_friction: float = 0.8
    finger_friction: float = 0.3
    finger_skin: float = 0.5
    push_out: float = 0.01
    motion_damping: float = 2.0
    settle_damping: float = 30.0
    settle_speed: float = 4e-3
    settle_max_time: float = 0.12
    settle_check_every: int = 25
    # --- workspace
    fov_width: float = 0.30
    fov_height: float = 0.225
    table_row_fraction: float = TABLE_ROW_FRACTION
    # --- gripper
    finger_width: float = 0.0125
    finger_depth: float = 0.035
    finger_height: float = 0.06
    max_opening: float = 0.10
    # --- motion
    tool_speed: float = 0.25
    opening_speed: float = 0.20
    rotation_speed: float = 8.0
    contact_margin: float = 0.012
    # --- rendering
    randomize_lighting: bool = False
    randomize_colors: bool = False
    camera_noise_std: float = 0.0
    device: str = "cpu"

    @classmethod
    def preset(cls, fidelity: Fidelity, **overrides: object) -> CellConfig:
        """A config at fidelity "fast", "default" or "high", with optional field overrides."""
        if fidelity not in _PRESETS:
            raise ValueError(f"unknown fidelity {fidelity!r}; choose one of {sorted(_PRESETS)}")
        cfg = replace(cls(), fidelity=fidelity, **_PRESETS[fidelity])  # type: ignore[arg-type]
        return replace(cfg, **overrides)  # type: ignore[arg-type]

    # --- derived quantities ---------------------------------------------------------------------------------
    @property
    def dx(self) -> float:
        """Grid spacing in metres."""
        return self.fov_width / self.grid_res

    @property
    def height_above_table(self) -> float:
        """Visible height above the table surface (the simulated region), metres."""
        return self.table_row_fraction * self.fov_height

    @property
    def mu(self) -> float:
        """Shear modulus (Lame mu)."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lam(self) -> float:
        """First Lame parameter."""
        nu = self.poisson_ratio
        return self.youngs_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def wave_speed(self) -> float:
        """P-wave speed sqrt((lambda + 2 mu) / rho): sets the largest stable substep."""
        return math.sqrt((self.lam + 2.0 * self.mu) / self.density)

    @property
    def blade_width(self) -> float:
        """Width of the closed gripper (both finger groups together) at gamma = 0."""
        return 2.0 * self.finger_width

    def validate(self) -> CellConfig:
        """Raise ValueError naming the first inconsistent field; return self for chaining."""
        positive = (
            "grid_res", "particles_per_cell_side", "dt", "youngs_modulus", "yield_stress", "density",
            "fov_width", "fov_height", "finger_width", "finger_depth", "finger_height", "max_opening",
            "tool_speed", "opening_speed", "rotation_speed", "settle_max_time", "settle_check_every",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"CellConfig.{name} must be a finite positive number, got {value!r}")
        nonneg = ("gravity", "table_friction", "finger_friction", "motion_damping", "settle_damping",
                  "settle_speed", "contact_margin", "camera_noise_std", "finger_skin", "push_out")  # fmt: skip
        for name in nonneg:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"CellConfig.{name} must be a finite number >= 0, got {value!r}")
        if not 0.0 <= self.poisson_ratio < 0.49:
            raise ValueError(f"CellConfig.poisson_ratio must be in [0, 0.49), got {self.poisson_ratio}")
        if not 0.2 <= self.table_row_fraction <= 0.95:
            raise ValueError(
                f"CellConfig.table_row_fraction must be in [0.2, 0.95], got {self.table_row_fraction}"
            )
        if self.grid_res < 16:
            raise ValueError(f"CellConfig.grid_res must be >= 16, got {self.grid_res}")
        cfl = self.wave_speed * self.dt / self.dx
        if cfl > 0.6:
            raise ValueError(
                f"CellConfig.dt={self.dt:g} s is unstable for this grid and material "
                f"(CFL {cfl:.2f} > 0.6); use dt <= {0.6 * self.dx / self.wave_speed:.2e}"
            )
        if self.tool_speed * self.dt > 0.25 * self.dx:
            raise ValueError(
                f"CellConfig.tool_speed={self.tool_speed} m/s moves the tool more than a quarter cell per substep"
            )
        if self.blade_width < 3.0 * self.dx:
            raise ValueError(
                f"the closed blade (2 * finger_width = {self.blade_width:.4f} m) spans fewer than 3 grid cells "
                f"(dx = {self.dx:.4f} m): cuts would heal; widen the fingers or refine the grid"
            )
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise ValueError(f"CellConfig.device must be 'cpu' or 'cuda[:n]', got {self.device!r}")
        return self
