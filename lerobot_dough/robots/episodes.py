"""A LeRobot robot in the one episode loop (``envs.episode``), and recording dough-schema episodes with it.

:class:`RobotWorld` turns a connected dough robot (``ur5_robotiq``, ``dough_sim``) into a world: its camera frame
becomes the policy image, its state dict the state vector, and the IoU against the episode's goal comes from the
same reward pipeline as in simulation (``reward.compute_reward``). The robot validates each action it is sent
(its ``send_action``), the one check on this path. :func:`record_episodes` is ``lerobot-dough record``'s loop.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.envs.episode import ActionSource, Observation, WorldStep, recording, run_episode
from lerobot_dough.reward import compute_reward
from lerobot_dough.robots.features import (
    policy_image,
    robot_action_dict,
    state_from_observation,
    vector_from_robot_dict,
)

logger = logging.getLogger(__name__)


def camera_image(observation: Mapping[str, Any], camera_key: str | None = None) -> np.ndarray:
    """The camera frame of a robot observation: ``camera_key``'s, else its one (H, W, 3) array."""
    if camera_key is not None and camera_key in observation:
        return np.asarray(observation[camera_key])
    images = [v for v in observation.values() if isinstance(v, np.ndarray) and v.ndim == 3]
    if len(images) != 1:
        raise ValueError(f"expected exactly one camera image in the observation, found {len(images)}")
    return images[0]


class RobotWorld:
    """A connected robot, scored against ``goal`` (set per episode), as a world of the episode loop."""

    def __init__(self, robot: Any, goal: np.ndarray | None = None, task: str = "") -> None:
        self.robot = robot
        self.camera_key: str | None = getattr(getattr(robot, "config", None), "camera_key", None)
        self.goal = None if goal is None else np.asarray(goal, dtype=np.float32)
        self.task = task
        #: The last camera frame at display size (the start-state overlays of the robot evaluation).
        self.display: np.ndarray | None = None
        self._steps = 0

    def observe(self) -> Observation:
        """The robot's observation now; the episode's step count starts again."""
        self._steps = 0
        return self._observe()

    def step(self, action: np.ndarray | Mapping[str, float]) -> WorldStep:
        command = dict(action) if isinstance(action, Mapping) else robot_action_dict(action)
        executed = vector_from_robot_dict(self.robot.send_action(command), name="executed action")
        self._steps += 1
        return WorldStep(self._observe(), executed)

    def _observe(self) -> Observation:
        if self.goal is None:
            raise ValueError("no goal: set RobotWorld.goal before observing")
        raw = self.robot.get_observation()
        self.display = camera_image(raw, self.camera_key)
        image = policy_image(self.display, POLICY_IMAGE_SIZE)
        return Observation(
            image=image,
            state=state_from_observation(raw),
            goal=self.goal,
            task=self.task,
            iou=float(compute_reward(image, self.goal).iou),
            step=self._steps,
            raw=raw,
        )


@dataclass(frozen=True)
class RecordPlan:
    """What ``record_episodes`` records: goals in turn, one episode each (``lerobot-dough record``'s flags)."""

    goals: tuple[str, ...]
    num_episodes: int
    max_steps: int
    #: End an episode early once the IoU reaches this.
    iou_target: float
    #: Reset the dough before every episode (robots that can: the simulated cell).
    reset_each_episode: bool
    #: Seed of the goals' offsets and the simulated resets.
    seed: int
    #: The dataset's source code of every episode (``constants.SOURCE_CODES``: human, scripted, policy, ...).
    source_code: str
    #: What acted, written into each episode's metadata.
    source_kind: str
    player_id: str = ""


def record_episodes(robot: Any, source: ActionSource, plan: RecordPlan, recorder: Any) -> list[int]:
    """Record ``plan.num_episodes`` goal episodes with a connected ``robot``; returns the episode indices."""
    from lerobot_dough.reward import random_goal

    rng = np.random.default_rng(plan.seed)
    world = RobotWorld(robot)
    indices: list[int] = []
    for e in tqdm(range(plan.num_episodes), desc="episodes", unit="ep"):
        name = plan.goals[e % len(plan.goals)]
        goal, x_offset = random_goal(name, rng)
        if plan.reset_each_episode and hasattr(robot, "reset"):
            robot.reset(seed=plan.seed + e)
        if hasattr(robot, "set_goal"):
            robot.set_goal(goal)
        world.goal = np.asarray(goal, dtype=np.float32)
        start = world.observe()
        recorder.start_episode(
            name,
            goal,
            source=plan.source_code,
            player_id=plan.player_id,
            meta={"robot": robot.name, "source": plan.source_kind, "goal_x_offset": float(x_offset)},
            initial_iou=start.iou,
        )
        try:
            episode = run_episode(
                world,
                source,
                start,
                max_steps=plan.max_steps,
                until_iou=plan.iou_target,
                on_step=recording(recorder),
            )
        except BaseException:
            recorder.discard_episode()
            raise
        last = episode.last
        # Reaching the IoU target is a true end; the step limit (or the world stopping) is a time limit.
        reached = plan.iou_target is not None and last.iou is not None and last.iou >= plan.iou_target
        indices.append(recorder.end_episode(last.image, last.state, last.iou, truncated=not reached))
        logger.info("episode %d (%s): final IoU %.3f", indices[-1], name, last.iou)
    return indices
