"""Policies for dough shaping (LeRobot plug-ins).

Importing this package registers them with LeRobot (``--policy.type=iql``), so that ``get_policy_class("iql")``,
``PreTrainedConfig.from_pretrained`` and ``make_pre_post_processors`` work in a plain script.
"""

import lerobot_dough.policies.iql  # noqa: F401
