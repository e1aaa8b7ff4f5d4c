"""Pixel <-> working-plane mapping and the AprilTag calibration on synthetic renders from known poses."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
from robot_cell import INTRINSICS, T_BASE_CAM_TRUE

from lerobot_dough.robots.calibration import (
    CalibrationView,
    CameraCalibration,
    TagDetector,
    average_rotations,
    estimate_tag_pose,
    render_tag_image,
    solve_base_camera,
)
from lerobot_dough.robots.errors import CalibrationError
from lerobot_dough.robots.geometry import (
    CameraIntrinsics,
    ImageCrop,
    PlaneMapper,
    invert_transform,
    make_transform,
    nearest_gamma,
    rot_z,
    rotation_angle_deg,
    rotvec_to_matrix,
    tool_rotation,
)

TOOL_DOWN = rotvec_to_matrix([math.pi, 0.0, 0.0])
R_EE_TAG = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
T_EE_TAG = make_transform(R_EE_TAG, [-0.03, 0.0, -0.05])


def test_pixel_to_plane_round_trips_with_sub_pixel_error() -> None:
    distorted = CameraIntrinsics(
        910.0, 905.0, 641.0, 357.0, 1280, 720, dist=(-0.12, 0.05, 0.001, -0.0005, 0.0)
    )
    crop = ImageCrop.centered(1280, 720)
    assert (crop.x0, crop.y0, crop.width, crop.height) == (160, 0, 960, 720)
    mapper = PlaneMapper(T_BASE_CAM_TRUE, distorted, crop, plane_x=0.45)
    xy = np.random.default_rng(0).uniform(0.02, 0.98, size=(200, 2))
    points = mapper.image_to_base(xy)
    np.testing.assert_allclose(points[:, 0], 0.45, atol=1e-12)  # on the working plane
    back = mapper.base_to_image(points)
    err_px = np.abs((back - xy) * [crop.width, crop.height])
    assert err_px.max() < 0.05
    # Image x grows to the right = towards -y in the base; image y grows downwards = towards -z.
    a, b = mapper.image_to_base(np.array([[0.3, 0.5], [0.7, 0.5]]))
    assert b[1] < a[1]
    c, d = mapper.image_to_base(np.array([[0.5, 0.3], [0.5, 0.7]]))
    assert d[2] < c[2]


def test_plane_behind_camera_is_an_error() -> None:
    mapper = PlaneMapper(T_BASE_CAM_TRUE, INTRINSICS, ImageCrop.centered(1280, 720), plane_x=-0.5)
    with pytest.raises(ValueError, match="behind the camera"):
        mapper.image_to_base(np.array([0.5, 0.5]))


def test_gamma_orientation_round_trip() -> None:
    for g in (-1, 0, 1):
        assert nearest_gamma(tool_rotation(TOOL_DOWN, g), TOOL_DOWN) == (g, pytest.approx(0.0, abs=1e-6))


def test_rotation_average_is_sign_invariant_and_exact() -> None:
    R = rotvec_to_matrix([0.3, -1.0, 2.0])
    noisy = [R @ rotvec_to_matrix(v) for v in ([0.01, 0, 0], [-0.01, 0, 0], [0, 0.02, 0], [0, -0.02, 0])]
    assert rotation_angle_deg(average_rotations(noisy), R) < 1e-3


@functools.cache
def _views(n_turns: tuple[float, ...] = (-15.0, 15.0)) -> list[CalibrationView]:
    """Rendered and detected views (cached: several tests reuse them)."""
    detector = TagDetector(5)
    views = []
    for y in (-0.07, 0.07):
        for z in (0.2, 0.34):
            for turn in n_turns:
                T_base_ee = make_transform(TOOL_DOWN @ rot_z(turn), [0.45, y, z])
                T_cam_tag = invert_transform(T_BASE_CAM_TRUE) @ T_base_ee @ T_EE_TAG
                image = render_tag_image(T_cam_tag, INTRINSICS, 0.06, 5)
                corners = detector.detect(image)
                assert corners is not None, "tag not detected in a synthetic view"
                views.append(
                    CalibrationView(T_base_ee, corners, estimate_tag_pose(corners, INTRINSICS, 0.06))
                )
    return views


def test_single_view_tag_pose_and_corner_order() -> None:
    T_base_ee = make_transform(TOOL_DOWN, [0.45, 0.0, 0.27])
    T_cam_tag = invert_transform(T_BASE_CAM_TRUE) @ T_base_ee @ T_EE_TAG
    corners = TagDetector(5).detect(render_tag_image(T_cam_tag, INTRINSICS, 0.06, 5))
    est = estimate_tag_pose(corners, INTRINSICS, 0.06)
    assert np.linalg.norm(est[:3, 3] - T_cam_tag[:3, 3]) < 0.003
    assert rotation_angle_deg(est[:3, :3], T_cam_tag[:3, :3]) < 1.0  # a wrong corner order gives 180 deg
    assert TagDetector(7).detect(render_tag_image(T_cam_tag, INTRINSICS, 0.06, 5)) is None


@pytest.mark.parametrize("refine", [False, True])
def test_calibration_recovers_camera_pose(tmp_path, refine: bool) -> None:
    views = _views()
    calib = solve_base_camera(views, T_EE_TAG, INTRINSICS, 0.06, 5, refine=refine)
    T = calib.T_base_cam_array
    pos_err_mm = np.linalg.norm(T[:3, 3] - T_BASE_CAM_TRUE[:3, 3]) * 1000
    rot_err_deg = rotation_angle_deg(T[:3, :3], T_BASE_CAM_TRUE[:3, :3])
    assert pos_err_mm < 2.0, pos_err_mm
    assert rot_err_deg < 0.5, rot_err_deg
    if refine:  # the joint PnP over all corners beats the plain average
        assert pos_err_mm < 1.0 and rot_err_deg < 0.1
    assert calib.num_views == 8 and calib.reprojection_rms_px < 1.0
    assert 0 < calib.residual_position_mm < 20 and calib.residual_rotation_deg < 2
    path = tmp_path / "robots" / "ur5_robotiq" / "lab.json"
    calib.save(path)
    loaded = CameraCalibration.load(path)
    np.testing.assert_allclose(loaded.T_base_cam_array, T)
    assert loaded.camera_intrinsics == INTRINSICS


def test_refinement_handles_nearly_face_on_tags() -> None:
    """Small tool turns leave the tag almost face-on: per-view rotations are poor, the joint PnP is not."""
    views = _views((-10.0, 10.0))
    errors = {}
    for refine in (False, True):
        T = solve_base_camera(views, T_EE_TAG, INTRINSICS, 0.06, 5, refine=refine).T_base_cam_array
        errors[refine] = np.linalg.norm(T[:3, 3] - T_BASE_CAM_TRUE[:3, 3]) * 1000
    assert errors[True] < 2.0 < errors[False]


def test_calibration_errors(tmp_path) -> None:
    with pytest.raises(CalibrationError, match="need at least 3"):
        solve_base_camera(list(_views((0.0,)))[:2], T_EE_TAG, INTRINSICS, 0.06, 5)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"homing_offset": 3}))
    with pytest.raises(CalibrationError, match="T_base_cam"):
        CameraCalibration.load(bad)
    bad.write_text("{not json")
    with pytest.raises(CalibrationError, match="not readable JSON"):
        CameraCalibration.load(bad)
