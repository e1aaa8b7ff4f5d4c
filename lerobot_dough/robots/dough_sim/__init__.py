"""The simulated dough cell as a LeRobot robot (``--robot.type=dough_sim``)."""

from lerobot_dough.robots.dough_sim.config_dough_sim import DoughSimConfig
from lerobot_dough.robots.dough_sim.dough_sim import DoughSim

__all__ = ["DoughSim", "DoughSimConfig"]
