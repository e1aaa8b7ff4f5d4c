"""Reference controllers: model-predictive control with CEM over <x, y, gamma, d> (docs/planning.md).

``SimulatorOracle`` plans on copies of the simulator's state, ``WorldModelPlanner`` on U_theta's predicted
images; both score outcomes by the IoU reward against the goal and run in ``lerobot-dough evaluate``.
"""

from lerobot_dough.planning.cem import CEM, CEMConfig, PlanResult, planning_bounds
from lerobot_dough.planning.objective import outcome_score, outcome_scores

__all__ = ["CEM", "CEMConfig", "PlanResult", "outcome_score", "outcome_scores", "planning_bounds"]
