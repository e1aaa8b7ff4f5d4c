"""lerobot-dough: learned robotic dough shaping as LeRobot extensions."""

__version__ = "0.1.0"

import os as _os

if _os.environ.get("LEROBOT_DOUGH_QUIET") == "1":  # a worker of a lerobot-dough command: see utils/console.py
    from lerobot_dough.utils.console import quiet_worker

    quiet_worker()
