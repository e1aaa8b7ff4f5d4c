"""Configuration of the simulated cell as a LeRobot robot (``--robot.type=dough_sim``)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig

from lerobot_dough.robots.features import CAMERA_KEY


@RobotConfig.register_subclass("dough_sim")
@dataclass(kw_only=True)
class DoughSimConfig(RobotConfig):
    # Name of this robot (LeRobot names a calibration file after it; the simulated cell needs none).
    id: str | None = "default"
    # Simulator fidelity preset of lerobot_dough.sim.CellConfig: fast | default | high.
    fidelity: str = "default"
    # Warp device of the simulator ("cpu", "cuda", "cuda:0", ...).
    device: str = "cpu"
    # Seed of the cell (dough sampling, appearance randomisation); None = random.
    seed: int | None = 0
    # Seeded appearance randomisation (lighting, colours) at every reset, like a real camera.
    randomize_appearance: bool = False
    # Std of additive Gaussian camera-pixel noise in 8-bit grey levels (0 = off).
    camera_noise_std: float = 0.0
    # Observation key of the camera image (same as ur5_robotiq's, so features are identical).
    camera_key: str = CAMERA_KEY
    # Start state: an evaluation task id (its dough, gripper and goal) or a goal name (its goal on the default
    # block); None = the default block, no goal.
    task: str | None = None
    # Sleep so that one action takes its simulated motion time (for live teleoperation); off for recording.
    realtime: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.task is not None:
            from lerobot_dough.envs.dough_env import task_goal

            task_goal(self.task)  # an unknown task fails here, naming the known ones
