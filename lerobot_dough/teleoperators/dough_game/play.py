"""``lerobot-dough play``: start the gamified web UI on the simulated cell (default) or a robot, and record.

    lerobot-dough play                                     # simulated cell, http://127.0.0.1:8765/
    lerobot-dough play --robot.type=ur5_robotiq --robot.host=...   # the real cell
    lerobot-dough play --policy_path=outputs/train/iql/checkpoints/last/pretrained_model   # correction mode
    lerobot-dough play --host=0.0.0.0 --token=<secret>      # reachable from other machines (token required)

Every click is recorded into the dough dataset at ``--root`` (one episode per goal; crash-safe); when the game
stops, the dataset card is written to the folder's ``README.md``.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot.robots.config import RobotConfig

from lerobot_dough.teleoperators.dough_game.config import ServerSettings

logger = logging.getLogger(__name__)


@dataclass(kw_only=True)
class PlayConfig(ServerSettings):
    #: A LeRobot robot config (``--robot.type=dough_sim`` or ``ur5_robotiq``); none: the simulated cell in-process.
    robot: RobotConfig | None = None
    #: Dataset the session is recorded into.
    repo_id: str = "local/dough_game"
    #: Folder of that dataset (an existing one is appended to).
    root: Path = Path("outputs/dough_game/dataset")
    #: Record the played episodes into the dataset (false: play without recording).
    record: bool = True
    #: A LeRobot policy checkpoint, or the world-model planner as wm_mpc:MODELS_DIR (docs/planning.md): enables
    #: correction mode (the policy proposes, the player corrects).
    policy_path: Path | None = None
    #: Seed of the goal offsets and of the simulated dough.
    seed: int = 0


def build_backend(cfg: PlayConfig) -> Any:
    from lerobot_dough.teleoperators.dough_game.backend import RobotBackend, SimCellBackend

    if cfg.robot is None:
        return SimCellBackend(seed=cfg.seed)
    from lerobot.robots.utils import make_robot_from_config

    return RobotBackend(make_robot_from_config(cfg.robot))


def build_game(cfg: PlayConfig, backend: Any = None, proposer: Any = None) -> tuple[Any, Any]:
    """The controller of ``cfg`` (and its recorder, or None): shared by ``play``, tests and benchmarks."""
    from lerobot_dough.teleoperators.dough_game.game import GameController
    from lerobot_dough.teleoperators.dough_game.store import GameStore

    recorder = None
    if cfg.record:
        from lerobot_dough.dataset.recorder import DoughRecorder

        recorder = DoughRecorder.create(cfg.repo_id, cfg.root)
    if proposer is None and cfg.policy_path is not None:
        from lerobot_dough.sources.factory import make_proposer

        proposer = make_proposer(cfg.policy_path)
    game = GameController(
        backend if backend is not None else build_backend(cfg),
        GameStore(cfg.db_path),
        recorder=recorder,
        proposer=proposer,
        seed=cfg.seed,
    )
    return game, recorder


def play(cfg: PlayConfig) -> None:
    from lerobot.utils.import_utils import register_third_party_plugins

    from lerobot_dough.teleoperators.dough_game.server import GameServer

    register_third_party_plugins()
    cfg.validate()
    game, recorder = build_game(cfg)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with GameServer(game, cfg) as server:
            suffix = f"?token={cfg.token}" if cfg.token else ""
            print(f"The dough game is running: open {server.url}{suffix} (Ctrl+C to stop)", flush=True)
            stop.wait()
    finally:
        with contextlib.suppress(Exception):
            game.backend.disconnect()
        if recorder is not None:
            recorder.close()
            logger.info("dataset at %s holds %d episodes", cfg.root, recorder.num_episodes)
            if recorder.num_episodes:
                _write_card(cfg)


def _write_card(cfg: PlayConfig) -> None:
    """The dataset card in the folder's README.md; a failure is logged, not raised (the episodes are safe)."""
    from lerobot.datasets import LeRobotDataset

    from lerobot_dough.dataset.hub import write_dataset_card

    try:
        write_dataset_card(LeRobotDataset(cfg.repo_id, root=cfg.root))
    except Exception as err:  # cleanup after the server stopped: must not hide why it stopped
        logger.warning("could not write the dataset card of %s: %s", cfg.root, err)
