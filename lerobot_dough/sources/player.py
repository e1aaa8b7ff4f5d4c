"""The scripted player (``dataset.demonstrator``, one sampled ``PlayerProfile``) as an action source."""

from __future__ import annotations

import numpy as np

from lerobot_dough.envs.episode import Observation


class ScriptedPlayer:
    """The simulated human of collect, acting in any world.

    It reads only what a player sees: the policy image, the goal and the gripper state, plus the running score
    (the observation's IoU) after each of its actions. Episode ends stay the caller's (an IoU target, a step
    limit), not the player's "Next goal".
    """

    def __init__(self, rng: np.random.Generator, max_steps: int | None = None, name: str = "player") -> None:
        from lerobot_dough.dataset.demonstrator import PlayerProfile, ScriptedDemonstrator

        self.name = name
        self.demonstrator = ScriptedDemonstrator(PlayerProfile.sample(rng, max_steps), rng)
        self._acted = False

    def reset(self) -> None:
        self.demonstrator.reset()
        self._acted = False

    def act(self, observation: Observation) -> np.ndarray:
        if observation.iou is None:
            raise ValueError("the scripted player reads its running score: the observation needs its IoU")
        if self._acted:  # the score its last action reached: the player's progress bookkeeping
            self.demonstrator.wants_next_goal(observation.iou)
        self._acted = True
        goal = np.asarray(observation.goal, dtype=np.float32)
        return self.demonstrator.next_action(observation.image, goal, observation.state).action

    def close(self) -> None:
        pass
