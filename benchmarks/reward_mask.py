"""How well the reward's dough mask matches the dough the camera sees, per mask variant, on rendered scenes.

    python benchmarks/reward_mask.py [--fidelity fast] [--seed 0] [--size 128] [--photos 80]

Scenes (all drawn by the simulator's renderer at the display resolution and resized to the reward size):

- thin: the Cut task's reference script (the blade drags strands up), a cut with the blade stopped just above
  the table (a strand at the bottom), a slab rolled thin under the turned gripper, a block torn by a gripper
  pulling one end away, and two synthetic scenes from hand-placed particles: two blocks joined by a
  one-particle strand, and a block with green noise specks (1 and 2 px, not dough);
- overlap: the gripper in front of the dough (blade pressed into a block or into the cut, fingers squeezing a
  block, and a synthetic sweep of the blade over five sub-pixel positions, counted together);
- plain: the settled start block and the block after a dent (gripper lifted).

Simulator scenes run up to three actions at the given fidelity; the whole run takes seconds. The truth is the
renderer's own dough occupancy (the half level of the particle density, before shading) minus the pixels the
gripper is painted over (``Renderer.gripper_mask``), area-resized like the image and kept where at least half a
pixel is dough. Per scene and variant the first table gives the IoU with that truth, the true dough pixels
missed, the pixels wrongly marked (on pixels the gripper covers at least in part, and elsewhere), and the reward:
the IoU with a goal that differs from the scene, next to the same IoU of the true mask ("true reward", with the
variant's goal raster); the second sums it up per group. Two more tables: the reward and relative-reward errors
along the eight evaluation tasks' reference scripts, and the masks of the reward tests' photo-like scenes.

Variants: ``thesis`` (the default pipeline: threshold, opening, components, area), ``reconstruct``
(``MaskConfig(reconstruct=True)``: threshold regions that survive the opening are kept whole) and
``reconstruct+unmix`` (the reconstruction, then mask pixels beside grey ones whose saturation is under half that
of the dough next to them are dropped: see :func:`unmix_grey`; measured here only, not part of the package).
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward import MaskConfig, dough_mask, iou, make_goal, rasterize_goal
from lerobot_dough.reward.iou import resize_for_reward
from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout, DoughPiece
from lerobot_dough.sim.geometry import ToolPose
from lerobot_dough.sim.render import Appearance, Renderer, resize_image

TABLE = 0.75  # table row fraction (the cell's default)


@dataclass
class Scene:
    name: str
    group: str  #: thin | overlap | plain
    images: list[np.ndarray]  #: HxWx3 uint8 renders (several for a sweep, counted together)
    truths: list[np.ndarray]  #: bool HxW visible dough
    on_gripper: list[np.ndarray]  #: bool HxW pixels the gripper covers at least in part
    goal: tuple[str, float]  #: goal name and x offset for the reward column


def visible_truth(
    renderer: Renderer, particles: np.ndarray, pose: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """(visible dough, pixels touched by the gripper) at ``size x size`` from the renderer's own layers."""
    dough = renderer.dough_mask(particles)
    grip = renderer.gripper_mask(pose)
    visible = resize_image((dough & ~grip).astype(np.uint8) * 255, size, size) >= 128
    touched = resize_image(grip.astype(np.uint8) * 255, size, size) > 0
    return visible, touched


def unmix_grey(image_rgb: np.ndarray, mask: np.ndarray, config: MaskConfig | None = None) -> np.ndarray:
    """Drop mask pixels beside grey ones that are less than about half dough, by their saturation.

    Mixing the dough with an achromatic colour (the grey gripper, the palm, white foil) keeps the dough's hue but
    scales its chroma by the dough fraction f, and so its HSV saturation by about f (the value channel changes
    little): at f = 0.5 the saturation is 0.45 to 0.6 of the pure dough's for the cell's greys. The threshold's
    saturation floor lets such pixels in from f of about 0.3 on: that is the green bleed onto the gripper. Here a
    mask pixel with a grey non-mask 8-neighbour (saturation under the threshold's floor) is dropped when its
    saturation is under half the largest saturation of the mask in its 3 x 3 neighbourhood (the pure dough beside
    it): about the truth's half-coverage rule. Saturation, unlike chroma, does not fall with shading, so dark
    thin parts pass, and mixtures with the saturated curtain are not tested at all.
    """
    config = config or MaskConfig()
    saturation = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2HSV)[:, :, 1]
    square = np.ones((3, 3), np.uint8)
    grey = (~mask & (saturation < config.hsv_low[1])).astype(np.uint8)
    beside_grey = mask & (cv2.dilate(grey, square) > 0)
    reference = cv2.dilate(np.where(mask, saturation, 0).astype(np.uint8), square).astype(np.int16)
    return mask & ~(beside_grey & (2 * saturation.astype(np.int16) < reference))


Variant = tuple[str, Callable[[np.ndarray], np.ndarray], MaskConfig]


def variants() -> list[Variant]:
    thesis, recon = MaskConfig(), MaskConfig(reconstruct=True)
    return [
        ("thesis", lambda img: dough_mask(img, thesis), thesis),
        ("reconstruct", lambda img: dough_mask(img, recon), recon),
        ("reconstruct+unmix", lambda img: unmix_grey(img, dough_mask(img, recon)), recon),
    ]


# --- simulator scenes -------------------------------------------------------------------------------------------
def sim_scene(
    cell: DoughCell,
    size: int,
    name: str,
    group: str,
    layout: DoughLayout,
    gripper: tuple[float, ...],
    actions: list[tuple[float, ...]],
    goal: tuple[str, float],
    seed: int,
) -> Scene:
    cell.reset(layout, np.array(gripper, np.float64), seed=seed)
    for action in actions:
        cell.step(np.array(action, np.float64))
    renderer = cell._batch.renderer
    truth, touched = visible_truth(renderer, cell.particles(), cell._batch._pose[0], size)
    return Scene(name, group, [cell.render(size, size)], [truth], [touched], goal)


def simulator_scenes(fidelity: str, seed: int, size: int) -> list[Scene]:
    cell = DoughCell(CellConfig.preset(fidelity), seed=seed)
    t = EVAL_TASKS
    cut, snail, dent, place = t["cut"], t["snail"], t["dent"], t["place_r"]
    block = DoughLayout.of(DoughPiece.rectangle(0.5, 0.27, 0.15))
    specs = [
        # blade stopped 1 % of the image height above the table: a strand joins the halves
        ("cut_strand", "thin", cut.layout, cut.gripper,
         [(0.5, 0.55, 0, 0), (0.5, 0.74, 0, 0), (0.5, 0.45, 0, 0)], ("split", 0.0)),
        # the Cut evaluation task's reference script: the blade down to the table and up again drags strands along
        ("cut_task", "thin", cut.layout, cut.gripper, list(cut.script), ("split", 0.0)),
        # the right part of a slab pressed to 1.5 % of the image height by the turned gripper
        ("rolled_thin", "thin", snail.layout, snail.gripper,
         [(0.62, 0.45, 1, 0), (0.62, 0.735, 1, 0), (0.62, 0.45, 1, 0)], ("snail", 0.0)),
        # the right end gripped and pulled away along the table
        ("tear", "thin", block, (0.6, 0.6, 0, 1),
         [(0.6, 0.745, 0, 1), (0.6, 0.745, 0, 0.3), (0.95, 0.745, 0, 0.3)], ("block", 0.0)),
        ("blade_in_dough", "overlap", dent.layout, dent.gripper, [dent.script[0]], ("dent", 0.0)),
        ("blade_in_cut", "overlap", cut.layout, cut.gripper, list(cut.script[:2]), ("split", 0.0)),
        ("fingers_squeeze", "overlap", place.layout, place.gripper, list(place.script[:2]), ("block", 0.2)),
        ("block", "plain", block, (0.5, 0.45, 0, 1), [], ("dent", 0.0)),
        ("dent_lifted", "plain", dent.layout, dent.gripper, list(dent.script), ("split", 0.0)),
    ]  # fmt: skip
    return [sim_scene(cell, size, *spec, seed=seed) for spec in specs]


# --- synthetic scenes from hand-placed particles ----------------------------------------------------------------
def synthetic_scenes(fidelity: str, seed: int, size: int) -> list[Scene]:
    cfg = CellConfig.preset(fidelity)
    spacing = cfg.dx / cfg.particles_per_cell_side
    renderer = Renderer(cfg, spacing)
    rng = np.random.default_rng(seed)
    app = Appearance()

    def particles(*pieces: DoughPiece) -> np.ndarray:
        return DoughLayout.of(*pieces).sample_particles(
            cfg.fov_width, cfg.fov_height, cfg.table_row_fraction, spacing, rng
        )

    def render(pts: np.ndarray, action: tuple[float, float, float, float]) -> tuple[np.ndarray, ...]:
        pose = ToolPose.from_action(cfg, np.array(action)).as_array()
        image = resize_image(renderer.draw(pts, pose, app, None), size, size)
        return (image, *visible_truth(renderer, pts, pose, size))

    away = (0.85, 0.2, 0.0, 0.0)  # the gripper high up, clear of the dough
    scenes = []
    # one particle row on the table between two blocks (half a spacing above the table holds one lattice row)
    row = 0.6 * spacing / cfg.fov_height
    strand = particles(
        DoughPiece.rectangle(0.33, 0.14, 0.12),
        DoughPiece.rectangle(0.5, 0.22, row),
        DoughPiece.rectangle(0.67, 0.14, 0.12),
    )
    img, truth, touched = render(strand, away)
    scenes.append(Scene("synth_strand", "thin", [img], [truth], [touched], ("split", 0.0)))
    # a block and green noise: single pixels and 2 x 2 dots on the curtain and the foil (not dough)
    img, truth, touched = render(particles(DoughPiece.rectangle(0.5, 0.27, 0.15)), away)
    img = img.copy()
    green = np.median(img[truth], axis=0).astype(np.uint8)
    specks = np.random.default_rng(seed + 1)
    for k in range(24):
        r, c = int(specks.integers(4, size - 4)), int(specks.integers(4, size - 4))
        if truth[max(0, r - 3) : r + 4, max(0, c - 3) : c + 4].any():
            continue
        img[r : r + 1 + k % 2, c : c + 1 + k % 2] = green
    scenes.append(Scene("specks", "thin", [img], [truth], [touched], ("dent", 0.0)))
    # closed blade pressed into a block at five sub-pixel positions (one display pixel apart)
    block = particles(DoughPiece.rectangle(0.5, 0.27, 0.15))
    sweep = [render(block, (0.5 + k / 640, 0.67, 0.0, 0.0)) for k in range(5)]
    scenes.append(Scene("blade_sweep", "overlap", *map(list, zip(*sweep, strict=True)), ("dent", 0.0)))
    return scenes


# --- measurement ------------------------------------------------------------------------------------------------
@dataclass
class Row:
    scene: str
    group: str
    variant: str
    iou: float
    missed: int
    wrong_gripper: int
    wrong_else: int
    reward: float
    true_reward: float


def measure(scenes: list[Scene], size: int) -> list[Row]:
    rows = []
    for scene in scenes:
        goal = make_goal(scene.goal[0], size, scene.goal[1])
        for name, fn, cfg in variants():
            raster = rasterize_goal(goal, size, size, cfg)
            ious, missed, wrong_g, wrong_e, reward, true_reward = [], 0, 0, 0, [], []
            for image, truth, touched in zip(scene.images, scene.truths, scene.on_gripper, strict=True):
                mask = fn(image)
                wrong = mask & ~truth
                ious.append(iou(mask, truth))
                missed += int(np.count_nonzero(truth & ~mask))
                wrong_g += int(np.count_nonzero(wrong & touched))
                wrong_e += int(np.count_nonzero(wrong & ~touched))
                reward.append(iou(mask, raster))
                true_reward.append(iou(truth, raster))
            rows.append(
                Row(scene.name, scene.group, name, float(np.mean(ious)), missed, wrong_g, wrong_e,
                    float(np.mean(reward)), float(np.mean(true_reward)))
            )  # fmt: skip
    return rows


def print_table(rows: list[Row]) -> None:
    print("| scene | group | variant | IoU vs truth | missed px | wrong px on gripper | wrong px elsewhere |"
          " reward | true reward |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r.scene} | {r.group} | {r.variant} | {r.iou:.3f} | {r.missed} | {r.wrong_gripper} |"
              f" {r.wrong_else} | {r.reward:.3f} | {r.true_reward:.3f} |")  # fmt: skip
    print()
    print("| variant | group | mean IoU | min IoU | missed px | wrong px on gripper | wrong px elsewhere |"
          " mean abs reward error |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for variant in dict.fromkeys(r.variant for r in rows):
        for group in ("thin", "overlap", "plain", "all"):
            sel = [r for r in rows if r.variant == variant and group in (r.group, "all")]
            err = np.mean([abs(r.reward - r.true_reward) for r in sel])
            print(f"| {variant} | {group} | {np.mean([r.iou for r in sel]):.3f} | {min(r.iou for r in sel):.3f} |"
                  f" {sum(r.missed for r in sel)} | {sum(r.wrong_gripper for r in sel)} |"
                  f" {sum(r.wrong_else for r in sel)} | {err:.4f} |")  # fmt: skip


def task_table(fidelity: str, seed: int, size: int) -> None:
    """The variants along the eight evaluation tasks' reference scripts: every frame's reward against the true
    reward, and the relative reward (5.1.3: the IoU change of a step) against the true one."""
    cell = DoughCell(CellConfig.preset(fidelity), seed=seed)
    names = [name for name, _, _ in variants()]
    ious: dict[str, list[float]] = {name: [] for name in names}
    errors: dict[str, list[float]] = {name: [] for name in names}
    rel_errors: dict[str, list[float]] = {name: [] for name in names}
    worst: dict[str, tuple[float, str]] = dict.fromkeys(names, (0.0, ""))
    for task in EVAL_TASKS.values():
        goal = make_goal(task.goal_name, size, task.goal_offset)
        rasters = {name: rasterize_goal(goal, size, size, cfg) for name, _, cfg in variants()}
        cell.reset(task.layout, np.array(task.gripper, np.float64), seed=seed)
        previous: dict[str, float] = {}
        for k in range(len(task.script) + 1):
            if k:
                cell.step(np.array(task.script[k - 1], np.float64))
            image = cell.render(size, size)
            truth, _ = visible_truth(cell._batch.renderer, cell.particles(), cell._batch._pose[0], size)
            for name, fn, _ in variants():
                mask = fn(image)
                err = iou(mask, rasters[name]) - iou(truth, rasters[name])
                ious[name].append(iou(mask, truth))
                errors[name].append(abs(err))
                if abs(err) > worst[name][0]:
                    worst[name] = (abs(err), f"{task.task_id} step {k}")
                if k:
                    rel_errors[name].append(abs(err - previous[name]))
                previous[name] = err
    frames = len(ious[names[0]])
    print(
        f"\nevaluation-task reference scripts ({len(EVAL_TASKS)} tasks, {frames} frames, fidelity {fidelity!r}):\n"
    )
    print("| variant | mean IoU | min IoU | mean abs reward error | max (frame) | mean abs relative-reward error |"
          " max |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in names:
        print(f"| {name} | {np.mean(ious[name]):.3f} | {min(ious[name]):.3f} | {np.mean(errors[name]):.4f} |"
              f" {worst[name][0]:.4f} ({worst[name][1]}) | {np.mean(rel_errors[name]):.4f} |"
              f" {max(rel_errors[name]):.4f} |")  # fmt: skip


def photo_table(n: int, size: int) -> None:
    """The variants on the photo-like scenes of the reward tests (tests/reward/conftest.py: curtain folds, foil
    glints, shaded dough, fingertips, noise, JPEG), truth at half coverage as there, and on 20 without dough."""
    path = Path(__file__).resolve().parents[1] / "tests" / "reward" / "conftest.py"
    spec = importlib.util.spec_from_file_location("reward_photos", path)
    assert spec is not None and spec.loader is not None
    photos = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(photos)
    scores: dict[str, list[float]] = {name: [] for name, _, _ in variants()}
    missed = dict.fromkeys(scores, 0)
    wrong = dict.fromkeys(scores, 0)
    empty = dict.fromkeys(scores, 0)
    for seed in range(n):
        photo = photos.make_photo(seed)
        image = resize_for_reward(photo.image, size)
        truth = resize_image(photo.truth.astype(np.uint8) * 255, size, size) >= 128
        for name, fn, _ in variants():
            mask = fn(image)
            scores[name].append(iou(mask, truth))
            missed[name] += int(np.count_nonzero(truth & ~mask))
            wrong[name] += int(np.count_nonzero(mask & ~truth))
    for seed in range(20):
        image = resize_for_reward(photos.make_photo(1000 + seed, with_dough=False).image, size)
        for name, fn, _ in variants():
            empty[name] += int(np.count_nonzero(fn(image)))
    print(f"\nphoto-like scenes (tests/reward/conftest.py), {n} with dough and 20 without:\n")
    print("| variant | mean IoU | min IoU | missed px | wrong px | px in scenes without dough |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, values in scores.items():
        print(f"| {name} | {np.mean(values):.4f} | {min(values):.3f} | {missed[name]} | {wrong[name]} |"
              f" {empty[name]} |")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--fidelity", default="fast", choices=["fast", "default", "high"], help="simulator preset"
    )
    parser.add_argument("--seed", type=int, default=0, help="particle jitter and speck positions")
    parser.add_argument("--size", type=int, default=POLICY_IMAGE_SIZE, help="reward image side in pixels")
    parser.add_argument(
        "--photos", type=int, default=80, help="photo-like test scenes to score too (0: none)"
    )
    args = parser.parse_args()
    start = time.perf_counter()
    scenes = simulator_scenes(args.fidelity, args.seed, args.size) + synthetic_scenes(
        args.fidelity, args.seed, args.size
    )
    order = {"thin": 0, "overlap": 1, "plain": 2}
    scenes.sort(key=lambda s: order[s.group])
    rows = measure(scenes, args.size)
    print(f"{len(scenes)} scenes at fidelity {args.fidelity!r}, seed {args.seed}, {args.size} px "
          f"({time.perf_counter() - start:.1f} s)\n")  # fmt: skip
    print_table(rows)
    task_table(args.fidelity, args.seed, args.size)
    if args.photos > 0:
        photo_table(args.photos, args.size)


if __name__ == "__main__":
    main()
