"""The simulated dough cell: MLS-MPM dough (Warp kernels), a kinematic gripper, motion, settling, rendering.

:class:`BatchedDoughCell` simulates ``n_envs`` independent cells in the same Warp arrays (one launch per kernel
and substep for the whole batch; on CUDA no host synchronisation inside a motion except one small read per
settling check). :class:`DoughCell` is a batch of one with a single-environment interface.
"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from lerobot_dough.actions import as_action
from lerobot_dough.constants import DISPLAY_IMAGE_HW, POLICY_IMAGE_SIZE
from lerobot_dough.sim import kernels
from lerobot_dough.sim.config import CellConfig
from lerobot_dough.sim.geometry import (
    FINGER_FLOATS,
    N_FINGERS,
    TOOL_FLOATS,
    ToolPose,
    clamp_action,
    image_to_world,
    pack_tool_frames,
    plan_motion,
    world_to_image,
)
from lerobot_dough.sim.layout import DoughLayout
from lerobot_dough.sim.render import Appearance, Renderer, resize_image

logger = logging.getLogger(__name__)

#: Step index passed to the grid kernel while settling: beyond every motion, so the tool is at rest.
_SETTLE_STEP = int(kernels.SETTLE_STEP)


@dataclass
class MotionReport:
    """What one commanded action did."""

    commanded: np.ndarray  # the action as given (gamma rounded)
    executed: np.ndarray  # after clamping to the workspace
    clamped: bool  # whether clamping changed anything
    substeps: int  # simulated substeps (motion within contact range + settling)
    motion_substeps: int  # substeps the whole motion takes at bounded speed (simulated or kinematic)
    settle_substeps: int
    contact: bool  # a fingertip touched the dough
    settled: bool  # the settling phase converged below ``settle_speed``
    duration: float = 0.0  # motion time in seconds at the bounded tool speed

    def as_info(self) -> dict[str, object]:
        """A flat dict for a gym ``info``."""
        return {
            "commanded_action": self.commanded.astype(np.float32),
            "executed_action": self.executed.astype(np.float32),
            "clamped": self.clamped,
            "substeps": self.substeps,
            "contact": self.contact,
            "settled": self.settled,
        }


@dataclass
class CellState:
    """An exact copy of one cell's state (particles, gripper, appearance, random generators)."""

    x: np.ndarray
    v: np.ndarray
    C: np.ndarray
    F: np.ndarray
    pose: np.ndarray  # physical tool pose (y, z, theta, gap)
    gripper: np.ndarray  # absolute <x, y, gamma, d>
    appearance: Appearance
    rng_state: dict = field(repr=False)
    unsettled: bool = False

    def copy(self) -> CellState:
        return copy.deepcopy(self)


def _make_params(cfg: CellConfig, spacing: float) -> kernels.SimParams:
    p = kernels.SimParams()
    p.dx = cfg.dx
    p.inv_dx = 1.0 / cfg.dx
    p.dt = cfg.dt
    p.origin = wp.vec2(-kernels.GRID_PAD * cfg.dx, -kernels.GRID_PAD * cfg.dx)
    p.width = cfg.fov_width
    p.height = cfg.height_above_table
    p.mu = cfg.mu
    p.lam = cfg.lam
    p.yield_strain = cfg.yield_stress / (2.0 * cfg.mu)
    p.p_vol = spacing * spacing
    p.gravity = cfg.gravity
    p.table_friction = cfg.table_friction
    p.finger_friction = cfg.finger_friction
    p.motion_decay = math.exp(-cfg.motion_damping * cfg.dt)
    p.settle_decay = math.exp(-cfg.settle_damping * cfg.dt)
    p.skin = cfg.finger_skin * cfg.dx
    p.push_out = cfg.push_out / cfg.dt
    p.max_push = 0.1 * cfg.dx / cfg.dt
    p.min_mass = 1e-4 * cfg.density * spacing * spacing
    p.max_speed = 0.2 * cfg.dx / cfg.dt
    return p


def grid_shape(cfg: CellConfig) -> tuple[int, int]:
    """Grid nodes (ny along the width, nz along the height), including the wall padding."""
    pad = kernels.GRID_PAD
    return cfg.grid_res + 1 + 2 * pad, math.ceil(cfg.height_above_table / cfg.dx) + 1 + 2 * pad


def default_gripper(cfg: CellConfig, layout: DoughLayout) -> np.ndarray:
    """Open gripper, gamma 0, centred above the dough, a little higher than its top."""
    pts = np.concatenate([p.points for p in layout.pieces])
    x = float((pts[:, 0].min() + pts[:, 0].max()) / 2)
    top = float(pts[:, 1].min())
    return np.array([x, max(0.05, top - 0.15), 0.0, 1.0], dtype=np.float64)


class BatchedDoughCell:
    """``n_envs`` simulated dough cells stepped together (Warp on ``config.device``; CPU works too)."""

    def __init__(self, n_envs: int, config: CellConfig | None = None, seed: int | None = None) -> None:
        if not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive int, got {n_envs!r}")
        self.cfg = (config or CellConfig()).validate()
        self.n_envs = n_envs
        self.device = wp.get_device(self.cfg.device)
        self.spacing = self.cfg.dx / self.cfg.particles_per_cell_side
        self.params = _make_params(self.cfg, self.spacing)
        self.renderer = Renderer(self.cfg, self.spacing)
        self.nx, self.nz = grid_shape(self.cfg)
        self._seed_seq = np.random.SeedSequence(seed)
        self._rngs = [np.random.default_rng(s) for s in self._seed_seq.spawn(n_envs)]
        self._capacity = 0
        self._n_particles = np.zeros(n_envs, dtype=np.int64)
        self._pose = np.zeros((n_envs, 4))
        self._gripper = np.zeros((n_envs, 4))
        self._appearance = [Appearance() for _ in range(n_envs)]
        self._unsettled = np.zeros(n_envs, dtype=bool)
        self._initialised = np.zeros(n_envs, dtype=bool)
        shape = (n_envs, self.nx, self.nz)
        with wp.ScopedDevice(self.device):
            self.grid_m = wp.zeros(shape, dtype=float)
            self.grid_mv = wp.zeros(shape, dtype=wp.vec2)
            self.grid_v = wp.zeros(shape, dtype=wp.vec2)
            self.contact = wp.zeros(n_envs, dtype=int)
            self.max_speed = wp.zeros(n_envs, dtype=float)
            self.n_frames = wp.zeros(n_envs, dtype=int)
            self.lo = wp.zeros((n_envs, 2), dtype=float)
            self.hi = wp.zeros((n_envs, 2), dtype=float)
            self.grip_prev = wp.zeros((n_envs, 2), dtype=int)
            self.grip_cur = wp.zeros((n_envs, 2), dtype=int)
            self.n_particles_wp = wp.zeros(n_envs, dtype=int)
            # serial path: per-env grid region of the last substep, step counters
            self.region = wp.array(np.tile(np.array([kernels.EMPTY_LO, kernels.EMPTY_LO, -1, -1], dtype=np.int32),
                                           (n_envs, 1)), dtype=int)  # fmt: skip
            self.counts = wp.zeros((n_envs, 3), dtype=int)
            self.settle_max = wp.zeros(n_envs, dtype=int)
        # CPU: one launch per step (kernels.simulate_step); CUDA: the parallel kernels, one launch each per substep
        self._serial = self.device.is_cpu
        self._tools_capacity = 0
        self.modes: wp.array | None = None
        self.tools: wp.array | None = None
        self._cmds: tuple | None = None
        self._alloc_particles(1)
        self._alloc_tools(1)

    # --- allocation -------------------------------------------------------------------------------------------
    def _alloc_particles(self, capacity: int) -> None:
        """(Re)allocate particle arrays with room for ``capacity`` particles per env, keeping the contents."""
        if capacity <= self._capacity:
            return
        old = None if self._capacity == 0 else self._host_particles()
        e = self.n_envs
        with wp.ScopedDevice(self.device):
            self.x = wp.zeros((e, capacity), dtype=wp.vec2)
            self.v = wp.zeros((e, capacity), dtype=wp.vec2)
            self.C = wp.zeros((e, capacity), dtype=wp.mat22)
            eye = np.tile(np.eye(2, dtype=np.float32), (e, capacity, 1, 1))
            self.F = wp.array(eye, dtype=wp.mat22)
            self.mass = wp.zeros((e, capacity), dtype=float)
        if old is not None:
            x, v, c, f, m = old
            n = x.shape[1]
            for name, arr in (("x", x), ("v", v), ("C", c), ("F", f), ("mass", m)):
                full = getattr(self, name).numpy()
                full[:, :n] = arr
                getattr(self, name).assign(full)
        self._capacity = capacity
        self._cmds = None

    def _alloc_tools(self, frames: int) -> None:
        if frames <= self._tools_capacity:
            return
        frames = max(frames, int(self._tools_capacity * 1.5))
        self.tools = wp.zeros((self.n_envs, frames, TOOL_FLOATS), dtype=float, device=self.device)
        self.modes = wp.zeros((self.n_envs, frames), dtype=int, device=self.device)
        self._tools_capacity = frames
        self._cmds = None

    def _host_particles(self) -> tuple[np.ndarray, ...]:
        return tuple(a.numpy() for a in (self.x, self.v, self.C, self.F, self.mass))

    # --- reset ------------------------------------------------------------------------------------------------
    def reset(
        self,
        layouts: DoughLayout | Sequence[DoughLayout | None] | None = None,
        grippers: np.ndarray | None = None,
        seed: int | Sequence[int] | None = None,
        env_ids: Sequence[int] | None = None,
    ) -> None:
        """Start new episodes in ``env_ids`` (default: all): sample particles for the layouts (default layout
        when None), place the gripper (default: open above the dough), draw the appearance."""
        ids = list(range(self.n_envs)) if env_ids is None else [int(i) for i in env_ids]
        for i in ids:
            if not 0 <= i < self.n_envs:
                raise ValueError(f"env id {i} out of range for {self.n_envs} envs")
        if layouts is None or isinstance(layouts, DoughLayout):
            layouts = [layouts] * len(ids)
        if len(layouts) != len(ids):
            raise ValueError(f"got {len(layouts)} layouts for {len(ids)} envs")
        seeds: list[int | None]
        if seed is None or isinstance(seed, int | np.integer):
            seeds = [None] * len(ids) if seed is None else [int(seed) + k for k in range(len(ids))]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != len(ids):
                raise ValueError(f"got {len(seeds)} seeds for {len(ids)} envs")
        if grippers is not None:
            grippers = np.asarray(grippers, dtype=np.float64).reshape(len(ids), -1)
        positions = []
        for k, i in enumerate(ids):
            if seeds[k] is not None:
                self._rngs[i] = np.random.default_rng(seeds[k])
            layout = layouts[k] or DoughLayout.default()
            if not isinstance(layout, DoughLayout):
                raise ValueError(f"layout must be a DoughLayout, got {type(layout).__name__}")
            rng = self._rngs[i]
            pts = layout.sample_particles(
                self.cfg.fov_width, self.cfg.fov_height, self.cfg.table_row_fraction, self.spacing, rng
            )
            positions.append(pts)
            grip = (
                default_gripper(self.cfg, layout)
                if grippers is None
                else as_action(grippers[k], name="gripper")
            )
            grip, _ = clamp_action(self.cfg, grip)
            self._gripper[i] = grip
            self._pose[i] = ToolPose.from_action(self.cfg, grip).as_array()
            self._appearance[i] = Appearance.sample(self.cfg, rng)
        self._alloc_particles(max(len(p) for p in positions))
        x, v, c, f, m = self._host_particles()
        for k, i in enumerate(ids):
            n = len(positions[k])
            x[i] = 0.0
            x[i, :n] = positions[k]
            v[i] = 0.0
            c[i] = 0.0
            f[i] = np.eye(2)
            m[i] = 0.0
            m[i, :n] = self.cfg.density * self.spacing**2
            self._n_particles[i] = n
            self._unsettled[i] = True  # let the dough come to rest under gravity at the first step
            self._initialised[i] = True
        self._upload(x, v, c, f, m)
        # settle the fresh layout so that episodes start from rest
        self._settle_only(ids)

    def _upload(self, x, v, c, f, m) -> None:
        self.n_particles_wp.assign(self._n_particles.astype(np.int32))
        self.x.assign(x)
        self.v.assign(v)
        self.C.assign(c)
        self.F.assign(f)
        self.mass.assign(m)

    def _require_reset(self) -> None:
        if not self._initialised.all():
            raise RuntimeError("call reset() before step()/render(): some environments hold no dough yet")

    # --- stepping ---------------------------------------------------------------------------------------------
    def _commands(self) -> tuple:
        """Recorded kernel launches of one substep (re-recorded when arrays are reallocated): replaying them
        costs a fraction of ``wp.launch``'s Python overhead, which dominates on CPU at this problem size."""
        if self._cmds is None:
            dim_p = (self.n_envs, self._capacity)
            p = self.params
            self._cmds = (
                wp.launch(kernels.p2g, dim=dim_p, inputs=[p, self.x, self.v, self.C, self.F, self.mass, self.grid_m,
                                                          self.grid_mv, self.grip_prev, self.grip_cur],
                          device=self.device, record_cmd=True),
                wp.launch(kernels.grid_update, dim=(self.n_envs, self.nx, self.nz),
                          inputs=[p, 0, self.tools, self.n_frames, self.grid_m, self.grid_mv, self.grid_v,
                                  self.contact, self.grip_cur, self.grip_prev], device=self.device, record_cmd=True),
                wp.launch(kernels.g2p, dim=dim_p, inputs=[p, self.x, self.v, self.C, self.mass, self.grid_v,
                                                          self.max_speed], device=self.device, record_cmd=True),
            )  # fmt: skip
        return self._cmds

    def _launch_substep(self, step: int) -> None:
        """One substep of every env with the kernels of this device's path (the tests compare it with the
        NumPy reference)."""
        if not self._serial:
            self._launch_substep_parallel(step)
            return
        self.n_particles_wp.assign(self._n_particles.astype(np.int32))
        wp.launch(kernels.substep_serial, dim=self.n_envs,
                  inputs=[self.params, step, self.x, self.v, self.C, self.F, self.mass, self.n_particles_wp,
                          self.grid_m, self.grid_mv, self.grid_v, self.tools, self.n_frames, self.contact,
                          self.grip_prev, self.grip_cur, self.region, self.max_speed], device=self.device)  # fmt: skip

    def _launch_substep_parallel(self, step: int) -> None:
        p2g, grid, g2p = self._commands()
        p2g.launch()
        grid.set_param_at_index(1, step)
        grid.launch()
        g2p.launch()

    def _dough_bounds(self) -> np.ndarray:
        """(n_envs, 4) = (ymin, zmin, ymax, zmax) of each env's particles."""
        self.lo.fill_(1e9)
        self.hi.fill_(-1e9)
        wp.launch(kernels.bounds, dim=(self.n_envs, self._capacity), inputs=[self.x, self.mass, self.lo, self.hi],
                  device=self.device)  # fmt: skip
        return np.concatenate([self.lo.numpy(), self.hi.numpy()], axis=1)

    def _run(self, modes: np.ndarray, settle_max: np.ndarray) -> np.ndarray:
        """Simulate the motion frames selected by ``modes`` (n_envs, horizon) (see kernels.simulate_step) and
        then settle each env for at most ``settle_max[e]`` substeps. Returns (n_envs, 3) int counts: motion
        substeps simulated, settling substeps, settled flag. The tool frames must be uploaded already."""
        if self._serial:
            if modes.shape[1]:
                full = np.zeros((self.n_envs, self._tools_capacity), dtype=np.int32)
                full[:, : modes.shape[1]] = modes
                self.modes.assign(full)
            self.settle_max.assign(settle_max.astype(np.int32))
            cfg = self.cfg
            wp.launch(kernels.simulate_step, dim=self.n_envs,
                      inputs=[self.params, self.x, self.v, self.C, self.F, self.mass, self.n_particles_wp,
                              self.grid_m, self.grid_mv, self.grid_v, self.tools, self.n_frames, self.modes,
                              self.settle_max, int(cfg.settle_check_every), float(cfg.settle_speed), self.contact,
                              self.grip_prev, self.grip_cur, self.region, self.counts, self.max_speed],
                      device=self.device)  # fmt: skip
            return self.counts.numpy().astype(np.int64)
        # parallel path: one launch per kernel and substep for the whole batch, so every env runs the union of
        # the substeps any env needs; frames marked 2 run while that env's dough moves (read every
        # settle_check_every such substeps, as the serial kernel checks)
        cfg = self.cfg
        every = int(cfg.settle_check_every)
        moving = np.ones(self.n_envs, dtype=bool)
        since = np.zeros(self.n_envs, dtype=np.int64)
        near = (modes == 1).any(axis=1)
        counts = np.zeros((self.n_envs, 3), dtype=np.int64)
        for k in range(modes.shape[1]):
            optional = modes[:, k] == 2
            run = (modes[:, k] == 1) | (optional & moving)
            if not run.any():
                continue
            counted = run & optional
            check = counted & (since + 1 >= every)
            if check.any():
                self.max_speed.zero_()
            self._launch_substep_parallel(k)
            counts[:, 0] += 1
            since[counted] += 1
            if check.any():
                still = self.max_speed.numpy() < cfg.settle_speed
                moving[check & still] = False
                since[check] = 0
        rested = ~near & ~moving
        settle_max = np.where(rested, 0, settle_max)
        counts[rested, 2] = 1
        cap = int(settle_max.max()) if len(settle_max) else 0
        if cap > 0:
            done, ok = self._settle_parallel(cap)
            counts[settle_max > 0, 1] = done
            counts[settle_max > 0, 2] = ok[settle_max > 0]
        return counts

    def _settle_parallel(self, max_steps: int) -> tuple[int, np.ndarray]:
        """Damped settling with the tools at rest until every env is slower than ``settle_speed``."""
        every = self.cfg.settle_check_every
        done = 0
        speed = np.full(self.n_envs, np.inf)
        while done < max_steps:
            n = min(every, max_steps - done)
            for k in range(n):
                if k == n - 1:
                    self.max_speed.zero_()
                self._launch_substep_parallel(_SETTLE_STEP)
            done += n
            speed = self.max_speed.numpy()
            if np.all(speed < self.cfg.settle_speed):
                break
        return done, speed < self.cfg.settle_speed

    def _settle_only(self, ids: Sequence[int]) -> None:
        """Settle after a reset, with the gripper at rest at its pose."""
        frames = np.stack([pack_tool_frames(self.cfg, ToolPose(*self._pose[i]), np.zeros((0, 4)))
                           for i in range(self.n_envs)])  # fmt: skip
        self._alloc_tools(1)
        tools = np.zeros((self.n_envs, self._tools_capacity, TOOL_FLOATS), dtype=np.float32)
        tools[:, :1] = frames
        self.tools.assign(tools)
        self.n_frames.zero_()
        settle_max = np.zeros(self.n_envs, dtype=np.int64)
        settle_max[list(ids)] = round(self.cfg.settle_max_time * 2 / self.cfg.dt)
        counts = self._run(np.zeros((self.n_envs, 0), dtype=np.int32), settle_max)
        for i in ids:
            self._unsettled[i] = not counts[i, 2]

    def _near_frames(self, frames: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """Per packed tool frame: whether either fingertip comes within contact range of the dough's bounding box
        (each finger on its own: an open gripper straddling the dough is not near it)."""
        cfg = self.cfg
        margin = cfg.contact_margin + 2 * cfg.dx
        f = frames.reshape(len(frames), N_FINGERS, FINGER_FLOATS)
        lo = f[:, :, 0:2] - f[:, :, 2:4]
        hi = f[:, :, 0:2] + f[:, :, 2:4]
        # a fingertip touching the table seals against it (kernels.box_contact): it reaches down to the table
        lo[:, :, 1] = np.where(lo[:, :, 1] <= cfg.finger_skin * cfg.dx, -np.inf, lo[:, :, 1])
        dlo, dhi = bounds[:2] - margin, bounds[2:] + margin
        hit = (
            (lo[..., 0] <= dhi[0]) & (hi[..., 0] >= dlo[0]) & (lo[..., 1] <= dhi[1]) & (hi[..., 1] >= dlo[1])
        )
        return hit.any(axis=1)

    def step(self, actions: np.ndarray) -> list[MotionReport]:
        """Execute one absolute action <x, y, gamma, d> per env (shape (n_envs, 4)): straight-line motion at
        bounded speed (simulated only where the tool is within contact range of the dough), then settling.

        The simulator's one action check: each row goes through ``actions.as_action`` here (or in
        :meth:`DoughCell.step`), nowhere above it."""
        self._require_reset()
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[0] != self.n_envs:
            raise ValueError(f"actions must have shape ({self.n_envs}, 4), got {actions.shape}")
        return self._execute([as_action(a) for a in actions])

    def _execute(self, actions: list[np.ndarray]) -> list[MotionReport]:
        """:meth:`step` for actions ``as_action`` has already validated, one (4,) float64 array per env."""
        self._require_reset()
        cfg = self.cfg
        commanded, executed, clamped, frames = [], [], [], []
        n_motion = np.zeros(self.n_envs, dtype=np.int64)
        for i in range(self.n_envs):
            cmd = actions[i]
            exe, was_clamped = clamp_action(cfg, cmd)
            start = ToolPose(*self._pose[i])
            poses = plan_motion(cfg, start, ToolPose.from_action(cfg, exe))
            commanded.append(cmd)
            executed.append(exe)
            clamped.append(was_clamped)
            frames.append(pack_tool_frames(cfg, start, poses))
            n_motion[i] = len(poses)
        horizon = int(n_motion.max())
        self._alloc_tools(horizon + 1)
        tools = np.zeros((self.n_envs, self._tools_capacity, TOOL_FLOATS), dtype=np.float32)
        for i, fr in enumerate(frames):
            tools[i, : len(fr)] = fr
        self.tools.assign(tools)
        self.n_frames.assign(n_motion.astype(np.int32))
        # which substeps need simulating: the tool within contact range of the env's dough (1), or the dough
        # still moving after an unsettled step (2: simulated while it moves)
        bounds = self._dough_bounds()
        modes = np.zeros((self.n_envs, horizon), dtype=np.int32)
        near_env = np.zeros(self.n_envs, dtype=bool)
        for i in range(self.n_envs):
            n = int(n_motion[i])
            if n == 0:
                continue
            hit = self._near_frames(frames[i][:n], bounds[i])
            modes[i, :n] = np.where(hit, 1, 2 if self._unsettled[i] else 0)
            near_env[i] = bool(hit.any())
        needs_settle = near_env | self._unsettled
        settle_max = np.where(needs_settle, round(cfg.settle_max_time / cfg.dt), 0)
        self.contact.zero_()
        counts = self._run(modes, settle_max)
        settled = np.where(needs_settle, counts[:, 2] > 0, ~self._unsettled)
        self._unsettled = ~settled
        contact = self.contact.numpy().astype(bool)
        reports = []
        for i in range(self.n_envs):
            self._pose[i] = ToolPose.from_action(cfg, executed[i]).as_array()
            self._gripper[i] = executed[i]
            reports.append(
                MotionReport(
                    commanded=commanded[i],
                    executed=executed[i],
                    clamped=clamped[i],
                    substeps=int(counts[i, 0] + counts[i, 1]),
                    motion_substeps=int(n_motion[i]),
                    settle_substeps=int(counts[i, 1]),
                    contact=bool(contact[i]),
                    settled=bool(settled[i]),
                    duration=float(n_motion[i] * cfg.dt),
                )
            )
        return reports

    # --- observation ------------------------------------------------------------------------------------------
    @property
    def gripper_state(self) -> np.ndarray:
        """(n_envs, 4) float32 absolute <x, y, gamma, d>."""
        return self._gripper.astype(np.float32)

    def particles(self, env: int = 0) -> np.ndarray:
        """(N, 2) float64 particle positions of one env in metres (world y right, z up from the table)."""
        n = self._n_particles[env]
        return self.x.numpy()[env, :n].astype(np.float64)

    def deformation(self, env: int = 0) -> np.ndarray:
        """(N, 2, 2) deformation gradients of one env's particles."""
        return self.F.numpy()[env, : self._n_particles[env]].astype(np.float64)

    def dough_area(self, env: int = 0) -> float:
        """Dough area in m^2 (side view): sum of particle areas times det F."""
        f = self.deformation(env)
        return float(np.sum(np.linalg.det(f)) * self.spacing**2)

    def dough_mask_truth(self, height: int = POLICY_IMAGE_SIZE, width: int = POLICY_IMAGE_SIZE, env: int = 0):
        """Ground-truth occupancy (bool HxW) of the dough in the camera's field of view (no occlusion)."""
        mask = self.renderer.dough_mask(self.particles(env)).astype(np.uint8) * 255
        return resize_image(mask, height, width) >= 128

    def render(
        self,
        height: int = POLICY_IMAGE_SIZE,
        width: int = POLICY_IMAGE_SIZE,
        rng: np.random.Generator | None = None,
        env: int | None = None,
    ) -> np.ndarray:
        """Camera images (n_envs, H, W, 3) uint8 (or one (H, W, 3) image when ``env`` is given)."""
        self._require_reset()
        if (
            not (isinstance(height, int | np.integer) and isinstance(width, int | np.integer))
            or min(height, width) < 8
        ):
            raise ValueError(f"render size must be integers >= 8, got {height}x{width}")
        ids = range(self.n_envs) if env is None else [env]
        x = self.x.numpy()
        out = []
        for i in ids:
            noise_rng = rng if rng is not None else self._rngs[i]
            img = self.renderer.draw(
                x[i, : self._n_particles[i]], self._pose[i], self._appearance[i], noise_rng
            )
            out.append(resize_image(img, int(height), int(width)))
        return out[0] if env is not None else np.stack(out)

    def render_display(self, rng: np.random.Generator | None = None, env: int | None = None) -> np.ndarray:
        """The larger 4:3 display image (DISPLAY_IMAGE_HW) of the same state and field of view."""
        return self.render(*DISPLAY_IMAGE_HW, rng=rng, env=env)

    # --- state ------------------------------------------------------------------------------------------------
    def snapshot(self, env: int = 0) -> CellState:
        n = self._n_particles[env]
        x, v, c, f, _ = self._host_particles()
        return CellState(
            x=x[env, :n].copy(), v=v[env, :n].copy(), C=c[env, :n].copy(), F=f[env, :n].copy(),
            pose=self._pose[env].copy(), gripper=self._gripper[env].copy(), appearance=self._appearance[env],
            rng_state=copy.deepcopy(self._rngs[env].bit_generator.state), unsettled=bool(self._unsettled[env]),
        )  # fmt: skip

    def restore(self, state: CellState, env: int = 0) -> None:
        if not isinstance(state, CellState):
            raise ValueError(f"restore() needs a CellState, got {type(state).__name__}")
        n = len(state.x)
        self._alloc_particles(n)
        x, v, c, f, m = self._host_particles()
        x[env] = 0.0
        v[env] = 0.0
        c[env] = 0.0
        f[env] = np.eye(2)
        m[env] = 0.0
        x[env, :n], v[env, :n], c[env, :n], f[env, :n] = state.x, state.v, state.C, state.F
        m[env, :n] = self.cfg.density * self.spacing**2
        self._n_particles[env] = n
        self._upload(x, v, c, f, m)
        self._pose[env] = state.pose
        self._gripper[env] = state.gripper
        self._appearance[env] = state.appearance
        self._rngs[env] = np.random.default_rng()
        self._rngs[env].bit_generator.state = copy.deepcopy(state.rng_state)
        self._unsettled[env] = state.unsettled
        self._initialised[env] = True

    # --- coordinates ------------------------------------------------------------------------------------------
    def image_to_world(self, x, y):
        return image_to_world(self.cfg, x, y)

    def world_to_image(self, y, z):
        return world_to_image(self.cfg, y, z)


class DoughCell:
    """One simulated dough cell (a :class:`BatchedDoughCell` of one environment)."""

    def __init__(self, config: CellConfig | None = None, seed: int | None = None) -> None:
        self._batch = BatchedDoughCell(1, config, seed)
        self.cfg = self._batch.cfg

    @property
    def config(self) -> CellConfig:
        return self.cfg

    def reset(
        self, layout: DoughLayout | None = None, gripper: np.ndarray | None = None, seed: int | None = None
    ) -> None:
        """New episode: dough from ``layout`` (default block), gripper at absolute <x, y, gamma, d> (default: open,
        gamma 0, above the dough); the dough settles under gravity before the first step."""
        grippers = None if gripper is None else np.asarray(gripper, dtype=np.float64)[None]
        self._batch.reset(layout, grippers, None if seed is None else [seed])

    def step(self, action: np.ndarray | Mapping[str, float]) -> MotionReport:
        """Execute one absolute action <x, y, gamma, d> or ``{x, y, gamma, d}`` dict (see
        :meth:`BatchedDoughCell.step`); validated once, here."""
        return self._batch._execute([as_action(action)])[0]

    @property
    def gripper_state(self) -> np.ndarray:
        return self._batch.gripper_state[0]

    def render(
        self,
        height: int = POLICY_IMAGE_SIZE,
        width: int = POLICY_IMAGE_SIZE,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        return self._batch.render(height, width, rng=rng, env=0)

    def render_display(self, rng: np.random.Generator | None = None) -> np.ndarray:
        return self._batch.render_display(rng=rng, env=0)

    def particles(self) -> np.ndarray:
        return self._batch.particles(0)

    def deformation(self) -> np.ndarray:
        return self._batch.deformation(0)

    def dough_area(self) -> float:
        return self._batch.dough_area(0)

    def dough_mask_truth(self, height: int = POLICY_IMAGE_SIZE, width: int = POLICY_IMAGE_SIZE) -> np.ndarray:
        return self._batch.dough_mask_truth(height, width, env=0)

    def snapshot(self) -> CellState:
        return self._batch.snapshot(0)

    def restore(self, state: CellState) -> None:
        self._batch.restore(state, 0)

    def image_to_world(self, x, y):
        return image_to_world(self.cfg, x, y)

    def world_to_image(self, y, z):
        return world_to_image(self.cfg, y, z)
