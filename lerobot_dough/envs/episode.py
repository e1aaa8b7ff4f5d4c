"""One episode loop for every action source and every cell: the simulated env, a LeRobot robot, the game.

- :class:`Observation` is the one observation adapter: the policy image, the absolute state and the goal (plus
  the task, the IoU and, for sources that peek, the simulator). The env keys (``constants.ENV_*``, what
  ``lerobot-eval`` feeds a policy) and the dataset keys (``constants.OBS_*``, what the recorder, the robots and
  the game hand out) are two views of it (:meth:`Observation.env`, :meth:`Observation.inputs`).
- :class:`ActionSource` is the one interface that produces an action: ``reset()`` when an episode (or, in
  correction mode, a fresh decision) starts, ``act(observation)`` -> an absolute action <x, y, gamma, d>,
  ``close()``. Checkpoints, planners, the scripted player, teleoperators, correctors, pi_random and the tasks'
  reference scripts implement it (``lerobot_dough.sources``; :class:`ReferenceScript` here).
- A world is what the loop acts on: ``step(action) -> WorldStep`` (the observation after it, the action as the
  cell executed it, whether the episode is over). :class:`EnvWorld` wraps a ``DoughEnv``,
  ``robots.episodes.RobotWorld`` a LeRobot robot.
- :func:`run_episode` is the loop: the source decides, the world steps, a hook sees each :class:`Transition`
  (GIF frames, the recorder), until the horizon, the world's end of episode or an IoU target.

The loop validates nothing itself: an action is checked once, where it enters the cell (``DoughCell.step``) or
the robot (its ``send_action``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lerobot_dough.constants import ENV_GOAL, ENV_PIXELS, ENV_STATE, OBS_GOAL, OBS_IMAGE, OBS_STATE
from lerobot_dough.envs.task_variants import get_task, is_task_id
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.sim import CellConfig
from lerobot_dough.sim.cell import CellState


@dataclass(frozen=True)
class SimulatorView:
    """Read access to a simulated cell's exact state: more than a player sees. Sources that use it (the oracle)
    are ceilings, or correctors that peek; on a robot or in the game there is none."""

    config: CellConfig
    snapshot: Callable[[], CellState]


@dataclass(frozen=True)
class Observation:
    """What a source decides from: s_t as the policy camera, the gripper and the goal show it."""

    #: The policy image (``POLICY_IMAGE_SIZE`` square, HWC uint8).
    image: np.ndarray
    #: The absolute gripper state <x, y, gamma, d> (float32).
    state: np.ndarray
    #: The goal relief (``GOAL_WIDTH``, float32).
    goal: np.ndarray
    #: The evaluation task id ("" for a goal outside the evaluation tasks: recording, the game).
    task: str = ""
    #: IoU of the image with the goal (the player's running score); None where nobody computed it.
    iou: float | None = None
    #: Actions executed in this episode so far.
    step: int = 0
    #: The robot's own observation dict (what a teleoperator is shown), None in the simulated env.
    raw: Mapping[str, Any] | None = field(default=None, repr=False)
    #: The simulator's exact state, where there is one (the env); see :class:`SimulatorView`.
    simulator: SimulatorView | None = field(default=None, repr=False)

    @classmethod
    def from_env(cls, observation: Mapping[str, np.ndarray], **fields: Any) -> Observation:
        """A ``DoughEnv`` observation (the env keys), arrays kept as the env returned them."""
        return cls(
            image=observation[ENV_PIXELS], state=observation[ENV_STATE], goal=observation[ENV_GOAL], **fields
        )

    @classmethod
    def from_inputs(cls, inputs: Mapping[str, np.ndarray], **fields: Any) -> Observation:
        """Policy inputs under the dataset keys (``observation.image``, ``.state``, ``.goal``)."""
        return cls(
            image=np.asarray(inputs[OBS_IMAGE], dtype=np.uint8),
            state=np.asarray(inputs[OBS_STATE], dtype=np.float32),
            goal=np.asarray(inputs[OBS_GOAL], dtype=np.float32),
            **fields,
        )

    def env(self) -> dict[str, np.ndarray]:
        """The env keys (``pixels``, ``agent_pos``, ``environment_state``), as ``lerobot-eval`` hands them on."""
        return {ENV_PIXELS: self.image, ENV_STATE: self.state, ENV_GOAL: self.goal}

    def inputs(self) -> dict[str, np.ndarray]:
        """The dataset keys (``observation.image``, ``observation.state``, ``observation.goal``)."""
        return {OBS_IMAGE: self.image, OBS_STATE: self.state, OBS_GOAL: self.goal}


class ActionSource(Protocol):
    """Anything that acts: absolute actions <x, y, gamma, d> from observations (see the module docstring)."""

    name: str

    def reset(self) -> None: ...

    def act(self, observation: Observation) -> np.ndarray: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Decision:
    """One decision of a source: the action to execute and, in correction mode, what was proposed."""

    action: np.ndarray
    #: The proposing source's action (None: nothing was proposed, the source acted on its own).
    proposal: np.ndarray | None = None
    #: Whether ``action`` is a correction of the proposal (the dataset's ``correction`` / ``intervention``).
    intervention: bool = False


def decide(source: ActionSource, observation: Observation) -> Decision:
    """The source's decision: a correcting source's own :class:`Decision` (its ``decide``), else its action."""
    own = getattr(source, "decide", None)
    return own(observation) if callable(own) else Decision(source.act(observation))


@dataclass(frozen=True)
class WorldStep:
    """What a world shows after one action."""

    observation: Observation
    #: The absolute action as the cell or robot executed it (clamped to its workspace).
    executed: np.ndarray
    #: The episode is over (the env's truncation); the loop's own limits come on top.
    done: bool = False
    info: Mapping[str, Any] = field(default_factory=dict, repr=False)


class World(Protocol):
    def step(self, action: np.ndarray) -> WorldStep: ...


@dataclass(frozen=True)
class Transition:
    """s_t, the decision, and what it led to."""

    before: Observation
    decision: Decision
    after: WorldStep


@dataclass
class Episode:
    """One episode as the loop ran it: the IoU of every state (s_0 first) and each decision's wall time."""

    ious: list[float]
    decision_seconds: list[float]
    #: Whether each executed action was a correction (all False without a corrector).
    interventions: list[bool]
    #: The last state.
    last: Observation

    @property
    def steps(self) -> int:
        return len(self.decision_seconds)


def run_episode(
    world: World,
    source: ActionSource,
    start: Observation,
    *,
    max_steps: int,
    until_iou: float | None = None,
    on_step: Callable[[Transition], None] | None = None,
) -> Episode:
    """Reset ``source`` and let it act from ``start`` for at most ``max_steps`` actions, or until the world ends
    the episode, or until the IoU reaches ``until_iou``. ``on_step`` sees every transition as it happens."""
    source.reset()
    obs = start
    ious: list[float] = [start.iou]  # type: ignore[list-item]
    seconds: list[float] = []
    interventions: list[bool] = []
    for _ in range(max_steps):
        t0 = time.perf_counter()
        decision = decide(source, obs)
        seconds.append(time.perf_counter() - t0)
        after = world.step(decision.action)
        if on_step is not None:
            on_step(Transition(obs, decision, after))
        interventions.append(decision.intervention)
        obs = after.observation
        ious.append(obs.iou)  # type: ignore[arg-type]
        if after.done or (until_iou is not None and obs.iou is not None and obs.iou >= until_iou):
            break
    return Episode(ious=ious, decision_seconds=seconds, interventions=interventions, last=obs)


def recording(recorder: Any) -> Callable[[Transition], None]:
    """An ``on_step`` hook that writes each transition to a ``dataset.DoughRecorder`` episode: s_t's image and
    state, the action as executed, IoU(s_{t+1}) as the reward, and whether it was a correction."""

    def add(t: Transition) -> None:
        recorder.add_transition(
            t.before.image,
            t.before.state,
            t.after.executed.astype(np.float32),
            reward=t.after.observation.iou,
            iou_before=t.before.iou,
            correction=t.decision.intervention,
        )

    return add


class EnvWorld:
    """A ``DoughEnv`` (absolute actions) as a world: its observations with their task, IoU and simulator."""

    def __init__(self, env: Any) -> None:
        if getattr(env, "action_mode", "absolute") != "absolute":
            raise ValueError(
                "the episode loop speaks absolute actions: make the env with action_mode='absolute'"
            )
        self.env = env

    def reset(self, seed: int | None = None) -> Observation:
        obs, info = self.env.reset(seed=seed)
        return self._observation(obs, info)

    def step(self, action: np.ndarray) -> WorldStep:
        obs, _reward, terminated, truncated, info = self.env.step(action)
        executed = np.asarray(info.get("executed_action", action), dtype=np.float64)
        return WorldStep(self._observation(obs, info), executed, bool(terminated or truncated), info)

    def _observation(self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> Observation:
        cell = self.env.cell
        return Observation.from_env(
            obs,
            task=self.env.task,
            iou=float(info["iou"]),
            step=int(info["step"]),
            simulator=SimulatorView(cell.cfg, cell.snapshot),
        )


class ReferenceScript:
    """The evaluation task's reference script (``EvalTask.script``), then holding still: it knows the task, so
    its rows are a reference, not a competitor."""

    def __init__(self, name: str = "scripted") -> None:
        self.name = name
        self._step = 0

    def reset(self) -> None:
        self._step = 0

    def act(self, observation: Observation) -> np.ndarray:
        if not is_task_id(observation.task):
            raise ValueError(
                f"the scripted policy knows the evaluation tasks {sorted(EVAL_TASKS)} and their held-out "
                f"variants, not {observation.task!r}"
            )
        script = get_task(observation.task).script
        self._step += 1
        if self._step <= len(script):
            return np.asarray(script[self._step - 1], dtype=np.float32)
        return np.asarray(observation.state, dtype=np.float32)  # hold

    def close(self) -> None:
        pass
