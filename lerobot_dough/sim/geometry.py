"""Camera <-> world coordinates, the gripper as the camera sees it, and straight-line motion plans.

World frame (the base's y/z plane, as in thesis 4.1.1): ``y`` metres to the right from the image's left edge,
``z`` metres up from the table surface. Normalised image coordinates: ``x`` to the right, ``y`` downwards, both in
[0, 1]; the table surface is the image row ``table_row_fraction``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lerobot_dough.constants import ABS_ACTION_HIGH, ABS_ACTION_LOW, GAMMA_TO_DEGREES
from lerobot_dough.sim.config import CellConfig

#: Floats per finger in a packed tool frame: centre (y, z), half extents (y, z), velocity (y, z).
FINGER_FLOATS = 6
#: Fingers (finger groups) per tool frame.
N_FINGERS = 2
TOOL_FLOATS = FINGER_FLOATS * N_FINGERS


def image_to_world(cfg: CellConfig, x: float | np.ndarray, y: float | np.ndarray) -> tuple:
    """Normalised image coordinates -> world (y, z) in metres (z = 0 on the table)."""
    return np.multiply(x, cfg.fov_width), np.multiply(np.subtract(cfg.table_row_fraction, y), cfg.fov_height)


def world_to_image(cfg: CellConfig, y: float | np.ndarray, z: float | np.ndarray) -> tuple:
    """World (y, z) in metres -> normalised image coordinates (x right, y down)."""
    return np.divide(y, cfg.fov_width), np.subtract(cfg.table_row_fraction, np.divide(z, cfg.fov_height))


def clamp_action(cfg: CellConfig, action: np.ndarray) -> tuple[np.ndarray, bool]:
    """Clamp a validated action to the workspace: x, d into [0, 1]; y into [0, table row] so that the fingertips
    never go below the table surface. Returns (executed action, whether anything changed)."""
    low = ABS_ACTION_LOW.astype(np.float64).copy()
    high = ABS_ACTION_HIGH.astype(np.float64).copy()
    high[1] = min(high[1], cfg.table_row_fraction)
    executed = np.clip(action, low, high)
    return executed, bool(np.any(executed != action))


@dataclass(frozen=True)
class ToolPose:
    """Physical gripper pose: fingertip-bottom centre (y, z) in metres, rotation angle theta (rad), gap (m)."""

    y: float
    z: float
    theta: float
    gap: float

    @classmethod
    def from_action(cls, cfg: CellConfig, action: np.ndarray) -> ToolPose:
        wy, wz = image_to_world(cfg, float(action[0]), float(action[1]))
        theta = math.radians(GAMMA_TO_DEGREES[round(float(action[2]))])
        return cls(float(wy), float(wz), theta, float(action[3]) * cfg.max_opening)

    def as_array(self) -> np.ndarray:
        return np.array([self.y, self.z, self.theta, self.gap], dtype=np.float64)


def finger_boxes(cfg: CellConfig, poses: np.ndarray) -> np.ndarray:
    """Fingertip boxes as the camera sees them for (..., 4) poses (y, z, theta, gap) -> (..., 2, 4) with
    (centre y, centre z, half width, half height) per finger group.

    At gamma = 0 (theta = 0) the two groups face each other along the image x axis, separated by the gap; turning
    about the vertical tool axis by theta projects their offset by cos(theta) and widens each group towards the
    fingertip's depth, so at +-90 degrees both coincide as one tool of width ``finger_depth``.
    """
    y, z, theta, gap = (poses[..., i] for i in range(4))
    c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta))
    offset = (gap / 2 + cfg.finger_width / 2) * np.cos(theta)
    half_w = (cfg.finger_width * c + cfg.finger_depth * s) / 2
    half_h = np.full_like(y, cfg.finger_height / 2)
    cz = z + cfg.finger_height / 2
    left = np.stack([y - offset, cz, half_w, half_h], axis=-1)
    right = np.stack([y + offset, cz, half_w, half_h], axis=-1)
    return np.stack([left, right], axis=-2)


def plan_motion(cfg: CellConfig, start: ToolPose, goal: ToolPose) -> np.ndarray:
    """Poses (n, 4) at the end of each substep of a straight-line motion from ``start`` to ``goal``.

    Position, opening and orientation change together (like a MoveIt Cartesian path with the gripper command sent
    at the same time); the duration is set by the slowest of the three bounded speeds.
    """
    p0, p1 = start.as_array(), goal.as_array()
    dist = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
    duration = max(
        dist / cfg.tool_speed, abs(p1[3] - p0[3]) / cfg.opening_speed, abs(p1[2] - p0[2]) / cfg.rotation_speed
    )
    n = math.ceil(duration / cfg.dt - 1e-9)
    if n == 0:
        return np.zeros((0, 4))
    t = np.arange(1, n + 1, dtype=np.float64)[:, None] / n
    return p0 + t * (p1 - p0)


def pack_tool_frames(cfg: CellConfig, start: ToolPose, poses: np.ndarray) -> np.ndarray:
    """Packed tool frames (n + 1, 12) float32 for the Warp kernels: for every substep the two finger boxes and
    their velocities; the extra last frame is the final pose at rest (used while settling)."""
    all_poses = np.concatenate([start.as_array()[None], poses], axis=0)
    boxes = finger_boxes(cfg, all_poses)  # (n + 1, 2, 4)
    vel = np.zeros((*boxes.shape[:-1], 2))
    if len(poses):
        vel[1:] = (boxes[1:, :, :2] - boxes[:-1, :, :2]) / cfg.dt
    frames = np.concatenate([boxes, vel], axis=-1)[1:]  # frames of the substeps themselves
    rest = np.concatenate([boxes[-1], np.zeros((N_FINGERS, 2))], axis=-1)[None]
    return np.concatenate([frames, rest], axis=0).reshape(-1, TOOL_FLOATS).astype(np.float32)
