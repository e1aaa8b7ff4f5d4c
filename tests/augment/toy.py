"""A tiny deterministic "dough cell" for tests: green column-relief dough on a table, a grey gripper.

Not a physics model: a gripper pressed below the dough's top flattens the columns under it. It produces images
that the real reward pipeline segments, and dynamics simple enough for a tiny U-Net to learn in seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_dough.constants import GOAL_WIDTH, TABLE_ROW_FRACTION
from lerobot_dough.dataset.recorder import DoughRecorder
from lerobot_dough.reward import compute_reward, make_goal

BLUE = np.array([40, 60, 170], np.uint8)
TABLE = np.array([150, 140, 130], np.uint8)
GREEN = np.array([60, 180, 70], np.uint8)
GREY = np.array([90, 90, 90], np.uint8)


#: half width of the gripper (and of the columns a press flattens) as a fraction of the image width
TOOL: float = 1 / 32


def render(heights: np.ndarray, gripper: np.ndarray, size: int, tool: float = TOOL) -> np.ndarray:
    """Image of the scene: ``heights`` per column (fraction of the image height), gripper at (x, y)."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = BLUE
    table = round(TABLE_ROW_FRACTION * size)
    img[table:] = TABLE
    rows = np.arange(size)[:, None] + 0.5
    cols = np.interp((np.arange(size) + 0.5) / size, (np.arange(len(heights)) + 0.5) / len(heights), heights)
    dough = (rows < table) & (rows >= table - cols[None, :] * size)
    img[dough] = GREEN
    gx, gy = int(gripper[0] * size), int(gripper[1] * size)
    half = max(1, round(tool * size))
    img[max(0, gy - 3 * half) : gy + 1, max(0, gx - half) : gx + half + 1] = GREY
    return img


def press(heights: np.ndarray, action: np.ndarray, tool: float = TOOL) -> np.ndarray:
    """Dynamics: a gripper whose tip is below the dough top flattens the columns it covers."""
    h = heights.copy()
    n = len(h)
    c = int(action[0] * n)
    half = max(1, round(tool * n))
    limit = max(TABLE_ROW_FRACTION - float(action[1]), 0.0)
    sl = slice(max(0, c - half), c + half + 1)
    h[sl] = np.minimum(h[sl], limit)
    return h


def trajectory(rng: np.random.Generator, steps: int, size: int, tool: float = TOOL) -> dict:
    heights = make_goal("block", GOAL_WIDTH).astype(np.float64)
    state = np.array([0.5, 0.3, 0.0, 1.0], np.float32)
    images, states, actions = [render(heights, state, size, tool)], [state], []
    for _ in range(steps):
        action = np.array([rng.uniform(0.3, 0.7), rng.uniform(0.45, 0.7), 0.0, rng.uniform(0, 1)], np.float32)
        heights = press(heights, action, tool)
        actions.append(action)
        state = action.copy()
        states.append(state)
        images.append(render(heights, state, size, tool))
    return {"images": images, "states": states, "actions": actions}


def make_toy_dataset(
    root: Path, episodes: int = 3, steps: int = 4, size: int = 32, seed: int = 0, tool: float = TOOL
) -> Path:
    """Record ``episodes`` toy trajectories with the package's DoughRecorder (the real dough schema); a wider
    ``tool`` makes every press change more of the dough."""
    rng = np.random.default_rng(seed)
    goal = make_goal("dent", GOAL_WIDTH)
    with DoughRecorder.create("local/toy", root, image_size=size) as rec:
        for e in range(episodes):
            tr = trajectory(rng, steps, size, tool)
            ious = [compute_reward(img, goal).iou for img in tr["images"]]
            rec.start_episode("dent", goal, "scripted", player_id=f"p{e}", initial_iou=ious[0], session=e)
            for t in range(steps):
                rec.add_transition(
                    tr["images"][t], tr["states"][t], tr["actions"][t], ious[t + 1], keyframe=(t == 1)
                )
            rec.end_episode(tr["images"][-1], tr["states"][-1], ious[-1])
    return root
