"""Physical behaviours of the real simulator (no mocks): volume, push, dent, cut, grip-lift-move-release, merge."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lerobot_dough.constants import MIN_REGION_AREA_FRACTION, TABLE_ROW_FRACTION
from lerobot_dough.reward import iou
from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout, DoughPiece


def _run(actions, layout: DoughLayout | None = None, gripper=None, seed: int = 0) -> tuple[DoughCell, float]:
    cell = DoughCell(CellConfig(), seed=seed)
    cell.reset(layout, None if gripper is None else np.array(gripper, dtype=float))
    area0 = cell.dough_area()
    for a in actions:
        cell.step(np.array(a, dtype=float))
    return cell, area0


def _components(cell: DoughCell, size: int = 128) -> list[np.ndarray]:
    """Dough regions of the truth mask above the reward pipeline's area threshold (tiny crumbs dropped)."""
    mask = cell.dough_mask_truth(size, size).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= MIN_REGION_AREA_FRACTION * size * size]
    return [labels == k for k in keep]


def test_area_is_kept_over_pushes_dents_and_squeezes() -> None:
    actions = [
        [0.5, 0.55, 0, 0.0], [0.5, 0.67, 0, 0.0], [0.5, 0.5, 0, 0.0],  # dent
        [0.25, 0.5, 0, 0.0], [0.25, 0.72, 0, 0.0], [0.42, 0.72, 0, 0.0], [0.42, 0.5, 0, 0.0],  # side push
        [0.55, 0.745, 0, 1.0], [0.55, 0.745, 0, 0.55], [0.55, 0.5, 0, 1.0],  # squeeze
    ]  # fmt: skip
    mask0 = DoughCell(CellConfig(), seed=0)
    mask0.reset()
    mask_area0 = mask0.dough_mask_truth(480, 640).mean()
    cell, area0 = _run(actions)
    assert abs(cell.dough_area() / area0 - 1.0) < 0.03
    assert np.isfinite(cell.particles()).all()
    # The rendered outline (what the reward sees) shrinks more than det F says: about 9 % here, and far more after
    # repeated flat presses at this ("default") fidelity, where the particles bunch up (median neighbour distance
    # 0.8 -> 0.25 spacings after five wide presses) while det F stays near 1: a simulation effect, not a drawing
    # one (see the wide-press test below). This bound keeps it from getting worse unnoticed.
    mask_ratio = cell.dough_mask_truth(480, 640).mean() / mask_area0
    assert 0.9 < mask_ratio < 1.03


def test_side_push_moves_the_centroid() -> None:
    cell0, _ = _run([])
    y0 = cell0.particles()[:, 0].mean()
    cell, _ = _run(
        [[0.25, 0.72, 0, 0.0], [0.45, 0.72, 0, 0.0], [0.45, 0.4, 0, 0.0]], gripper=[0.25, 0.4, 0, 0.0]
    )
    shift = cell.particles()[:, 0].mean() - y0
    assert shift > 0.01  # at least 1 cm to the right


def test_dent_lowers_the_local_height() -> None:
    cell0, _ = _run([])
    cell, _ = _run([[0.5, 0.55, 0, 0.0], [0.5, 0.68, 0, 0.0], [0.5, 0.45, 0, 0.0]])

    def height_at(c: DoughCell, y: float) -> float:
        p = c.particles()
        col = np.abs(p[:, 0] - y) < 0.005
        return float(p[col, 1].max())

    centre = 0.5 * cell.cfg.fov_width
    assert height_at(cell, centre) < height_at(cell0, centre) - 0.008  # >= 8 mm deep
    edge = centre + 0.03
    assert height_at(cell, edge) > height_at(cell, centre) + 0.005  # the rim stays higher


def test_closed_blade_cut_gives_two_pieces_that_stay_apart() -> None:
    cell, _ = _run([[0.5, 0.5, 0, 0.0], [0.5, 0.75, 0, 0.0], [0.5, 0.4, 0, 0.0], [0.5, 0.3, 0, 0.0]])
    comps = sorted(_components(cell), key=lambda c: -int(c.sum()))
    assert len(comps) >= 2
    # The blade may leave a crumb in the cut; everything but the two halves is small.
    halves = comps[0].sum() + comps[1].sum()
    assert comps[1].sum() > 0.4 * comps[0].sum()
    assert halves > 0.9 * cell.dough_mask_truth().sum()
    cols = [np.flatnonzero(c.any(axis=0)) for c in comps[:2]]
    left, right = sorted(cols, key=lambda c: c.mean())
    assert right.min() > left.max()  # separated columns: the pieces did not flow back together


def test_grip_lift_move_release_translates_the_dough() -> None:
    cell0, _ = _run([])
    p0 = cell0.particles()
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset()
    for a in ([0.5, 0.745, 0, 1.0], [0.5, 0.745, 0, 0.6], [0.5, 0.5, 0, 0.6]):
        cell.step(np.array(a))
    lifted = cell.particles()
    assert lifted[:, 1].min() > 0.02  # the whole piece is off the table
    for a in ([0.68, 0.5, 0, 0.6], [0.68, 0.735, 0, 0.6], [0.68, 0.735, 0, 1.0], [0.68, 0.4, 0, 1.0]):
        cell.step(np.array(a))
    p1 = cell.particles()
    shift = p1[:, 0].mean() - p0[:, 0].mean()
    assert 0.03 < shift < 0.08  # commanded 0.18 * 0.30 m = 5.4 cm
    assert p1[:, 1].min() < 0.003  # released: back on the table
    assert len(_components(cell)) == 1


def test_two_pieces_pushed_together_merge() -> None:
    layout = DoughLayout.of(DoughPiece.rectangle(0.3, 0.15, 0.15), DoughPiece.rectangle(0.62, 0.15, 0.15))
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset(layout, np.array([0.8, 0.4, 0, 0.0]))
    assert len(_components(cell)) == 2
    for a in ([0.8, 0.72, 0, 0.0], [0.45, 0.72, 0, 0.0], [0.45, 0.4, 0, 0.0]):
        cell.step(np.array(a))
    assert len(_components(cell)) == 1


@pytest.mark.parametrize("gamma", [-1, 1])
def test_rotated_gripper_acts_as_one_wide_tool(gamma: int) -> None:
    cell = DoughCell(CellConfig(), seed=0)
    cell.reset(gripper=np.array([0.5, 0.4, gamma, 1.0]))
    top0 = cell.particles()[:, 1].max()
    report = cell.step(np.array([0.5, 0.67, gamma, 1.0]))  # open, but the fingers open along the view axis
    assert report.contact
    p = cell.particles()
    centre = np.abs(p[:, 0] - 0.5 * cell.cfg.fov_width) < 0.01
    assert p[centre, 1].max() < top0 - 0.008  # it dents like a wide blade instead of straddling the dough


def test_rendered_area_follows_the_dough_area_over_wide_presses() -> None:
    """The rendered outline (what the reward sees) keeps the dough's physical area (det F) while repeated wide
    presses flatten and tear it, at the collection's fidelity. (The former disc-per-particle drawing grew
    to +18 % here and to +40 % on worked dough; at the "default" fidelity the particles themselves bunch up
    under such presses, a simulation effect that no drawing of the particles can undo.)"""
    cell = DoughCell(CellConfig.preset("fast"), seed=0)
    cell.reset()
    renderer = cell._batch.renderer
    px_area = float(np.prod(renderer.px_per_m))
    median_height0 = np.median(cell.particles()[:, 1])
    ratios = []
    for x in (0.35, 0.45, 0.55, 0.65, 0.5):
        for y in (0.3, TABLE_ROW_FRACTION - 0.025, 0.3):
            cell.step(np.array([x, y, 1.0, 0.0]))
        ratios.append(renderer.dough_mask(cell.particles()).sum() / (cell.dough_area() * px_area))
    assert np.median(cell.particles()[:, 1]) < 0.7 * median_height0  # flattened
    assert all(0.93 < r < 1.04 for r in ratios), np.round(ratios, 3)


def test_the_mirrored_scene_evolves_as_the_mirror_image() -> None:
    """The symmetry behind U_theta's mirror augmentation (x -> 1 - x, gamma -> -gamma): gravity, the table and
    the tools prefer no side."""
    poly = np.array([[0.25, 0.75], [0.45, 0.75], [0.42, 0.62], [0.3, 0.58]])  # a lopsided block, left
    actions = [[0.2, 0.72, 0, 0.0], [0.38, 0.72, 0, 0.0], [0.38, 0.45, 1, 0.0], [0.33, 0.66, 1, 0.0]]

    def masks(mirror: bool) -> list[np.ndarray]:
        pts, acts, start = poly.copy(), [list(a) for a in actions], [0.2, 0.4, 0, 0.0]
        if mirror:
            pts = pts[::-1].copy()  # keeps the vertex order's orientation
            pts[:, 0] = 1.0 - pts[:, 0]
            acts = [[1.0 - x, y, -g, d] for x, y, g, d in acts]
            start[0] = 1.0 - start[0]
        cell = DoughCell(CellConfig(), seed=0)
        cell.reset(DoughLayout.of(DoughPiece.from_points(pts)), np.array(start))
        out = [cell.dough_mask_truth(128, 128)]
        for a in acts:
            cell.step(np.array(a, dtype=float))
            out.append(cell.dough_mask_truth(128, 128))
        return out

    left, right = masks(False), masks(True)
    for a, b in zip(left, right, strict=True):
        assert iou(a, b[:, ::-1]) > 0.93  # mirror images of each other, up to the particle grid
    assert iou(left[-1], right[-1]) < 0.9  # and the scene is lopsided enough for that to mean something
