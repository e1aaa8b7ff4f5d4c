"""Configuration of the real cell: UR5 (ur-rtde) + Robotiq 3-Finger (Modbus TCP) + side-view camera.

``--robot.type=ur5_robotiq``. Lengths in metres, angles in radians unless the name says ``_deg``; normalised
image coordinates in [0, 1] (x right, y down) of the 4:3 crop the display/policy images show.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.cameras import CameraConfig
from lerobot.cameras.opencv import OpenCVCameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_dough.constants import CAMERA_NATIVE_HW
from lerobot_dough.robots.features import CAMERA_KEY
from lerobot_dough.robots.ur5_robotiq.limits import TOOL_ACCELERATION_MAX, TOOL_SPEED_MAX
from lerobot_dough.robots.ur5_robotiq.robotiq_modbus import READ_ADDRESS_LEGACY, WRITE_ADDRESS_LEGACY

#: Tag on the middle fingertip facing the camera, in the TCP frame of the default 'tool down' orientation
#: (tag x = tool y, tag y = -tool z, tag normal = -tool x). Measure it on your fixture.
DEFAULT_TAG_ROTVEC: tuple[float, float, float] = (
    -1.2091995761561456,
    -1.2091995761561456,
    1.2091995761561456,
)


def _default_cameras() -> dict[str, CameraConfig]:
    h, w = CAMERA_NATIVE_HW
    return {CAMERA_KEY: OpenCVCameraConfig(index_or_path=0, fps=30, width=w, height=h)}


@RobotConfig.register_subclass("ur5_robotiq")
@dataclass(kw_only=True)
class UR5RobotiqConfig(RobotConfig):
    """The real cell's settings, grouped as: arm (ur-rtde), gripper (Robotiq 3-Finger, Modbus TCP), camera,
    working plane and tool orientation, workspace limits, timeouts, AprilTag calibration.

    draccus turns the comment above each field into its ``--help`` text, so the groups are named in the
    comments rather than in section headings (which would become the next field's help).
    """

    # Name of this robot; its calibration file is HF_LEROBOT_CALIBRATION/robots/ur5_robotiq/<id>.json.
    id: str | None = "default"
    # Directory of the calibration file; None = HF_LEROBOT_CALIBRATION/robots/ur5_robotiq.
    calibration_dir: Path | None = None

    # Arm: IP address of the UR5 controller (ur-rtde).
    robot_ip: str = "192.168.1.10"
    # Arm: RTDE frequency in Hz; -1 = the controller's default (500 Hz e-series, 125 Hz CB3).
    rtde_frequency: float = -1.0
    # Arm: tool speed of every moveL (m/s), at most max_speed_m_s.
    speed_m_s: float = 0.10
    # Arm: tool acceleration of every moveL (m/s^2), at most max_acceleration_m_s2.
    acceleration_m_s2: float = 0.50
    # Arm: hard cap that speed_m_s is checked against (m/s).
    max_speed_m_s: float = 0.25
    # Arm: hard cap that acceleration_m_s2 is checked against (m/s^2).
    max_acceleration_m_s2: float = 1.2
    # Arm: deceleration of stopL (software emergency stop, Ctrl-C, timeouts), m/s^2.
    stop_deceleration_m_s2: float = 2.0

    # Gripper: IP address of the Robotiq 3-Finger's Modbus TCP interface.
    gripper_host: str = "192.168.1.11"
    # Gripper: Modbus TCP port.
    gripper_port: int = 502
    # Gripper: Modbus unit id. Unit id and register bases differ between manual editions: 0x03E8 / 0x07D0
    # (any unit) or 0 / 0 with unit 9.
    gripper_unit_id: int = 0
    # Gripper: base address of the command (output) registers (see gripper_unit_id).
    gripper_write_address: int = WRITE_ADDRESS_LEGACY
    # Gripper: base address of the status registers (see gripper_unit_id).
    gripper_read_address: int = READ_ADDRESS_LEGACY
    # Gripper: status via FC04 "input" registers or FC03 "holding" registers: input | holding.
    gripper_status_function: str = "input"
    # Gripper: finger speed of every move (0 slowest .. 255 fastest).
    gripper_speed: int = 128
    # Gripper: finger force of every move (0 .. 255).
    gripper_force: int = 64
    # Gripper: finger position (0 open .. 255 closed) for d = 1 (open).
    gripper_open_position: int = 0
    # Gripper: finger position for d = 0 (closed: the fingertips just meet).
    gripper_closed_position: int = 230

    # Camera: LeRobot camera configs by key (--robot.cameras='{...}'); default: one OpenCV camera, index 0.
    cameras: dict[str, CameraConfig] = field(default_factory=_default_cameras)
    # Camera whose image is the observation and whose intrinsics/calibration map clicks to poses.
    camera_key: str = CAMERA_KEY
    # Camera: region of the native image shown as the 4:3 display image: [x0, y0, width, height] in pixels;
    # empty = the largest centred 4:3 crop (960x720 of 1280x720, as in the thesis).
    crop: list[int] = field(default_factory=list)
    # Camera: pinhole focal length fx of the native image in pixels (factory data or chessboard calibration).
    camera_fx: float = 910.0
    # Camera: pinhole focal length fy in pixels.
    camera_fy: float = 910.0
    # Camera: principal point x in pixels.
    camera_cx: float = 639.5
    # Camera: principal point y in pixels.
    camera_cy: float = 359.5
    # Camera: OpenCV distortion coefficients [k1, k2, p1, p2, k3].
    camera_dist: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0, 0.0])

    # Working plane: the end-effector moves on the base's y/z plane at this base x (the working depth).
    plane_x_m: float = 0.45
    # TCP orientation (UR rotation vector) for gamma = 0, tool pointing down; gamma turns about the tool's z.
    tool_down_rotvec: list[float] = field(default_factory=lambda: [math.pi, 0.0, 0.0])

    # Workspace limit [low, high] in normalised image x (commands outside are clamped, reported, never sent
    # unclamped).
    workspace_x: list[float] = field(default_factory=lambda: [0.02, 0.98])
    # Workspace limit [low, high] in normalised image y.
    workspace_y: list[float] = field(default_factory=lambda: [0.02, 0.98])
    # Workspace limit [low, high] in base y (m).
    workspace_y_m: list[float] = field(default_factory=lambda: [-0.20, 0.20])
    # Workspace limit [low, high] in base z above the table (m).
    workspace_z_m: list[float] = field(default_factory=lambda: [0.05, 0.45])

    # Timeout of connecting to the arm (s).
    connect_timeout_s: float = 10.0
    # Timeout of every other ur-rtde call (s); a call that hangs marks the controller unusable.
    call_timeout_s: float = 2.0
    # Extra time allowed on top of distance / speed before a move counts as hung.
    motion_timeout_margin_s: float = 5.0
    # Timeout of one Modbus request to the gripper (s).
    gripper_timeout_s: float = 1.0
    # Longest wait for the fingers to stop after a move (s).
    gripper_motion_timeout_s: float = 5.0
    # Longest wait for the gripper's activation (s).
    gripper_activation_timeout_s: float = 15.0
    # Longest wait for a camera frame (ms).
    camera_timeout_ms: float = 1000.0

    # AprilTag calibration: id of the tag (family 36h11) on the middle fingertip.
    tag_id: int = 0
    # Edge length of the tag's black square.
    tag_size_m: float = 0.04
    # Tag centre in the TCP frame (T_ee_tag), known from the fixture (m).
    tag_offset_m: list[float] = field(default_factory=lambda: [-0.03, 0.0, -0.05])
    # Tag orientation (rotation vector) in the TCP frame, known from the fixture.
    tag_rotvec: list[float] = field(default_factory=lambda: list(DEFAULT_TAG_ROTVEC))
    # Calibration views: a grid over the metric workspace (columns x rows), each with calibration_turns_deg.
    calibration_grid: list[int] = field(default_factory=lambda: [3, 2])
    # Turns about the tool axis at every grid view (small, so the tag stays visible).
    calibration_turns_deg: list[float] = field(default_factory=lambda: [-15.0, 15.0])
    # Fraction of the workspace kept free at each border of the calibration grid.
    calibration_margin: float = 0.2
    # Fewest usable tag views a calibration accepts.
    min_calibration_views: int = 4
    # Refine the averaged pose with one joint PnP over all tag corners of all views (see calibration.py).
    calibration_refine: bool = True
    # Refuse a calibration whose per-view camera positions scatter more than this (RMS, mm).
    max_calibration_residual_mm: float = 15.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.camera_key not in self.cameras:
            raise ValueError(
                f"camera_key {self.camera_key!r} is not among the cameras {sorted(self.cameras)}"
            )
        if not 0 < self.speed_m_s <= min(self.max_speed_m_s, TOOL_SPEED_MAX):
            raise ValueError(f"speed_m_s={self.speed_m_s} must be in (0, max_speed_m_s={self.max_speed_m_s}]")
        if not 0 < self.acceleration_m_s2 <= min(self.max_acceleration_m_s2, TOOL_ACCELERATION_MAX):
            raise ValueError(
                f"acceleration_m_s2={self.acceleration_m_s2} must be in (0, max_acceleration_m_s2="
                f"{self.max_acceleration_m_s2}]"
            )
        if not 0 < self.stop_deceleration_m_s2 <= TOOL_ACCELERATION_MAX:
            raise ValueError(
                f"stop_deceleration_m_s2={self.stop_deceleration_m_s2} must be in (0, {TOOL_ACCELERATION_MAX}]"
            )
        for name in ("workspace_x", "workspace_y", "workspace_y_m", "workspace_z_m"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
                raise ValueError(f"{name} must be [low, high] with low < high, got {lo_hi}")
        for name in ("workspace_x", "workspace_y"):
            lo, hi = getattr(self, name)
            if not (lo >= 0.0 and hi <= 1.0):
                raise ValueError(f"{name} must lie within [0, 1], got {getattr(self, name)}")
        if not 0 <= self.gripper_open_position < self.gripper_closed_position <= 255:
            raise ValueError("need 0 <= gripper_open_position < gripper_closed_position <= 255")
        for name in ("tool_down_rotvec", "tag_offset_m", "tag_rotvec"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name} must have 3 values, got {getattr(self, name)}")
        if self.crop and len(self.crop) != 4:
            raise ValueError(f"crop must be [x0, y0, width, height] or empty, got {self.crop}")
        for name in ("connect_timeout_s", "call_timeout_s", "gripper_timeout_s", "gripper_motion_timeout_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
