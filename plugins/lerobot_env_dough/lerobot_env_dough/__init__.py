"""LeRobot discovers installed distributions named ``lerobot_env_*`` and imports them by name.

Importing this module registers the simulated dough cell (--env.type=dough).
"""

import lerobot_dough.envs  # noqa: F401
