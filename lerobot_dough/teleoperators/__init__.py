"""LeRobot teleoperators of lerobot-dough.

Importing this package registers ``--teleop.type=dough_game`` (the gamified web UI). The heavy parts (web
server, simulator) are imported only when the teleoperator is built, so plug-in discovery stays fast.
"""

from lerobot_dough.teleoperators.dough_game.config import DoughGameConfig

__all__ = ["DoughGameConfig"]
