"""DoughCell API: determinism, input validation, clamping, snapshots, rendering colours, batching, helpers."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.constants import DISPLAY_IMAGE_HW, POLICY_IMAGE_SIZE, TABLE_ROW_FRACTION
from lerobot_dough.sim import BatchedDoughCell, CellConfig, DoughCell, DoughLayout, DoughPiece
from lerobot_dough.sim.render import hsv_in_dough_range, resize_image

ACTIONS = [[0.5, 0.55, 0, 0.0], [0.5, 0.66, 0, 0.0], [0.3, 0.7, 1, 0.5], [0.45, 0.7, 1, 0.5]]


def _rollout(seed: int, cfg: CellConfig | None = None) -> list[np.ndarray]:
    cell = DoughCell(cfg or CellConfig(), seed=seed)
    cell.reset()
    images = [cell.render()]
    for a in ACTIONS:
        cell.step(np.array(a))
        images.append(cell.render())
    return images


def test_same_seed_and_actions_give_identical_images() -> None:
    cfg = CellConfig(randomize_lighting=True, randomize_colors=True, camera_noise_std=2.0)
    a, b = _rollout(7, cfg), _rollout(7, cfg)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = _rollout(8, cfg)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    assert not np.array_equal(a[0], a[-1])  # the actions changed the scene


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ([0.5, 0.5, 0.0], r"expected 4 values .* shape \(3,\)"),
        ([0.5, np.nan, 0.0, 0.5], r"\['y'\] NaN or infinite"),
        ([0.5, 0.5, np.inf, 0.5], r"\['gamma'\] NaN or infinite"),
        ([0.5, 0.5, 1.7, 0.5], "gamma=1.7 does not round"),
        ([[0.5, 0.5, 0.0, 0.5], [0.5, 0.5, 0.0, 0.5]], r"shape \(2, 4\)"),
    ],
)
def test_bad_actions_raise_clear_errors(action, match: str) -> None:
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset()
    with pytest.raises(ValueError, match=match):
        cell.step(np.array(action, dtype=float))


def test_out_of_workspace_commands_are_clamped_and_reported() -> None:
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset()
    report = cell.step(np.array([1.4, 0.95, 0.8, -0.3]))  # gamma 0.8 rounds to 1
    assert report.clamped
    np.testing.assert_allclose(report.executed, [1.0, TABLE_ROW_FRACTION, 1.0, 0.0])
    np.testing.assert_allclose(cell.gripper_state, report.executed.astype(np.float32))
    assert cell.gripper_state.dtype == np.float32 and cell.gripper_state.shape == (4,)
    report = cell.step(np.array([0.2, 0.2, 0, 0.5]))
    assert not report.clamped
    assert report.motion_substeps > 0 and not report.contact  # far from the dough: moved kinematically


def test_snapshot_restore_is_exact() -> None:
    cell = DoughCell(CellConfig(camera_noise_std=3.0), seed=1)
    cell.reset()
    cell.step(np.array(ACTIONS[0]))
    state = cell.snapshot()
    cell.step(np.array(ACTIONS[1]))
    img_a = cell.render()
    cell.restore(state)
    cell.step(np.array(ACTIONS[1]))
    np.testing.assert_array_equal(cell.render(), img_a)
    other = DoughCell(CellConfig(camera_noise_std=3.0), seed=99)
    other.reset(DoughLayout.rectangle(0.3, 0.1, 0.1))
    other.restore(state)
    other.step(np.array(ACTIONS[1]))
    np.testing.assert_array_equal(other.render(), img_a)
    with pytest.raises(ValueError, match="CellState"):
        cell.restore("not a state")  # type: ignore[arg-type]


def test_render_sizes_and_colours_match_the_hsv_segmentation() -> None:
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset()
    disp = cell.render_display()
    pol = cell.render()
    assert disp.shape == (*DISPLAY_IMAGE_HW, 3) and disp.dtype == np.uint8
    assert pol.shape == (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)
    np.testing.assert_array_equal(pol, resize_image(disp, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE))
    truth = cell.dough_mask_truth(*DISPLAY_IMAGE_HW)
    seg = hsv_in_dough_range(disp)
    inter = (seg & truth).sum()
    union = (seg | truth).sum()
    assert inter / union > 0.9  # dough pixels are inside the HSV range, curtain/table/fingers outside
    assert not seg[: int(0.4 * disp.shape[0])].any()  # curtain and fingers above the dough: never "dough"
    assert not seg[
        int(TABLE_ROW_FRACTION * disp.shape[0]) + 2 :
    ].any()  # the foil-covered table: never "dough"
    # randomised appearances keep that property
    for seed in range(3):
        rc = DoughCell(
            CellConfig(randomize_lighting=True, randomize_colors=True, camera_noise_std=3.0), seed=seed
        )
        rc.reset()
        img = rc.render_display()
        m = hsv_in_dough_range(img)
        t = rc.dough_mask_truth(*DISPLAY_IMAGE_HW)
        assert (m & t).sum() / (m | t).sum() > 0.85
    with pytest.raises(ValueError, match="render size"):
        cell.render(0, 10)


def test_coordinate_helpers_round_trip() -> None:
    cell = DoughCell(CellConfig(), seed=0)
    y, z = cell.image_to_world(0.25, TABLE_ROW_FRACTION)
    assert np.isclose(y, 0.25 * cell.cfg.fov_width) and np.isclose(z, 0.0)
    x, yi = cell.world_to_image(*cell.image_to_world(np.array([0.1, 0.9]), np.array([0.2, 0.7])))
    np.testing.assert_allclose(x, [0.1, 0.9])
    np.testing.assert_allclose(yi, [0.2, 0.7])


def test_layouts_polygons_and_errors() -> None:
    tri = DoughPiece.from_points([(0.3, 0.75), (0.5, 0.75), (0.4, 0.55)])
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset(DoughLayout.of(tri))
    area = cell.dough_area()
    expected = 0.5 * (0.2 * cell.cfg.fov_width) * (0.2 * cell.cfg.fov_height)
    assert abs(area / expected - 1) < 0.1
    with pytest.raises(ValueError, match="vertices"):
        DoughPiece.from_points([(0.1, 0.1), (0.2, 0.2)])
    with pytest.raises(ValueError, match=r"non-finite|NaN"):
        DoughPiece.from_points([(0.1, 0.1), (0.2, np.nan), (0.3, 0.3)])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        DoughPiece.rectangle(0.95, 0.3, 0.1)
    with pytest.raises(ValueError, match="at least one"):
        DoughLayout(())
    with pytest.raises(ValueError, match="dt"):
        CellConfig(dt=5e-3).validate()
    with pytest.raises(ValueError, match="blade"):
        CellConfig(finger_width=0.003).validate()
    with pytest.raises(ValueError, match="device"):
        CellConfig(device="tpu").validate()


def test_batched_cell_matches_single_cells_on_cpu() -> None:
    layouts = [DoughLayout.default(), DoughLayout.rectangle(0.4, 0.2, 0.12)]
    batch = BatchedDoughCell(2, CellConfig())
    batch.reset(layouts, seed=[3, 4])
    singles = []
    for layout, seed in zip(layouts, (3, 4), strict=True):
        c = DoughCell(CellConfig(), seed=seed)
        c.reset(layout, seed=seed)
        singles.append(c)
    actions = np.array([[0.5, 0.62, 0, 0.0], [0.2, 0.3, 1, 1.0]])
    reports = batch.step(actions)
    assert reports[0].contact and not reports[1].contact
    images = batch.render()
    assert images.shape == (2, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)
    for i, c in enumerate(singles):
        c.step(actions[i])
        assert np.allclose(batch.particles(i), c.particles(), atol=2e-3)
        assert abs(batch.dough_area(i) - c.dough_area()) / c.dough_area() < 0.01
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.zeros((3, 4)))


def test_sim_info_command_prints_and_writes_a_preview(tmp_path, capsys) -> None:
    from lerobot_dough.scripts.sim_info import main

    out = tmp_path / "preview.png"
    main([f"--output={out}", "--cell.grid_res=48", "--cell.dt=5e-4"])
    import cv2

    img = cv2.imread(str(out))
    assert img is not None and img.shape == (*DISPLAY_IMAGE_HW, 3)
    text = capsys.readouterr().out
    assert "grid_res = 48" in text and "particles =" in text
