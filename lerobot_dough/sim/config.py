"""Configuration of the simulated dough cell: physics, workspace, gripper geometry, motion and rendering.

All lengths are metres, times seconds, stresses pascal (2-D: per metre of depth), densities kg/m^3. The
defaults are the "default" fidelity; :meth:`CellConfig.preset` gives the "fast" and "high" variants, whose
fields are in ``configs/sim/<fidelity>.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cache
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


@dataclass
class CellConfig:
    """Everything that defines one simulated cell.

    The fields are grouped as: physics (MLS-MPM with a von Mises yield on the Hencky strain, as
    PlasticineLab), workspace (the camera's field of view on the base's y/z plane; the image is 4:3), gripper
    (Robotiq 3-Finger, outer fingers in pinch mode, seen from the side), motion (straight line in Cartesian
    space at bounded speed, like MoveIt's Cartesian paths) and rendering. The comment above each field is its
    description (and its ``--help`` text).
    """

    #: Fidelity label: fast | default | high. Only CellConfig.preset applies a fidelity's grid_res,
    #: particles_per_cell_side and dt (configs/sim/<fidelity>.yaml); here, set those flags.
    fidelity: Fidelity = "default"

    #: Physics: grid cells across the camera's horizontal field of view (sets dx and cost).
    grid_res: int = 64
    #: Particles per grid cell along each axis when sampling a layout.
    particles_per_cell_side: int = 2
    #: Substep length (s); it must respect the elastic CFL limit (checked by validate).
    dt: float = 4e-4
    #: Dough material: Young's modulus (Pa, 2-D: per metre of depth).
    youngs_modulus: float = 2.0e4
    #: Dough material: Poisson ratio.
    poisson_ratio: float = 0.3
    #: Dough material: von Mises yield stress (Pa, 2-D).
    yield_stress: float = 1200.0
    #: Dough material: density (kg/m^3).
    density: float = 1200.0
    #: Gravity in m/s^2 (pointing down, -z).
    gravity: float = 9.81
    #: Coulomb coefficient of the foil on the table.
    table_friction: float = 0.8
    #: Coulomb coefficient between fingertips and dough (low: the printed tips hardly stick, thesis 4.1;
    #: lifting comes from the grip model, see kernels.grid_update).
    finger_friction: float = 0.3
    #: Contact band outside the fingertips, in grid cells (keeps a node column in contact).
    finger_skin: float = 0.5
    #: Fraction of its depth by which material inside a fingertip is pushed out per substep.
    push_out: float = 0.01
    #: Viscous damping rate (1/s) applied to grid velocities while the tool moves.
    motion_damping: float = 2.0
    #: Stronger damping rate (1/s) of the settling phase after each motion.
    settle_damping: float = 30.0
    #: The settling phase ends once every particle is slower than this (m/s) ...
    settle_speed: float = 4e-3
    #: ... or after this many seconds of settling.
    settle_max_time: float = 0.12
    #: Substeps between two convergence checks of the settling phase.
    settle_check_every: int = 25

    #: Workspace: metres covered by the image horizontally.
    fov_width: float = 0.30
    #: Workspace: metres covered by the image vertically.
    fov_height: float = 0.225
    #: Image row of the table surface as a fraction of the height (shared constant).
    table_row_fraction: float = TABLE_ROW_FRACTION

    #: Gripper: width of one finger group's fingertip in the image at gamma = 0 (m); closed, the two groups
    #: form a blade of twice this width, which must span >= 3 grid cells to cut.
    finger_width: float = 0.0125
    #: Gripper: fingertip extent along the viewing axis: the tool's image width at gamma = +-1 (m).
    finger_depth: float = 0.035
    #: Gripper: fingertip height, the part that touches dough (m).
    finger_height: float = 0.06
    #: Gripper: gap between the two finger groups at d = 1 (m).
    max_opening: float = 0.10

    #: Motion: tool speed along its straight-line path (m/s).
    tool_speed: float = 0.25
    #: Motion: opening / closing speed of the fingers (m/s of gap).
    opening_speed: float = 0.20
    #: Motion: rotation speed of the tool (rad/s).
    rotation_speed: float = 8.0
    #: Distance (m) beyond the dough's bounding box at which the path starts to be simulated; farther away the
    #: tool moves kinematically, without substeps.
    contact_margin: float = 0.012

    #: Rendering: seeded lighting change at every reset.
    randomize_lighting: bool = False
    #: Rendering: seeded colour change at every reset.
    randomize_colors: bool = False
    #: Rendering: std of additive Gaussian pixel noise (0 = off), in 8-bit units.
    camera_noise_std: float = 0.0
    #: Warp device: "cpu" or "cuda", "cuda:0", ...
    device: str = "cpu"

    @classmethod
    def preset(cls, fidelity: Fidelity, **overrides: object) -> CellConfig:
        """A config at fidelity "fast", "default" or "high" (configs/sim/<fidelity>.yaml), with field overrides."""
        return replace(_fidelity_config(cls, fidelity), **overrides)  # type: ignore[arg-type]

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


@cache
def _fidelity_config(cls: type[CellConfig], fidelity: str) -> CellConfig:
    """configs/sim/<fidelity>.yaml: the fields a fidelity changes (read once; callers get copies)."""
    from lerobot_dough.utils.configs import config_file, config_names, decode_config, read_config

    if fidelity not in config_names("sim"):
        raise ValueError(f"unknown fidelity {fidelity!r}; choose one of {config_names('sim')}")
    path = config_file("sim", fidelity)
    cfg = decode_config(cls, read_config(path), path)
    if cfg.fidelity != fidelity:
        raise ValueError(f"{path} sets fidelity {cfg.fidelity!r}, not {fidelity!r}")
    return cfg
