"""Goal-conditioned IQL as a LeRobot policy: ``--policy.type=iql``.

Importing this package registers ``IQLConfig`` under "iql" and the IQL processor steps, which is all LeRobot
needs (the processor module also registers the relative-action steps it uses): it finds ``IQLPolicy`` in
``modeling_iql`` and ``make_iql_pre_post_processors`` in ``processor_iql`` by naming convention
(lerobot/policies/factory.py). The modeling module is imported lazily.

This package is what ``lerobot-eval`` and ``lerobot-train`` load: the config, the model (with its model card,
written by ``save_pretrained``), the processors (with the relief step) and the encoder. The fast trainer and
the encoder's pre-training are in ``lerobot_dough.training``.
"""

from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.processor_iql import make_iql_pre_post_processors

__all__ = ["IQLConfig", "make_iql_pre_post_processors"]
