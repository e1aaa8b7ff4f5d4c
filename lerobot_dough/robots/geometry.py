"""Rigid transforms and the pixel -> end-effector mapping of thesis 4.1.1.

Frames: ``base`` (the UR5 base link), ``cam`` (OpenCV camera frame: x right, y down, z along the optical axis),
``ee`` (the tool centre point, TCP), ``tag`` (OpenCV ArUco frame: x right, y up, z out of the tag's face).
``T_a_b`` is the 4x4 homogeneous transform that maps points from frame b into frame a.

The end-effector moves on the base's y/z working plane at a fixed depth ``x = plane_x``: a normalised image point
``(x, y)`` is back-projected through the intrinsics to a ray, the ray is moved into the base frame and intersected
with that plane. The inverse projects a base-frame point into the (cropped) image with ``cv2.projectPoints``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from lerobot_dough.constants import GAMMA_TO_DEGREES


# --- Rigid transforms -------------------------------------------------------------------------------------------
def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """A 4x4 homogeneous transform from a 3x3 rotation matrix and a translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    T[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """The inverse of a rigid 4x4 transform (transpose rotation, rotate-and-negate translation)."""
    R = T[:3, :3]
    return make_transform(R.T, -R.T @ T[:3, 3])


def rotvec_to_matrix(rotvec: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Rotation vector (axis * angle, radians; UR and OpenCV convention) -> 3x3 matrix."""
    R, _ = cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64).reshape(3, 1))
    return R


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix -> rotation vector (radians)."""
    rv, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64).reshape(3, 3))
    return rv.reshape(3)


def rot_z(degrees: float) -> np.ndarray:
    """Rotation about z by ``degrees``."""
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose_to_transform(pose: list[float] | np.ndarray) -> np.ndarray:
    """A UR pose ``[x, y, z, rx, ry, rz]`` (metres, rotation vector) -> 4x4 transform T_base_ee."""
    p = np.asarray(pose, dtype=np.float64).reshape(6)
    return make_transform(rotvec_to_matrix(p[3:]), p[:3])


def transform_to_pose(T: np.ndarray) -> list[float]:
    """A 4x4 transform -> UR pose ``[x, y, z, rx, ry, rz]``."""
    return [*map(float, T[:3, 3]), *map(float, matrix_to_rotvec(T[:3, :3]))]


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """The angle in degrees of the rotation that takes R_a to R_b."""
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return math.degrees(math.acos(float(np.clip(cos, -1.0, 1.0))))


def tool_rotation(tool_down: np.ndarray, gamma: int) -> np.ndarray:
    """Tool orientation for gamma: the 'tool pointing down' rotation, then a turn about the tool's own z axis."""
    return tool_down @ rot_z(GAMMA_TO_DEGREES[int(gamma)])


def nearest_gamma(R_tool: np.ndarray, tool_down: np.ndarray) -> tuple[int, float]:
    """The gamma whose tool orientation is nearest to ``R_tool``, and the angle (degrees) between the two."""
    best = min(GAMMA_TO_DEGREES, key=lambda g: rotation_angle_deg(tool_rotation(tool_down, g), R_tool))
    return best, rotation_angle_deg(tool_rotation(tool_down, best), R_tool)


# --- Camera model -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the native camera image plus OpenCV distortion coefficients."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=np.float64)


@dataclass(frozen=True)
class ImageCrop:
    """The region of the native camera image that the (4:3) display/policy images show, in native pixels."""

    x0: int
    y0: int
    width: int
    height: int

    @classmethod
    def centered(cls, native_w: int, native_h: int, aspect_w: int = 4, aspect_h: int = 3) -> ImageCrop:
        """The largest centred crop with the given aspect ratio (the thesis crops 960x720 out of 1280x720)."""
        w = min(native_w, native_h * aspect_w // aspect_h)
        h = min(native_h, w * aspect_h // aspect_w)
        return cls((native_w - w) // 2, (native_h - h) // 2, w, h)

    def apply(self, image: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        if self.x0 < 0 or self.y0 < 0 or self.x0 + self.width > w or self.y0 + self.height > h:
            raise ValueError(f"crop {self} does not fit into a {w}x{h} camera image")
        return image[self.y0 : self.y0 + self.height, self.x0 : self.x0 + self.width]


def normalized_to_pixel(xy: np.ndarray, crop: ImageCrop) -> np.ndarray:
    """Normalised image coordinates (x right, y down, in [0, 1]) -> native pixel coordinates (u, v)."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([crop.x0 + xy[..., 0] * crop.width, crop.y0 + xy[..., 1] * crop.height], axis=-1)


def pixel_to_normalized(uv: np.ndarray, crop: ImageCrop) -> np.ndarray:
    """Native pixel coordinates -> normalised coordinates of the cropped image."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([(uv[..., 0] - crop.x0) / crop.width, (uv[..., 1] - crop.y0) / crop.height], axis=-1)


class PlaneMapper:
    """Maps normalised image points to base-frame points on the working plane ``x = plane_x`` and back."""

    def __init__(self, T_base_cam: np.ndarray, intrinsics: CameraIntrinsics, crop: ImageCrop, plane_x: float):
        self.T_base_cam = np.asarray(T_base_cam, dtype=np.float64)
        self.T_cam_base = invert_transform(self.T_base_cam)
        self.intrinsics = intrinsics
        self.crop = crop
        self.plane_x = float(plane_x)
        cam_x = self.T_base_cam[0, 3]
        if abs(cam_x - self.plane_x) < 1e-6:
            raise ValueError("the camera centre lies on the working plane; the mapping is degenerate")

    def image_to_base(self, xy: np.ndarray) -> np.ndarray:
        """Normalised (x, y) -> base-frame point(s) (..., 3) on the working plane.

        Raises ``ValueError`` if a ray is parallel to the plane or meets it behind the camera.
        """
        xy = np.asarray(xy, dtype=np.float64)
        uv = normalized_to_pixel(xy, self.crop).reshape(-1, 1, 2)
        # undistortPoints gives ideal normalised camera coordinates (x/z, y/z): the ray direction is (x, y, 1).
        und = cv2.undistortPoints(uv, self.intrinsics.matrix, self.intrinsics.dist_coeffs).reshape(-1, 2)
        rays_cam = np.concatenate([und, np.ones((und.shape[0], 1))], axis=1)
        rays_base = rays_cam @ self.T_base_cam[:3, :3].T
        origin = self.T_base_cam[:3, 3]
        denom = rays_base[:, 0]
        if np.any(np.abs(denom) < 1e-9):
            raise ValueError("a viewing ray is parallel to the working plane; check the calibration")
        t = (self.plane_x - origin[0]) / denom
        if np.any(t <= 0):
            raise ValueError("the working plane lies behind the camera for this pixel; check the calibration")
        points = origin[None, :] + t[:, None] * rays_base
        return points.reshape(*xy.shape[:-1], 3)

    def base_to_image(self, points: np.ndarray) -> np.ndarray:
        """Base-frame point(s) (..., 3) -> normalised image coordinates (..., 2), with lens distortion."""
        pts = np.asarray(points, dtype=np.float64)
        rvec = matrix_to_rotvec(self.T_cam_base[:3, :3])
        uv, _ = cv2.projectPoints(
            pts.reshape(-1, 1, 3),
            rvec,
            self.T_cam_base[:3, 3],
            self.intrinsics.matrix,
            self.intrinsics.dist_coeffs,
        )
        return pixel_to_normalized(uv.reshape(-1, 2), self.crop).reshape(*pts.shape[:-1], 2)
