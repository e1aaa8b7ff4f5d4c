"""Thin dough parts and the gripper overlap: the thesis's mask against ``MaskConfig(reconstruct=True)``.

Scenes are drawn by the simulator's renderer (hand-placed particles, and one short simulation at "fast"
fidelity). The truth is the renderer's own dough occupancy minus the pixels it paints the gripper over, resized
like the image and kept at half coverage (as ``benchmarks/reward_mask.py`` scores it). All bounds are pixel
counts with margins, so that a pixel flipping under another CPU's float rounding does not matter.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lerobot_dough.constants import MASK_RECONSTRUCT, POLICY_IMAGE_SIZE
from lerobot_dough.reward.goals import rasterize_goal
from lerobot_dough.reward.iou import compute_reward, iou
from lerobot_dough.reward.mask import MaskConfig, dough_mask, dough_mask_stages, reconstruct_mask
from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout, DoughPiece
from lerobot_dough.sim.geometry import ToolPose
from lerobot_dough.sim.render import Appearance, Renderer, resize_image

SIZE = POLICY_IMAGE_SIZE
THESIS = MaskConfig()
RECON = MaskConfig(reconstruct=True)
CFG = CellConfig.preset("fast")
SPACING = CFG.dx / CFG.particles_per_cell_side
AWAY = (0.85, 0.2, 0.0, 0.0)  # gripper high up, clear of the dough


def _particles(*pieces: DoughPiece, seed: int = 0) -> np.ndarray:
    return DoughLayout.of(*pieces).sample_particles(
        CFG.fov_width, CFG.fov_height, CFG.table_row_fraction, SPACING, np.random.default_rng(seed)
    )


def _truth(renderer: Renderer, particles: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(visible dough, pixels the gripper covers at least in part) at the reward size."""
    dough = renderer.dough_mask(particles)
    grip = renderer.gripper_mask(pose)
    visible = resize_image((dough & ~grip).astype(np.uint8) * 255, SIZE, SIZE) >= 128
    return visible, resize_image(grip.astype(np.uint8) * 255, SIZE, SIZE) > 0


def _render(particles: np.ndarray, action=AWAY) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    renderer = Renderer(CFG, SPACING)
    pose = ToolPose.from_action(CFG, np.array(action, np.float64)).as_array()
    image = resize_image(renderer.draw(particles, pose, Appearance(), None), SIZE, SIZE)
    return (image, *_truth(renderer, particles, pose))


def _thesis_reference(image: np.ndarray) -> np.ndarray:
    """The thesis pipeline written out once more: threshold, 3 x 3 opening, components of >= 20 px."""
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    thr = cv2.inRange(hsv, np.array(THESIS.hsv_low, np.uint8), np.array(THESIS.hsv_high, np.uint8))
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
    opened = cv2.morphologyEx(thr, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REPLICATE)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= 20
    return keep[labels]


@pytest.fixture(scope="module")
def strand_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two blocks on the table joined by one particle row (the strand a cut leaves when the blade stops short)."""
    row = 0.6 * SPACING / CFG.fov_height  # holds exactly one lattice row of particles
    pts = _particles(
        DoughPiece.rectangle(0.33, 0.14, 0.12),
        DoughPiece.rectangle(0.5, 0.22, row),
        DoughPiece.rectangle(0.67, 0.14, 0.12),
    )
    return _render(pts)


def test_reconstruction_is_an_option_off_by_default() -> None:
    assert MASK_RECONSTRUCT is False
    assert MaskConfig().reconstruct is False
    image, _, _ = _render(_particles(DoughPiece.rectangle(0.5, 0.27, 0.15)), (0.5, 0.67, 0.0, 0.0))
    np.testing.assert_array_equal(dough_mask(image), _thesis_reference(image))


def test_reconstruction_equals_iterated_geodesic_dilation() -> None:
    rng = np.random.default_rng(0)
    kernel = np.ones((3, 3), np.uint8)
    for density in (0.3, 0.5, 0.7):
        binary = (rng.random((40, 48)) < density).astype(np.uint8)
        opened = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REPLICATE)
        grown = opened.copy()
        while True:
            nxt = cv2.dilate(grown, kernel) & binary
            if np.array_equal(nxt, grown):
                break
            grown = nxt
        np.testing.assert_array_equal(reconstruct_mask(binary > 0, opened > 0), grown > 0)


def test_thesis_drops_a_strand_thinner_than_the_kernel_reconstruction_keeps_it(strand_scene) -> None:
    image, truth, _ = strand_scene
    cols = slice(round(0.42 * SIZE), round(0.58 * SIZE))  # between the blocks: the strand only
    strand = truth[:, cols]
    assert strand.sum() >= 24  # the strand is visible in the truth ...
    assert strand.sum(axis=0).max() <= 2  # ... and thinner than the 3 px kernel
    thesis, recon = dough_mask(image, THESIS), dough_mask(image, RECON)
    assert thesis[:, cols].sum() <= 3  # the opening erases it
    assert np.count_nonzero(recon[:, cols] & strand) >= strand.sum() - 3  # the reconstruction keeps it
    assert np.count_nonzero(recon[:, cols] & ~strand) <= 6
    assert iou(recon, truth) >= iou(thesis, truth) + 0.03
    assert iou(recon, truth) >= 0.97
    # the blocks themselves are the same in both
    assert np.count_nonzero(thesis & ~recon) == 0
    # the stages: labels mark exactly the kept regions
    stages = dough_mask_stages(image, RECON)
    np.testing.assert_array_equal(stages.labels > 0, stages.mask)
    assert not stages.opened[:, cols].any() and stages.threshold[:, cols].sum() >= strand.sum() - 3


def test_isolated_noise_specks_are_removed_by_both(strand_scene) -> None:
    image, truth, _ = strand_scene
    image = image.copy()
    green = np.median(image[truth], axis=0).astype(np.uint8)
    specks = np.zeros(truth.shape, bool)
    # on the curtain, well apart from the dough and each other: 1 x 1, 2 x 2, 3 x 3 (survives the opening but not
    # the area threshold), a 1 x 8 line; and a 2 x 2 dot on the foil
    for r, c, h, w in ((20, 10, 1, 1), (20, 30, 2, 2), (20, 50, 3, 3), (40, 70, 1, 8), (110, 100, 2, 2)):
        image[r : r + h, c : c + w] = green
        specks[r : r + h, c : c + w] = True
    assert not (specks & cv2.dilate(truth.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)).any()
    for cfg in (THESIS, RECON):
        mask = dough_mask(image, cfg)
        assert not (mask & specks).any(), cfg
        np.testing.assert_array_equal(mask, dough_mask(strand_scene[0], cfg))  # the dough is unaffected


def test_gripper_overlap_bleeds_a_one_pixel_seam_in_both_variants() -> None:
    """Where the grey blade covers the dough, mixed pixels of the blade's edge pass the HSV threshold once a
    third of them is dough (the truth needs half): a seam of at most one pixel per edge row, next to the
    visible dough. The reconstruction neither removes nor widens it."""
    block = _particles(DoughPiece.rectangle(0.5, 0.27, 0.15))
    bleed = {"thesis": 0, "reconstruct": 0}
    for k in range(5):  # the blade one display pixel further right each time
        image, truth, touched = _render(block, (0.5 + k / 640, 0.67, 0.0, 0.0))
        square = np.ones((3, 3), np.uint8)
        beside_dough = cv2.dilate(truth.astype(np.uint8), square).astype(bool)
        beside_gripper = cv2.dilate(touched.astype(np.uint8), square).astype(bool)
        overlap_rows = int(np.count_nonzero((touched & beside_dough).any(axis=1)))
        assert overlap_rows >= 8  # the blade reaches well into the block
        for name, cfg in (("thesis", THESIS), ("reconstruct", RECON)):
            mask = dough_mask(image, cfg)
            on_gripper = mask & ~truth & touched
            assert not (on_gripper & ~beside_dough).any(), (k, name)  # only a seam along the dough
            assert on_gripper.sum() <= 2 * overlap_rows + 2, (k, name)  # one pixel per edge row at most
            # the dough beside the blade is kept (the thesis misses a few pixels of the block's top row anyway)
            assert np.count_nonzero(truth & ~mask & beside_gripper) <= 2, (k, name)
            assert np.count_nonzero(truth & ~mask) <= 14, (k, name)
            bleed[name] += int(on_gripper.sum())
    assert bleed["thesis"] >= 8  # the bleed the issue reports: present at some sub-pixel positions
    assert abs(bleed["reconstruct"] - bleed["thesis"]) <= 3


def test_reconstruction_contains_the_thesis_mask(strand_scene) -> None:
    """Every region the thesis keeps lies in a threshold region at least as large, so it is kept too: the
    reconstruction only adds pixels (misses never grow, wrong pixels never shrink)."""
    rng = np.random.default_rng(3)
    images = [strand_scene[0]]
    for _ in range(3):
        noisy = strand_scene[0].astype(np.int16) + rng.normal(0, 25, strand_scene[0].shape).astype(np.int16)
        images.append(np.clip(noisy, 0, 255).astype(np.uint8))
    for image in images:
        thesis, recon = dough_mask(image, THESIS), dough_mask(image, RECON)
        assert not (thesis & ~recon).any()


def test_goal_raster_follows_the_mask_config() -> None:
    """A goal with a part thinner than the kernel: the reconstructed raster keeps it, and a dough painted
    exactly as the raster scores 1 under either config."""
    goal = np.zeros(SIZE, np.float32)
    goal[40:70] = 0.15
    goal[70:100] = 2 / SIZE  # a two-pixel foot
    plain_raster, recon_raster = (rasterize_goal(goal, SIZE, SIZE, c) for c in (THESIS, RECON))
    assert not plain_raster[:, 72:98].any()
    assert recon_raster[:, 72:98].sum() == 2 * 26
    np.testing.assert_array_equal(recon_raster & plain_raster, plain_raster)
    for cfg, raster in ((THESIS, plain_raster), (RECON, recon_raster)):
        image = np.empty((SIZE, SIZE, 3), np.uint8)
        image[:] = (35, 60, 170)
        image[round(0.75 * SIZE) :] = (225, 225, 230)
        image[raster] = (70, 170, 60)
        assert compute_reward(image, goal, cfg).iou == 1.0


def test_simulated_thin_slab_is_kept_by_the_reconstruction() -> None:
    """A slab pressed to 1.5 % of the image height by the turned gripper (three actions at "fast" fidelity):
    its thin foot falls to the opening, the reconstruction keeps most of it."""
    cell = DoughCell(CFG, seed=0)
    cell.reset(DoughLayout.of(DoughPiece.rectangle(0.5, 0.42, 0.095)), np.array([0.62, 0.45, 0, 0.0]), seed=0)
    for action in ((0.62, 0.45, 1, 0), (0.62, 0.735, 1, 0), (0.62, 0.45, 1, 0)):
        cell.step(np.array(action, np.float64))
    image = cell.render()
    truth, _ = _truth(cell._batch.renderer, cell.particles(), cell._batch._pose[0])
    thesis, recon = dough_mask(image, THESIS), dough_mask(image, RECON)
    missed_thesis = int(np.count_nonzero(truth & ~thesis))
    missed_recon = int(np.count_nonzero(truth & ~recon))
    assert missed_thesis >= 25
    assert missed_recon <= missed_thesis - 8
    assert not (thesis & ~recon).any()
    assert iou(recon, truth) >= iou(thesis, truth) + 0.005
