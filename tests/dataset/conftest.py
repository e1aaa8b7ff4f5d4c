"""Synthetic dough episodes for the dataset tests: small coloured frames, a relief goal, plausible IoUs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.constants import GOAL_NAMES, GOAL_WIDTH, POLICY_IMAGE_SIZE
from lerobot_dough.dataset.recorder import DoughRecorder


def synthetic_frame(rng: np.random.Generator, size: int = POLICY_IMAGE_SIZE) -> np.ndarray:
    """A blue background with a green dough blob whose position varies: compressible like the real thing."""
    img = np.zeros((size, size, 3), dtype=np.uint8)
    img[..., 2] = 150
    x0 = int(rng.integers(10, size // 2))
    y0 = int(rng.integers(size // 2, size - 20))
    img[y0 : y0 + 16, x0 : x0 + 40] = (40, 200, 60)
    return img


def synthetic_goal(task_index: int) -> np.ndarray:
    goal = np.zeros(GOAL_WIDTH, dtype=np.float32)
    goal[30 + 4 * task_index : 90] = 0.1 + 0.02 * task_index
    return goal


def record_synthetic(
    root: Path,
    num_episodes: int = 3,
    steps: int = 3,
    seed: int = 0,
    use_videos: bool = False,
    tasks: tuple[str, ...] = GOAL_NAMES,
    repo_id: str = "local/dough_test",
) -> list[dict]:
    """Record ``num_episodes`` episodes; returns what was written (per episode) for round-trip checks."""
    rng = np.random.default_rng(seed)
    written = []
    with DoughRecorder.create(repo_id, root, use_videos=use_videos) as rec:
        for e in range(num_episodes):
            task_index = e % len(tasks)
            goal = synthetic_goal(task_index)
            rec.start_episode(
                tasks[task_index], goal, source="scripted", player_id=f"p{e % 2}", session=e // 5
            )
            iou = float(rng.uniform(0.0, 0.1))
            ep = {
                "task": tasks[task_index],
                "goal": goal,
                "states": [],
                "actions": [],
                "rewards": [],
                "ious": [],
            }
            state = np.array([0.5, 0.3, 0.0, 1.0], dtype=np.float32)
            for t in range(steps):
                action = np.array(
                    [rng.uniform(0, 1), rng.uniform(0, 1), rng.integers(-1, 2), rng.uniform(0, 1)],
                    dtype=np.float32,
                )
                reward = float(np.clip(iou + rng.uniform(-0.05, 0.2), 0, 1))
                rec.add_transition(
                    synthetic_frame(rng), state, action, reward=reward, iou_before=iou, keyframe=(t == 1)
                )
                ep["states"].append(state)
                ep["actions"].append(action)
                ep["rewards"].append(reward)
                ep["ious"].append(iou)
                state, iou = action, reward
            ep["index"] = rec.end_episode(synthetic_frame(rng), state, iou)
            ep["final_state"], ep["final_iou"] = state, iou
            written.append(ep)
    return written


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """Ten image-backed episodes (2 per goal), shared read-only by a test module."""
    root = tmp_path_factory.mktemp("dough_ds") / "ds"
    written = record_synthetic(root, num_episodes=10, steps=3)
    return root, written
