"""``lerobot-dough record``: drive a dough robot (sim or real) and write the dough dataset schema.

LeRobot's stock ``lerobot-record --robot.type=dough_sim`` works too, but its loop stores only observation, action
and task (no reward, no goal column). This loop stores what offline RL needs, through ``DoughRecorder``: the
policy-size image, the absolute state, the goal, the absolute action actually sent, ``next.reward`` = IoU of the
next image with the goal, and a terminal frame per episode. IoU is computed from the camera image with
``lerobot_dough.reward`` for every robot, so sim and real go through the same code.

Action sources (``--source``): ``random`` (uniform actions), ``scripted`` (the dataset's scripted player,
``lerobot_dough.dataset.demonstrator``, on the image-derived dough mask: what ``lerobot-dough collect`` plays),
``teleop`` (any LeRobot teleoperator, e.g. ``--teleop.type=dough_game``) and ``policy`` (a LeRobot checkpoint
``--policy_path=.../pretrained_model``, run by ``lerobot_dough.policies.runner``: absolute actions). Episodes follow the game: the goals of ``--goals`` in order, one episode each, x offset randomised.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from lerobot.robots.config import RobotConfig
from lerobot.teleoperators.config import TeleoperatorConfig
from tqdm import tqdm

from lerobot_dough.actions import action_to_dict, as_action
from lerobot_dough.constants import (
    DATASET_FPS,
    GOAL_NAMES,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    TABLE_ROW_FRACTION,
)
from lerobot_dough.robots.features import policy_image, state_from_observation, vector_from_robot_dict

logger = logging.getLogger(__name__)

SOURCES = ("random", "scripted", "teleop", "policy")
#: Source codes of the dough schema for each action source.
SOURCE_OF: dict[str, str] = {
    "random": "scripted",
    "scripted": "scripted",
    "teleop": "human",
    "policy": "policy",
}


@dataclass
class RecordConfig:
    """Record dough-schema episodes from a robot (``--robot.type=dough_sim`` or ``ur5_robotiq``)."""

    # The robot recorded from: --robot.type=dough_sim | ur5_robotiq (and --robot.* for its settings).
    robot: RobotConfig
    # Repo id of the dataset written; an existing dataset at --root is resumed.
    repo_id: str = "local/dough_robot"
    # Dataset folder; None = $HF_LEROBOT_HOME/<repo_id>.
    root: Path | None = None
    # Action source: random | scripted | teleop | policy.
    source: str = "random"
    # Teleoperator for --source=teleop (e.g. --teleop.type=dough_game).
    teleop: TeleoperatorConfig | None = None
    # Policy checkpoint folder for --source=policy (a LeRobot pretrained_model directory).
    policy_path: Path | None = None
    # Episodes to record (goals cycle through `goals`).
    num_episodes: int = 5
    # Transitions per episode at most.
    max_steps: int = 20
    # Goals of the episodes, in turn: some of block | dent | split | smooth | snail.
    goals: list[str] = field(default_factory=lambda: list(GOAL_NAMES))
    # End an episode early once the IoU reaches this.
    iou_target: float = 0.9
    # Reset the dough before every episode (simulated cell only; a real cell keeps its dough, like the game).
    reset_each_episode: bool = False
    # Seed of the goals' offsets, the simulated resets and the random / scripted actions.
    seed: int = 0
    # Frame rate stored in the dataset's metadata.
    fps: int = DATASET_FPS
    # Store the camera frames as videos (false: as images in the data files).
    use_videos: bool = False
    # Player id stored with every episode (e.g. who teleoperated).
    player_id: str = ""
    # Push the dataset to the Hugging Face Hub when done (repo id, offline mode and token are checked first,
    # before the robot is connected).
    push_to_hub: bool = False
    # Make the pushed Hub dataset private.
    private: bool = False

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")
        if self.source == "teleop" and self.teleop is None:
            raise ValueError("--source=teleop needs --teleop.type=... (e.g. dough_game)")
        if self.source == "policy" and self.policy_path is None:
            raise ValueError("--source=policy needs --policy_path=<checkpoint>/pretrained_model")
        unknown = [g for g in self.goals if g not in GOAL_NAMES]
        if unknown or not self.goals:
            raise ValueError(f"goals must be a non-empty list of {list(GOAL_NAMES)}, got {self.goals}")
        if self.num_episodes < 1 or self.max_steps < 1:
            raise ValueError("num_episodes and max_steps must be >= 1")


# --- action sources ---------------------------------------------------------------------------------------------
class ActionSource(Protocol):
    """Absolute actions for a robot observation, the episode's goal and the observation's IoU with it (the loop
    computes it once for the dataset; the scripted player reads it as its score)."""

    def reset(self) -> None: ...  # a new episode (goal) starts
    def __call__(self, observation: Mapping[str, Any], goal: np.ndarray, iou: float) -> np.ndarray: ...
    def close(self) -> None: ...


class RandomSource:
    """Uniform random absolute actions over the reachable image area (above the table line)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def reset(self) -> None:
        pass

    def __call__(self, observation: Mapping[str, Any], goal: np.ndarray, iou: float) -> np.ndarray:
        r = self.rng
        return np.array(
            [r.uniform(0.1, 0.9), r.uniform(0.25, TABLE_ROW_FRACTION), r.choice([-1, 0, 1]), r.uniform(0, 1)]
        )

    def close(self) -> None:
        pass


class ScriptedSource:
    """The dataset's scripted player (``ScriptedDemonstrator``, one sampled ``PlayerProfile``) on a robot.

    It reads only what a player sees: the policy image, the goal and the gripper state, plus the running score
    (the IoU of the image with the goal) after each of its actions. Episode ends stay the command's
    (``--iou_target``, ``--max_steps``), not the player's "Next goal".
    """

    def __init__(self, rng: np.random.Generator, max_steps: int | None = None) -> None:
        from lerobot_dough.dataset.demonstrator import PlayerProfile, ScriptedDemonstrator

        self.demonstrator = ScriptedDemonstrator(PlayerProfile.sample(rng, max_steps), rng)
        self._acted = False

    def reset(self) -> None:
        self.demonstrator.reset()
        self._acted = False

    def __call__(self, observation: Mapping[str, Any], goal: np.ndarray, iou: float) -> np.ndarray:
        image = policy_image(_camera_image(observation))
        goal = np.asarray(goal, dtype=np.float32)
        if self._acted:  # the score its last action reached: the player's progress bookkeeping
            self.demonstrator.wants_next_goal(iou)
        self._acted = True
        planned = self.demonstrator.next_action(image, goal, state_from_observation(observation))
        return as_action(planned.action)

    def close(self) -> None:
        pass


class TeleopSource:
    """A LeRobot teleoperator: shows it the observation (send_feedback), then takes its action."""

    def __init__(self, config: TeleoperatorConfig) -> None:
        from lerobot.teleoperators.utils import make_teleoperator_from_config

        self.teleop = make_teleoperator_from_config(config)
        self.teleop.connect()

    def reset(self) -> None:
        pass

    def __call__(self, observation: Mapping[str, Any], goal: np.ndarray, iou: float) -> np.ndarray:
        if self.teleop.feedback_features:
            self.teleop.send_feedback(dict(observation))
        return vector_from_robot_dict(self.teleop.get_action())

    def close(self) -> None:
        if self.teleop.is_connected:
            self.teleop.disconnect()


class PolicySource:
    """A LeRobot policy checkpoint (``PolicyRunner``) fed the robot's observation under the dough keys."""

    def __init__(self, path: Path, device: str | None = None) -> None:
        from lerobot_dough.policies.runner import PolicyRunner

        self.runner = PolicyRunner.from_checkpoint(path, device=device)

    def reset(self) -> None:
        self.runner.reset()

    def __call__(self, observation: Mapping[str, Any], goal: np.ndarray, iou: float) -> np.ndarray:
        inputs = {
            OBS_IMAGE: policy_image(_camera_image(observation)),
            OBS_STATE: state_from_observation(observation),
            OBS_GOAL: np.asarray(goal, dtype=np.float32),
        }
        return self.runner.act(inputs)

    def close(self) -> None:
        pass


def _camera_image(observation: Mapping[str, Any]) -> np.ndarray:
    images = [v for v in observation.values() if isinstance(v, np.ndarray) and v.ndim == 3]
    if len(images) != 1:
        raise ValueError(f"expected exactly one camera image in the observation, found {len(images)}")
    return images[0]


def make_source(cfg: RecordConfig, rng: np.random.Generator) -> ActionSource:
    if cfg.source == "random":
        return RandomSource(rng)
    if cfg.source == "scripted":
        return ScriptedSource(rng, max_steps=cfg.max_steps)
    if cfg.source == "teleop":
        assert cfg.teleop is not None
        return TeleopSource(cfg.teleop)
    assert cfg.policy_path is not None
    return PolicySource(cfg.policy_path)


# --- the loop ---------------------------------------------------------------------------------------------------
def record_episodes(robot: Any, source: ActionSource, cfg: RecordConfig, recorder: Any) -> list[int]:
    """Record ``cfg.num_episodes`` goal episodes with a connected ``robot``; returns the episode indices."""
    from lerobot_dough.reward import compute_reward, random_goal

    rng = np.random.default_rng(cfg.seed)
    indices: list[int] = []
    for e in tqdm(range(cfg.num_episodes), desc="episodes", unit="ep"):
        name = cfg.goals[e % len(cfg.goals)]
        goal, x_offset = random_goal(name, rng)
        if cfg.reset_each_episode and hasattr(robot, "reset"):
            robot.reset(seed=cfg.seed + e)
        if hasattr(robot, "set_goal"):
            robot.set_goal(goal)
        source.reset()
        obs = robot.get_observation()
        image = policy_image(_camera_image(obs), POLICY_IMAGE_SIZE)
        iou = float(compute_reward(image, goal).iou)
        recorder.start_episode(
            name,
            goal,
            source=SOURCE_OF[cfg.source],
            player_id=cfg.player_id,
            meta={"robot": robot.name, "source": cfg.source, "goal_x_offset": float(x_offset)},
            initial_iou=iou,
        )
        try:
            for _ in range(cfg.max_steps):
                state = state_from_observation(obs)
                action = source(obs, goal, iou)
                sent = vector_from_robot_dict(robot.send_action(action_to_dict(action)))
                obs = robot.get_observation()
                next_image = policy_image(_camera_image(obs), POLICY_IMAGE_SIZE)
                next_iou = float(compute_reward(next_image, goal).iou)
                recorder.add_transition(
                    image, state, sent.astype(np.float32), reward=next_iou, iou_before=iou
                )
                image, iou = next_image, next_iou
                if iou >= cfg.iou_target:
                    break
        except BaseException:
            recorder.discard_episode()
            raise
        indices.append(recorder.end_episode(image, state_from_observation(obs), iou))
        logger.info("episode %d (%s): final IoU %.3f", indices[-1], name, iou)
    return indices


def record(cfg: RecordConfig) -> Path:
    """Connect the robot, record, disconnect; returns the dataset folder."""
    from lerobot.robots.utils import make_robot_from_config
    from lerobot.utils.constants import HF_LEROBOT_HOME

    from lerobot_dough.dataset.hub import check_hub_push
    from lerobot_dough.dataset.recorder import DoughRecorder

    if cfg.push_to_hub:
        check_hub_push(cfg.repo_id)  # before the robot moves, not after the recording
    root = Path(cfg.root) if cfg.root is not None else HF_LEROBOT_HOME / cfg.repo_id
    robot = make_robot_from_config(cfg.robot)
    source = make_source(cfg, np.random.default_rng(cfg.seed + 1))
    try:
        robot.connect()
        with DoughRecorder.create(
            cfg.repo_id, root, fps=cfg.fps, use_videos=cfg.use_videos, robot_type=robot.name
        ) as recorder:
            record_episodes(robot, source, cfg, recorder)
            logger.info("dataset at %s: %d episodes", root, recorder.num_episodes)
        from lerobot.datasets import LeRobotDataset

        from lerobot_dough.dataset.hub import push_dough_dataset, write_dataset_card

        dataset = LeRobotDataset(cfg.repo_id, root=root)
        if cfg.push_to_hub:
            push_dough_dataset(dataset, private=cfg.private)  # writes the card too
        else:
            write_dataset_card(dataset)
    finally:
        source.close()
        if robot.is_connected:
            robot.disconnect()
    return root


def main(argv: list[str] | None = None) -> None:
    import lerobot_dough.robots
    from lerobot_dough.utils.cli import run_command

    try:
        import lerobot_dough.teleoperators  # noqa: F401  (registers dough_game, when installed)
    except ImportError:
        logger.debug("dough teleoperators not importable")
    run_command(RecordConfig, record, argv)


if __name__ == "__main__":
    main()
