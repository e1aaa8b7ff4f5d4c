"""LeRobot discovers installed distributions named ``lerobot_policy_*`` and imports them by name.

Importing this module registers the IQL policy (--policy.type=iql).
"""

import lerobot_dough.policies.iql  # noqa: F401
