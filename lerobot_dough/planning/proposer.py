"""The world-model planner as the game's correction-mode proposer (``lerobot-dough play --policy_path=wm_mpc:DIR``).

The game hands a proposer the current policy inputs under the dataset keys (policy-size image, absolute state,
goal) and takes an absolute action back. Each proposal is a fresh decision (as ``PolicyProposer`` resets its
policy): the player may have corrected the last one, so there is no plan to continue.
"""

from __future__ import annotations

import numpy as np

from lerobot_dough.constants import OBS_GOAL, OBS_IMAGE, OBS_STATE
from lerobot_dough.planning.spec import ORACLE, PlannerSpec, make_planner
from lerobot_dough.utils.errors import DoughUserError


class PlannerProposer:
    """``inputs (dataset keys) -> absolute action`` from a ``wm_mpc:MODELS_DIR[:OPTIONS]`` planner entry."""

    def __init__(self, path: str) -> None:
        if PlannerSpec.parse(path).kind == ORACLE:
            raise DoughUserError(
                "the oracle plans on the simulator's own state, which the game does not hand out: propose with "
                "wm_mpc:MODELS_DIR or a policy checkpoint"
            )
        self.planner = make_planner("wm_mpc", path)

    def __call__(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        observation = {
            "pixels": np.asarray(inputs[OBS_IMAGE], dtype=np.uint8),
            "agent_pos": np.asarray(inputs[OBS_STATE], dtype=np.float32),
            "environment_state": np.asarray(inputs[OBS_GOAL], dtype=np.float32),
        }
        self.planner.reset()  # type: ignore[attr-defined]
        # A game goal is no evaluation task: the search uses its full horizon.
        return self.planner.act(observation, task="")  # type: ignore[attr-defined]
