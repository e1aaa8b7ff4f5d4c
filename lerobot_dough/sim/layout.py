"""Dough start layouts in normalised image coordinates, and their sampling into MPM particles.

A layout is a set of pieces; each piece is a simple polygon in normalised image coordinates (x right, y down,
both in [0, 1], the same in the display and the policy image). Pieces must lie on or above the table row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lerobot_dough.constants import TABLE_ROW_FRACTION


def _validate_polygon(points: np.ndarray) -> None:
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 3:
        raise ValueError(f"a dough polygon needs >= 3 (x, y) vertices, got an array of shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("a dough polygon has NaN or infinite vertex coordinates")
    if points.min() < 0.0 or points.max() > 1.0:
        raise ValueError("dough polygon vertices must be normalised image coordinates in [0, 1]")
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    if area < 1e-5:
        raise ValueError(f"a dough polygon is degenerate (area {area:.2e} of the image)")


@dataclass(frozen=True)
class DoughPiece:
    """One piece of dough: a simple polygon, vertices in normalised image coordinates (x right, y down)."""

    polygon: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        _validate_polygon(np.asarray(self.polygon, dtype=np.float64))

    @classmethod
    def rectangle(
        cls, center_x: float, width: float, height: float, bottom: float = TABLE_ROW_FRACTION
    ) -> DoughPiece:
        """A block of ``width`` x ``height`` (fractions of the image width / height) whose bottom edge is at
        image row ``bottom`` (default: on the table), centred at ``center_x``."""
        for name, value in (("center_x", center_x), ("width", width), ("height", height), ("bottom", bottom)):
            if not math.isfinite(value):
                raise ValueError(f"DoughPiece.rectangle: {name} is not finite ({value})")
        if width <= 0 or height <= 0:
            raise ValueError(f"DoughPiece.rectangle: width and height must be > 0, got {width}, {height}")
        x0, x1 = center_x - width / 2, center_x + width / 2
        y0, y1 = bottom - height, bottom
        return cls(((x0, y1), (x1, y1), (x1, y0), (x0, y0)))

    @classmethod
    def from_points(cls, points: Sequence[Sequence[float]] | np.ndarray) -> DoughPiece:
        """A piece from any (N, 2) sequence of normalised (x, y) vertices."""
        arr = np.asarray(points, dtype=np.float64)
        _validate_polygon(arr)
        return cls(tuple((float(px), float(py)) for px, py in arr))

    @property
    def points(self) -> np.ndarray:
        """Vertices as a float64 (N, 2) array."""
        return np.asarray(self.polygon, dtype=np.float64)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Even-odd point-in-polygon test, vectorised over points (normalised image coordinates)."""
        pts = self.points
        inside = np.zeros(np.shape(x), dtype=bool)
        xj, yj = pts[-1]
        for xi, yi in pts:
            crosses = (yi > y) != (yj > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = (xj - xi) * (y - yi) / (yj - yi) + xi
            inside ^= crosses & (x < x_cross)
            xj, yj = xi, yi
        return inside


@dataclass(frozen=True)
class DoughLayout:
    """The dough pieces of a start state."""

    pieces: tuple[DoughPiece, ...]

    def __post_init__(self) -> None:
        if not self.pieces:
            raise ValueError("a DoughLayout needs at least one piece")
        for piece in self.pieces:
            if not isinstance(piece, DoughPiece):
                raise ValueError(f"DoughLayout pieces must be DoughPiece, got {type(piece).__name__}")

    @classmethod
    def default(cls) -> DoughLayout:
        """One block of about 8 x 3.4 cm in the middle of the table (at the default field of view)."""
        return cls((DoughPiece.rectangle(0.5, 0.27, 0.15),))

    @classmethod
    def rectangle(cls, center_x: float, width: float, height: float) -> DoughLayout:
        """One rectangular block on the table (sizes as fractions of image width / height)."""
        return cls((DoughPiece.rectangle(center_x, width, height),))

    @classmethod
    def of(cls, *pieces: DoughPiece) -> DoughLayout:
        return cls(tuple(pieces))

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = np.zeros(np.shape(x), dtype=bool)
        for piece in self.pieces:
            inside |= piece.contains(x, y)
        return inside

    def sample_particles(
        self, fov_width: float, fov_height: float, table_row: float, spacing: float, rng: np.random.Generator
    ) -> np.ndarray:
        """Particle positions (M, 2) in metres (world y right, z up from the table) filling the pieces on a
        jittered lattice of ``spacing``; parts below the table surface are cut off."""
        h_above = table_row * fov_height
        ys = np.arange(spacing / 2, fov_width, spacing)
        zs = np.arange(spacing / 2, h_above, spacing)
        gy, gz = np.meshgrid(ys, zs, indexing="xy")
        gy = gy.ravel()
        gz = gz.ravel()
        jitter = rng.uniform(-0.25, 0.25, size=(gy.size, 2)) * spacing
        py = np.clip(gy + jitter[:, 0], 0.0, fov_width)
        pz = np.clip(gz + jitter[:, 1], 0.0, h_above)
        # test the lattice points (not the jittered ones) so that the sampled area does not depend on jitter
        inside = self.contains(gy / fov_width, table_row - gz / fov_height)
        pts = np.stack([py[inside], pz[inside]], axis=1)
        if len(pts) == 0:
            raise ValueError("the dough layout contains no material above the table at this grid resolution")
        return pts
