"""AprilTag camera-to-base calibration (thesis 4.1.1, Fig. 4.3) and the ``lerobot-dough calibrate`` command.

An AprilTag (36h11) is fixed to the end-effector with a known transform ``T_ee_tag``. At several arm poses the tag
is detected (OpenCV ArUco with AprilTag corner refinement) and its pose in the camera frame ``T_cam_tag`` is solved
with ``SOLVEPNP_IPPE_SQUARE``. Each view gives one estimate

    T_base_cam = T_base_ee * T_ee_tag * inverse(T_cam_tag)

(the thesis's "BC = BA - CA"); the estimates are averaged (mean translation, quaternion-average rotation), the
average is refined by one joint PnP over the corners of all views (their base-frame positions are known), and the
per-view spread and the reprojection error are reported as the residual. ``cv2.calibrateHandEye`` is not used: with a tool that
only turns about its own (vertical) axis the hand-eye problem is degenerate, while ``T_ee_tag`` is known by
construction anyway.

The result is stored like LeRobot's calibrations, in ``HF_LEROBOT_CALIBRATION/robots/<robot>/<id>.json``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from lerobot.robots.config import RobotConfig

from lerobot_dough.robots.errors import CalibrationError
from lerobot_dough.robots.geometry import (
    CameraIntrinsics,
    invert_transform,
    make_transform,
    matrix_to_rotvec,
    rotation_angle_deg,
)

logger = logging.getLogger(__name__)

#: The AprilTag family used on the fingertip (thesis Fig. 4.2c).
TAG_DICTIONARY: int = cv2.aruco.DICT_APRILTAG_36h11
#: Calibration file format version.
CALIBRATION_VERSION: int = 1


# --- Detection and single-view pose --------------------------------------------------------------------------------
def tag_object_points(tag_size: float) -> np.ndarray:
    """Tag corners in the tag frame in the order IPPE_SQUARE requires: (-h, h), (h, h), (h, -h), (-h, -h).

    ArUco returns corners clockwise from the top-left in the image, which matches this order for the tag frame
    x right, y up; the wrong order flips the solved pose by 180 degrees.
    """
    h = tag_size / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]], dtype=np.float64)


class TagDetector:
    """Finds one AprilTag 36h11 (by id) with sub-pixel AprilTag corner refinement."""

    def __init__(self, tag_id: int, dictionary: int = TAG_DICTIONARY) -> None:
        self.tag_id = int(tag_id)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
        self._detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)

    def detect(self, image: np.ndarray) -> np.ndarray | None:
        """The tag's four corners (4, 2) in pixels, or None if that tag id is not visible."""
        img = np.asarray(image)
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return None
        for c, i in zip(corners, ids.reshape(-1), strict=True):
            if int(i) == self.tag_id:
                return c.reshape(4, 2).astype(np.float64)
        return None


def estimate_tag_pose(corners: np.ndarray, intrinsics: CameraIntrinsics, tag_size: float) -> np.ndarray:
    """``T_cam_tag`` from the four detected corners (IPPE_SQUARE)."""
    ok, rvec, tvec = cv2.solvePnP(
        tag_object_points(tag_size),
        np.asarray(corners, dtype=np.float64).reshape(4, 1, 2),
        intrinsics.matrix,
        intrinsics.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    if not ok:
        raise CalibrationError("solvePnP failed for the detected tag corners")
    R, _ = cv2.Rodrigues(rvec)
    return make_transform(R, tvec.reshape(3))


# --- Averaging --------------------------------------------------------------------------------------------------
def _matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, numerically stable)."""
    m = R
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def average_rotations(rotations: Sequence[np.ndarray]) -> np.ndarray:
    """The rotation average of Markley et al.: the principal eigenvector of sum(q q^T) (sign-invariant)."""
    if not rotations:
        raise CalibrationError("cannot average zero rotations")
    M = np.zeros((4, 4))
    for R in rotations:
        q = _matrix_to_quaternion(np.asarray(R, dtype=np.float64))
        M += np.outer(q, q)
    _, vecs = np.linalg.eigh(M)
    return _quaternion_to_matrix(vecs[:, -1])


# --- Solving T_base_cam -----------------------------------------------------------------------------------------
@dataclass
class CalibrationView:
    """One calibration view: the arm's actual TCP pose and the tag seen by the camera."""

    T_base_ee: np.ndarray
    corners: np.ndarray  # (4, 2) detected tag corners, native pixels
    T_cam_tag: np.ndarray


@dataclass
class CameraCalibration:
    """The stored result: camera pose in the base frame, the intrinsics used, and the residuals."""

    T_base_cam: list[list[float]]
    intrinsics: dict
    num_views: int
    residual_position_mm: float  # RMS distance of the per-view camera positions from the result
    residual_rotation_deg: float  # RMS angle of the per-view camera rotations from the result
    reprojection_rms_px: float  # RMS corner reprojection error through the averaged pose
    tag_id: int
    tag_size_m: float
    T_ee_tag: list[list[float]]
    created_unix: float = field(default_factory=time.time)
    version: int = CALIBRATION_VERSION

    @property
    def T_base_cam_array(self) -> np.ndarray:
        return np.asarray(self.T_base_cam, dtype=np.float64)

    @property
    def camera_intrinsics(self) -> CameraIntrinsics:
        d = dict(self.intrinsics)
        d["dist"] = tuple(d.get("dist", ()))
        return CameraIntrinsics(**d)

    def save(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=2))
        tmp.replace(path)  # atomic: a crash never leaves a half-written calibration

    @classmethod
    def load(cls, path: Path) -> CameraCalibration:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise
        except (OSError, json.JSONDecodeError) as exc:
            raise CalibrationError(f"calibration file {path} is not readable JSON: {exc}") from exc
        if not isinstance(data, dict) or "T_base_cam" not in data:
            raise CalibrationError(
                f"calibration file {path} has no 'T_base_cam' entry; run `lerobot-dough calibrate` to create it"
            )
        if data.get("version") != CALIBRATION_VERSION:
            raise CalibrationError(f"calibration file {path} has version {data.get('version')}, expected 1")
        try:
            calib = cls(**data)
            T = calib.T_base_cam_array
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"calibration file {path} is malformed: {exc}") from exc
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CalibrationError(f"calibration file {path}: T_base_cam must be a finite 4x4 matrix")
        if abs(np.linalg.det(T[:3, :3]) - 1.0) > 1e-3:
            raise CalibrationError(f"calibration file {path}: T_base_cam's rotation is not orthonormal")
        return calib


def solve_base_camera(
    views: Sequence[CalibrationView],
    T_ee_tag: np.ndarray,
    intrinsics: CameraIntrinsics,
    tag_size: float,
    tag_id: int,
    min_views: int = 3,
    refine: bool = True,
) -> CameraCalibration:
    """Compose and average ``T_base_cam`` over the views, optionally refine it, and compute the residuals.

    Averaging the per-view compositions is the thesis's method; each view's tag rotation error is multiplied by
    the camera distance, so a single tag seen almost face-on gives millimetres of camera position error. With
    ``refine`` the average only initialises one joint PnP over all views: every detected corner has a known
    base-frame position (T_base_ee * T_ee_tag * corner), so ``solvePnP`` over the 4N points spread over the
    workspace gives T_cam_base directly (minimum total reprojection error).
    """
    if len(views) < min_views:
        raise CalibrationError(f"only {len(views)} usable tag view(s); need at least {min_views}")
    T_ee_tag = np.asarray(T_ee_tag, dtype=np.float64)
    estimates = [v.T_base_ee @ T_ee_tag @ invert_transform(v.T_cam_tag) for v in views]
    t_mean = np.mean([T[:3, 3] for T in estimates], axis=0)
    R_mean = average_rotations([T[:3, :3] for T in estimates])
    T_mean = make_transform(R_mean, t_mean)
    obj = tag_object_points(tag_size)
    if refine:
        pts_base = np.concatenate([(v.T_base_ee @ T_ee_tag @ np.c_[obj, np.ones(4)].T)[:3].T for v in views])
        pts_img = np.concatenate([v.corners for v in views])
        T_init = invert_transform(T_mean)
        ok, rvec, tvec = cv2.solvePnP(
            pts_base.reshape(-1, 1, 3),
            pts_img.reshape(-1, 1, 2),
            intrinsics.matrix,
            intrinsics.dist_coeffs,
            rvec=matrix_to_rotvec(T_init[:3, :3]).reshape(3, 1).copy(),
            tvec=T_init[:3, 3].reshape(3, 1).copy(),
            useExtrinsicGuess=True,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not ok:
            raise CalibrationError("the joint PnP refinement failed")
        R_cam_base, _ = cv2.Rodrigues(rvec)
        T_mean = invert_transform(make_transform(R_cam_base, tvec.reshape(3)))
        t_mean, R_mean = T_mean[:3, 3], T_mean[:3, :3]

    pos_err = [float(np.linalg.norm(T[:3, 3] - t_mean)) * 1000.0 for T in estimates]
    rot_err = [rotation_angle_deg(T[:3, :3], R_mean) for T in estimates]
    T_cam_base = invert_transform(T_mean)
    sq_errors = []
    for v in views:
        T_cam_tag_pred = T_cam_base @ v.T_base_ee @ T_ee_tag
        uv, _ = cv2.projectPoints(
            obj.reshape(-1, 1, 3),
            matrix_to_rotvec(T_cam_tag_pred[:3, :3]),
            T_cam_tag_pred[:3, 3],
            intrinsics.matrix,
            intrinsics.dist_coeffs,
        )
        sq_errors.extend(np.sum((uv.reshape(4, 2) - v.corners) ** 2, axis=1).tolist())
    intr = asdict(intrinsics)
    intr["dist"] = list(intrinsics.dist)
    return CameraCalibration(
        T_base_cam=T_mean.tolist(),
        intrinsics=intr,
        num_views=len(views),
        residual_position_mm=float(np.sqrt(np.mean(np.square(pos_err)))),
        residual_rotation_deg=float(np.sqrt(np.mean(np.square(rot_err)))),
        reprojection_rms_px=float(np.sqrt(np.mean(sq_errors))),
        tag_id=int(tag_id),
        tag_size_m=float(tag_size),
        T_ee_tag=T_ee_tag.tolist(),
    )


def collect_views(
    poses: Sequence[list[float]],
    move_to: Callable[[list[float]], None],
    read_tcp: Callable[[], np.ndarray],
    capture: Callable[[], np.ndarray],
    detector: TagDetector,
    intrinsics: CameraIntrinsics,
    tag_size: float,
) -> list[CalibrationView]:
    """Move to each pose, capture a native camera image, detect the tag and pair it with the *actual* TCP pose.

    Views where the tag is not found are skipped with a warning (e.g. the tag turned away from the camera).
    """
    views: list[CalibrationView] = []
    for i, pose in enumerate(poses):
        move_to(pose)
        image = capture()
        corners = detector.detect(image)
        if corners is None:
            logger.warning(
                "calibration view %d/%d: tag %d not visible, skipped", i + 1, len(poses), detector.tag_id
            )
            continue
        views.append(CalibrationView(read_tcp(), corners, estimate_tag_pose(corners, intrinsics, tag_size)))
        logger.info("calibration view %d/%d: tag found", i + 1, len(poses))
    return views


# --- Synthetic views (self-tests, dry runs) ------------------------------------------------------------------------
def render_tag_image(
    T_cam_tag: np.ndarray,
    intrinsics: CameraIntrinsics,
    tag_size: float,
    tag_id: int,
    background: int = 150,
    supersample: int = 2,
) -> np.ndarray:
    """Render the tag (with a white quiet zone) seen from ``T_cam_tag`` through ideal pinhole intrinsics.

    ``generateImageMarker`` draws the 8x8-cell 36h11 tag; a homography from its corners to their projections
    warps it into the camera image. Rendered ``supersample`` times larger and area-averaged down, like a sensor.
    Returns an RGB uint8 image of the native size.
    """
    cells, cell_px, margin_cells = 8, 40, 2
    marker = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(TAG_DICTIONARY), tag_id, cells * cell_px
    )
    marker = cv2.copyMakeBorder(marker, *([margin_cells * cell_px] * 4), cv2.BORDER_CONSTANT, value=255)
    side_px = marker.shape[0]
    half = tag_size / 2.0 * side_px / (cells * cell_px)
    corners3d = np.array(
        [[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]], dtype=np.float64
    )
    s = int(supersample)
    K = intrinsics.matrix.copy()
    K[:2, :2] *= s
    K[:2, 2] = K[:2, 2] * s + (s - 1) / 2.0  # pixel centres: u_hi = s*u + (s-1)/2
    uv, _ = cv2.projectPoints(
        corners3d.reshape(-1, 1, 3), matrix_to_rotvec(T_cam_tag[:3, :3]), T_cam_tag[:3, 3], K, None
    )
    # Marker pixel (i, j) has its centre at (i, j); its outer corners sit at -0.5 and side_px - 0.5.
    src = np.array(
        [[-0.5, -0.5], [side_px - 0.5, -0.5], [side_px - 0.5, side_px - 0.5], [-0.5, side_px - 0.5]]
    )
    H = cv2.getPerspectiveTransform(src.astype(np.float32), uv.reshape(4, 2).astype(np.float32))
    size = (intrinsics.width * s, intrinsics.height * s)
    canvas = np.full((size[1], size[0]), background, dtype=np.uint8)
    mask = cv2.warpPerspective(np.full_like(marker, 255), H, size, flags=cv2.INTER_LINEAR)
    warped = cv2.warpPerspective(marker, H, size, flags=cv2.INTER_LINEAR)
    alpha = mask.astype(np.float32) / 255.0
    out = (alpha * warped + (1.0 - alpha) * canvas).astype(np.uint8)
    if s > 1:
        out = cv2.resize(out, (intrinsics.width, intrinsics.height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(out, cv2.COLOR_GRAY2RGB)


# --- CLI --------------------------------------------------------------------------------------------------------
@dataclass
class CalibrateConfig:
    """``lerobot-dough calibrate --robot.type=ur5_robotiq --robot.robot_ip=... [--robot.id=...]``."""

    # Which robot to calibrate (a registered LeRobot robot config; the simulated cell needs no calibration).
    robot: RobotConfig


def run_calibration(cfg: CalibrateConfig) -> CameraCalibration | None:
    """Connect without auto-calibration, run the robot's calibration procedure, disconnect. Returns the result."""
    from lerobot.robots.utils import make_robot_from_config

    robot = make_robot_from_config(cfg.robot)
    robot.connect(calibrate=False)
    try:
        robot.calibrate()
        result = getattr(robot, "camera_calibration", None)
        if result is None:
            print(f"{robot.name}: nothing to calibrate (the simulated cell's camera is exact).")
        else:
            print(
                f"calibration saved to {robot.calibration_fpath}: {result.num_views} views, residual "
                f"{result.residual_position_mm:.2f} mm / {result.residual_rotation_deg:.3f} deg, "
                f"reprojection {result.reprojection_rms_px:.3f} px"
            )
        return result  # type: ignore[no-any-return]
    finally:
        robot.disconnect()
