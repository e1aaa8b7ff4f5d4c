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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lerobot.robots.config import RobotConfig
from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_dough.constants import DATASET_FPS, GOAL_NAMES
from lerobot_dough.envs.episode import ActionSource
from lerobot_dough.robots.episodes import RecordPlan, record_episodes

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

    def plan(self) -> RecordPlan:
        """The recording this config asks for."""
        return RecordPlan(
            goals=tuple(self.goals),
            num_episodes=self.num_episodes,
            max_steps=self.max_steps,
            iou_target=self.iou_target,
            reset_each_episode=self.reset_each_episode,
            seed=self.seed,
            source_code=SOURCE_OF[self.source],
            source_kind=self.source,
            player_id=self.player_id,
        )


def make_source(cfg: RecordConfig, rng: np.random.Generator) -> ActionSource:
    """The ``--source`` of ``cfg`` (``lerobot_dough.sources``)."""
    if cfg.source == "random":
        from lerobot_dough.sources.random import UniformRandom

        return UniformRandom(rng)
    if cfg.source == "scripted":
        from lerobot_dough.sources.player import ScriptedPlayer

        return ScriptedPlayer(rng, max_steps=cfg.max_steps)
    if cfg.source == "teleop":
        from lerobot_dough.sources.teleop import Teleoperator

        assert cfg.teleop is not None
        return Teleoperator(cfg.teleop)
    from lerobot_dough.sources.checkpoint import Checkpoint

    assert cfg.policy_path is not None
    return Checkpoint(cfg.policy_path, device=None)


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
            record_episodes(robot, source, cfg.plan(), recorder)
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
