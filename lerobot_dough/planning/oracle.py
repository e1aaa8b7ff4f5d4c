"""The simulator oracle: model-predictive control with the simulator itself as the model.

At every decision the oracle reads an exact copy of the evaluated cell's state (``DoughCell.snapshot``), tries
the CEM's candidate action sequences on copies of it in a planning cell of its own (one
:class:`~lerobot_dough.sim.BatchedDoughCell` environment per candidate, restored from the copy), scores each
sequence by the IoU of the rendered outcome against the goal (``planning.objective``) and returns the first
action of the best one. The evaluated cell is only read: it moves by the actions the oracle returns and nothing
else. The simulator is deterministic given its state (the copy holds the random generators too), so the outcome
of the chosen first action is exactly the one the planner saw.

Receding horizon: the plan never reaches past the episode's end (the last decision looks one step ahead, so the
last state is the best the budget finds), the previous plan, shifted by one step, seeds the next search, and
"hold still" is always among the candidates. The oracle knows the task (its start state and goal come from the
simulator), so its rows are a ceiling, like the reference script's, not a competitor.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lerobot_dough.envs.episode import Observation
from lerobot_dough.envs.sim_cell import render_policy_camera
from lerobot_dough.planning.cem import CEMConfig
from lerobot_dough.planning.receding import RecedingHorizon
from lerobot_dough.sim import BatchedDoughCell, CellConfig, DoughCell
from lerobot_dough.sim.cell import CellState

#: Default search budget: 24 candidates x 3 steps x 2 iterations, elites a quarter of the candidates (sized for
#: 2 evaluation workers on 2 CPU cores; docs/planning.md has the time a decision takes).
ORACLE_BUDGET = CEMConfig(candidates=24, horizon=3, iterations=2, elites=6)


class SimulatorOracle:
    """An action source that plans on copies of the simulator's state.

    It peeks: the observation must carry the simulator (``Observation.simulator``: the evaluated cell's
    ``CellConfig`` and a callable returning a copy of its current ``CellState``), which only the simulated env
    hands out. Its planning cell is built on first use and kept while the physics stay the same.
    """

    def __init__(
        self, name: str = "oracle", config: CEMConfig | None = None, seed: int = 0, min_gain: float = 0.0
    ) -> None:
        self.name = name
        self.config = (config or ORACLE_BUDGET).validate()
        self._seed = seed
        self._cell_config: CellConfig | None = None
        self._cell: BatchedDoughCell | None = None
        self._receding = RecedingHorizon(self.config, min_gain)
        self._rng = np.random.default_rng(seed)
        self._single: DoughCell | None = None

    def _planning_cell(self, config: CellConfig) -> BatchedDoughCell:
        """One planning env per candidate, on ``config``'s physics."""
        if self._cell is None or self._cell_config != config:
            self._cell = BatchedDoughCell(self.config.candidates, replace(config))
            self._cell_config = config
        return self._cell

    def reset(self) -> None:
        self._receding.reset()
        self._rng = np.random.default_rng(self._seed)

    def act(self, observation: Observation) -> np.ndarray:
        view = observation.simulator
        if view is None:
            raise RuntimeError(
                "the oracle plans on the simulator's state, which only the simulated env hands out "
                "(it runs in the simulator only, not on a robot or in the game)"
            )
        cell = self._planning_cell(view.config)
        state = view.snapshot()
        goal = np.asarray(observation.goal, dtype=np.float32)
        current = np.asarray(state.gripper, dtype=np.float64)
        return self._receding.decide(
            observation.task, current, goal, lambda seqs: self.simulate(state, seqs, cell), self._rng
        )

    def close(self) -> None:
        pass

    @property
    def last_plan(self) -> np.ndarray | None:
        """The last decision's best sequence, (horizon, 4); its first action is what :meth:`act` returned."""
        return self._receding.plan

    @property
    def last_score(self) -> float | None:
        """The objective (``planning.objective.outcome_score``) of :attr:`last_plan`'s outcome."""
        return self._receding.last_score

    def score(self, observation: Observation, sequence: np.ndarray) -> float:
        """The objective of one (horizon, 4) sequence played from the observation's simulator state, on a
        single-env copy (a corrector weighing a proposal against :attr:`last_plan`)."""
        from lerobot_dough.planning.objective import outcome_score

        view = observation.simulator
        if view is None:
            raise RuntimeError(
                "the oracle scores sequences on the simulator's state; this observation has none"
            )
        if self._single is None or self._single.cfg != view.config:
            self._single = DoughCell(replace(view.config))
        self._single.restore(view.snapshot())
        for action in np.asarray(sequence, dtype=np.float64).reshape(-1, 4):
            self._single.step(action)
        return outcome_score(render_policy_camera(self._single), np.asarray(observation.goal, np.float32))

    @property
    def last_outcome(self) -> np.ndarray | None:
        """The simulated camera image at the end of the last decision's chosen sequence."""
        return self._receding.last_outcome

    def simulate(
        self, state: CellState, sequences: np.ndarray, cell: BatchedDoughCell | None = None
    ) -> np.ndarray:
        """Each (horizon, 4) sequence played from ``state`` in its own planning env: the camera images of the
        outcomes, (n, 128, 128, 3) uint8, through the env's own render path (``render_policy_camera``)."""
        cell = cell if cell is not None else self._cell
        if cell is None:
            raise RuntimeError("no planning cell yet: the oracle builds it at its first act()")
        for env in range(len(sequences)):
            cell.restore(state, env)
        for t in range(sequences.shape[1]):
            cell.step(sequences[:, t])
        return render_policy_camera(cell)
