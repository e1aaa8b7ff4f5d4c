"""Figures of docs/tasks.md: the five goal shapes (thesis Fig. 4.5) and the evaluation tasks (Fig. 6.6).

``python docs/make_task_figures.py --out docs/images`` renders ``goals.png`` and ``tasks.png``: every task's
start state s_0 with its goal outline (magenta, dashed) next to the state its reference script reaches.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np
from tqdm import tqdm

from lerobot_dough.constants import GOAL_LINE_COLORS, GOAL_NAMES
from lerobot_dough.reward.goals import goal_polyline, make_goal, rasterize_goal

logger = logging.getLogger(__name__)

#: The figures draw the goal in the goal line's first colour only, dashed with gaps.
MAGENTA = GOAL_LINE_COLORS[0]


def draw_goal_outline(image: np.ndarray, goal: np.ndarray, dashed: bool = True) -> np.ndarray:
    """``image`` with the goal's outline drawn as a magenta (dashed) line, as in the thesis's figures."""
    out = image.copy()
    h, w = out.shape[:2]
    pts = goal_polyline(goal, h, w)
    step = max(1, w // 64)
    for i in range(0, len(pts) - 1):
        if dashed and (i // (3 * step)) % 2:
            continue
        p0 = tuple(round(float(v)) for v in pts[i])
        p1 = tuple(round(float(v)) for v in pts[i + 1])
        cv2.line(out, p0, p1, MAGENTA, max(1, w // 200), cv2.LINE_AA)
    return out


def _label(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def goals_figure(height: int = 192, width: int = 256) -> np.ndarray:
    """The five goals as white areas on black (Fig. 4.5), side by side."""
    tiles = []
    for name in GOAL_NAMES:
        raster = rasterize_goal(make_goal(name, width), height, width)
        tile = np.repeat((raster * 255).astype(np.uint8)[..., None], 3, axis=2)
        tile[round(0.75 * height)] = (90, 90, 90)  # table line
        tiles.append(_label(np.pad(tile, ((2, 2), (2, 2), (0, 0)), constant_values=60), name))
    return np.concatenate(tiles, axis=1)


def tasks_figure(seed: int = 0) -> np.ndarray:
    """One row per evaluation task: s_0 with the goal, and the state after the reference script."""
    from lerobot_dough.envs.dough_env import DoughEnv
    from lerobot_dough.envs.tasks import EVAL_TASKS

    rows = []
    for task_id, task in tqdm(EVAL_TASKS.items(), desc="tasks"):
        # The bare frames: the figure draws its own outline after resizing.
        env = DoughEnv(task=task_id, action_mode="absolute", goal_outline=False)
        _, info = env.reset(seed=seed)
        start, iou0 = env.render(), info["iou"]
        for action in task.script:
            _, _, _, _, info = env.step(np.asarray(action, dtype=np.float32))
        end = env.render()
        env.close()
        goal = task.goal()
        tiles = [
            _label(draw_goal_outline(cv2.resize(start, (320, 240), interpolation=cv2.INTER_AREA), goal),
                   f"{task.number} {task.title}: s0, IoU {iou0:.2f}"),
            _label(draw_goal_outline(cv2.resize(end, (320, 240), interpolation=cv2.INTER_AREA), goal),
                   f"scripted, {len(task.script)} steps: IoU {info['iou']:.2f}"),
        ]  # fmt: skip
        rows.append(np.concatenate([np.pad(t, ((2, 2), (2, 2), (0, 0))) for t in tiles], axis=1))
    half = (len(rows) + 1) // 2
    return np.concatenate([np.concatenate(rows[:half], axis=0), np.concatenate(rows[half:], axis=0)], axis=1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    args.out.mkdir(parents=True, exist_ok=True)
    iio.imwrite(args.out / "goals.png", goals_figure())
    iio.imwrite(args.out / "tasks.png", tasks_figure(args.seed))
    logger.info("wrote %s and %s", args.out / "goals.png", args.out / "tasks.png")


if __name__ == "__main__":
    main()
