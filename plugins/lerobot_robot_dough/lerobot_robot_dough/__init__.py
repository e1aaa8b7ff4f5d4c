"""LeRobot discovers installed distributions named ``lerobot_robot_*`` and imports them by name.

Importing this module registers the UR5 + Robotiq robot and the simulated cell (--robot.type=ur5_robotiq | dough_sim).
"""

import lerobot_dough.robots  # noqa: F401
