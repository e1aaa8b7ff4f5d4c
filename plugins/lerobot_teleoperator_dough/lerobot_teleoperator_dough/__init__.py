"""LeRobot discovers installed distributions named ``lerobot_teleoperator_*`` and imports them by name.

Importing this module registers the gamified web UI (--teleop.type=dough_game).
"""

import lerobot_dough.teleoperators  # noqa: F401
