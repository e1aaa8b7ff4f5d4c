"""Correction mode as an action source: a proposing source and a corrector that accepts or corrects each proposal
(thesis 8.1, DAgger; the game's correction mode with a person as the corrector)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from lerobot_dough.actions import as_action
from lerobot_dough.constants import ABS_ACTION_HIGH, ABS_ACTION_LOW
from lerobot_dough.envs.episode import ActionSource, Decision, Observation


class Corrector(Protocol):
    """Looks at the state and the proposal: None accepts it, an absolute action replaces it."""

    def reset(self) -> None: ...

    def correct(self, observation: Observation, proposal: np.ndarray) -> np.ndarray | None: ...


def shown_proposal(action: np.ndarray, name: str = "proposal") -> np.ndarray:
    """A proposal as a player is shown it: clipped into the absolute range (a policy's raw output may leave it),
    validated (gamma rounded) and float32, the dtype the game and the dataset store."""
    clipped = np.clip(np.asarray(action, dtype=np.float32).reshape(-1), ABS_ACTION_LOW, ABS_ACTION_HIGH)
    return as_action(clipped, name=name, in_range=True).astype(np.float32)


class SourceCorrector:
    """A source as a corrector: it acts on its own and accepts the proposal where its action is within
    ``tolerance`` of it (x, y, d; gamma equal)."""

    def __init__(self, source: ActionSource, tolerance: float = 1e-6) -> None:
        self.source = source
        self.tolerance = float(tolerance)

    def reset(self) -> None:
        self.source.reset()

    def correct(self, observation: Observation, proposal: np.ndarray) -> np.ndarray | None:
        own = shown_proposal(np.asarray(self.source.act(observation)), name=f"action of {self.source.name}")
        return None if np.allclose(own, proposal, atol=self.tolerance, rtol=0.0) else own


class Corrected:
    """``proposer`` proposes each action, ``corrector`` accepts or corrects it; :meth:`decide` says which.

    ``fresh_proposals`` resets the proposer before each proposal, as the game does: after a correction the
    proposer's own plan or action queue no longer describes the state.
    """

    def __init__(
        self, proposer: ActionSource, corrector: Corrector, *, fresh_proposals: bool = True, name: str = ""
    ) -> None:
        self.proposer = proposer
        self.corrector = corrector
        self.fresh_proposals = fresh_proposals
        self.name = name or f"{proposer.name}+correction"

    def reset(self) -> None:
        self.proposer.reset()
        self.corrector.reset()

    def decide(self, observation: Observation) -> Decision:
        if self.fresh_proposals:
            self.proposer.reset()
        proposal = shown_proposal(self.proposer.act(observation), name=f"proposal of {self.proposer.name}")
        correction = self.corrector.correct(observation, proposal)
        if correction is None:
            return Decision(proposal, proposal=proposal, intervention=False)
        return Decision(np.asarray(correction), proposal=proposal, intervention=True)

    def act(self, observation: Observation) -> np.ndarray:
        return self.decide(observation).action

    def close(self) -> None:
        self.proposer.close()
        close = getattr(self.corrector, "close", None)
        if callable(close):
            close()
