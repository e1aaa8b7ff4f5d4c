"""Gymnasium env of the simulated dough cell: one step = one commanded action with its motion and settling.

Observation (a ``Dict``):
    ``pixels``             (128, 128, 3) uint8 camera image (the policy image),
    ``agent_pos``          (4,) float32 absolute gripper state <x, y, gamma, d>,
    ``environment_state``  (GOAL_WIDTH,) float32 goal relief vector. LeRobot's ``preprocess_observation`` only
                           forwards these three keys; ``DoughEnvConfig.get_env_processors()`` renames it to
                           ``observation.goal``.

Actions (``action_mode``):
    ``"absolute"``  (the default, what every policy's post-processor hands out, docs/design.md) <x, y, gamma, d>
                    in [0, 1] x [0, 1] x [-1, 1] x [0, 1] (thesis 4.1.1);
    ``"relative"``  (opt-in, for gymnasium users who want the thesis's relative action space, 5.1.3)
                    <dx, dy, dgamma, dd> in [-1, 1]^4: translation and opening deltas, ``dgamma`` the cyclic
                    orientation step (``lerobot_dough.actions``).
    gamma / dgamma is continuous in the Box and rounded to {-1, 0, 1}. Components outside the Box are clipped
    to it, and a target outside the workspace (e.g. fingertips below the table) is clamped by the cell; both
    are reported as ``info["clamped"] = True``. NaN / inf or a wrong shape raise ``InvalidActionError`` (a
    ``ValueError``, from ``actions.as_vector``).

Reward: ``reward_mode="absolute"`` gives IoU(s_{t+1}) (what datasets store as ``next.reward``),
``"relative"`` the IoU change. Episodes never terminate (the thesis's policies have no stopping condition);
they are truncated after ``episode_length`` steps. ``info["is_success"]`` is IoU >= ``success_threshold``
(default 0.8, the running score most players aimed for, thesis 5.1.2).

``task`` is an evaluation task id (``EVAL_TASKS``: fixed start and goal) or a held-out variant's
(``envs.task_variants``, e.g. ``place_r@test_left``), ``goal_<name>`` for a goal shape
(random start block and random goal offset per reset; the plain goal name works too where it is not also an
evaluation task id: ``block`` and ``split``, while ``dent``, ``smooth`` and ``snail`` are evaluation tasks), or
``"free"`` (random start, no goal, reward 0). Same seed + same actions give the same images.

``render()`` returns the display image (``DISPLAY_IMAGE_HW``) with the goal line drawn over it as the game draws
it (``goal_outline=False``: the bare camera image); the observation's ``pixels`` never show the line, so the
policy sees what it was trained on. It is the frame the last observation was made from (no second render: with
camera noise on, watching an episode does not change it).
"""

from __future__ import annotations

import logging
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_dough.actions import as_vector, to_absolute_action
from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    DATASET_FPS,
    ENV_GOAL,
    ENV_PIXELS,
    ENV_STATE,
    FREE_MODE_TASK,
    GOAL_NAMES,
    GOAL_WIDTH,
    POLICY_IMAGE_SIZE,
    REL_ACTION_HIGH,
    REL_ACTION_LOW,
)
from lerobot_dough.envs.sim_cell import CellStep, SimulatedCell
from lerobot_dough.envs.task_variants import get_task, is_task_id, is_variant_id
from lerobot_dough.envs.tasks import EVAL_TASKS, EvalTask
from lerobot_dough.reward.goals import draw_goal_line, make_goal, random_goal
from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout

logger = logging.getLogger(__name__)

#: IoU at or above which an episode counts as solved (``info["is_success"]``).
SUCCESS_IOU: float = 0.8
#: Episode length of goal-name and free tasks (the evaluation tasks use their Table 6.2 horizons).
DEFAULT_HORIZON: int = 50
#: Area of the random start block of goal-name / free tasks, as a fraction of the image: the default layout's.
_START_AREA: float = 0.27 * 0.15

ACTION_MODES = ("absolute", "relative")
REWARD_MODES = ("absolute", "relative")


GOAL_TASK_PREFIX = "goal_"


def known_tasks() -> tuple[str, ...]:
    """Every valid ``task``: evaluation task ids, ``goal_<name>``, the plain goal names that are not evaluation
    task ids, and the free mode."""
    plain = tuple(n for n in GOAL_NAMES if n not in EVAL_TASKS)
    return (*EVAL_TASKS, *(GOAL_TASK_PREFIX + n for n in GOAL_NAMES), *plain, FREE_MODE_TASK)


def task_goal_name(task: str) -> str:
    """The goal shape a task asks for (``FREE_MODE_TASK`` for free mode)."""
    _check_task(task)
    if is_task_id(task):
        return get_task(task).goal_name
    return task.removeprefix(GOAL_TASK_PREFIX)


def task_goal(task: str) -> np.ndarray:
    """The fixed goal relief (GOAL_WIDTH,) of ``task``: an evaluation task's own, a goal name's at offset 0.

    What a deployed policy is conditioned on when it is given a task name (``lerobot-rollout --task=dent``).
    """
    _check_task(task)
    if task == FREE_MODE_TASK:
        raise ValueError(
            f"task {task!r} has no goal; name an evaluation task or a goal ({known_tasks()[:-1]})"
        )
    if is_task_id(task):
        return get_task(task).goal(GOAL_WIDTH)
    return make_goal(task_goal_name(task), GOAL_WIDTH, 0.0)


def task_horizon(task: str) -> int:
    """Default episode length of ``task``."""
    _check_task(task)
    return get_task(task).horizon if is_task_id(task) else DEFAULT_HORIZON


def _check_task(task: str) -> None:
    # Held-out variants (``envs.task_variants``) are tasks too, though not registered as gym ids.
    if task not in known_tasks() and not is_variant_id(task):
        raise ValueError(
            f"unknown dough task {task!r}; choose one of {known_tasks()} or a held-out variant id such as "
            "'place_r@test_left' (docs/tasks.md)"
        )


class DoughEnv(gym.Env):
    """The simulated dough cell as a goal-conditioned gymnasium env (see the module docstring).

    Stepping, rendering and the reward are :class:`~lerobot_dough.envs.sim_cell.SimulatedCell`'s (policy
    camera); the env adds the action modes, the Box clipping, the reward mode and the episode bookkeeping.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": DATASET_FPS}

    def __init__(
        self,
        task: str = "place_r",
        action_mode: str = "absolute",
        reward_mode: str = "absolute",
        episode_length: int | None = None,
        render_mode: str | None = "rgb_array",
        success_threshold: float = SUCCESS_IOU,
        fidelity: str = "default",
        cell_config: CellConfig | None = None,
        randomize_appearance: bool = False,
        goal_outline: bool = True,
    ) -> None:
        super().__init__()
        _check_task(task)
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {reward_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if episode_length is not None and (not isinstance(episode_length, int) or episode_length < 1):
            raise ValueError(f"episode_length must be a positive integer, got {episode_length!r}")
        if not 0.0 < success_threshold <= 1.0:
            raise ValueError(f"success_threshold must be in (0, 1], got {success_threshold}")
        self.task = task
        self.action_mode = action_mode
        self.reward_mode = reward_mode
        self.render_mode = render_mode
        self.success_threshold = float(success_threshold)
        self.goal_outline = bool(goal_outline)
        self.episode_length = task_horizon(task) if episode_length is None else episode_length
        cfg = cell_config if cell_config is not None else CellConfig.preset(fidelity)  # type: ignore[arg-type]
        if randomize_appearance:
            cfg.randomize_lighting = cfg.randomize_colors = True
        # With a render mode the camera renders the display frame and the policy image is its resize (the same
        # pixels as rendering the policy camera, which draws at display size and resizes too): render() then
        # hands out the frame the observation was made from instead of drawing the scene a second time.
        self._sim = SimulatedCell(DoughCell(cfg.validate()), display=render_mode is not None)

        size = POLICY_IMAGE_SIZE
        self.observation_space = spaces.Dict(
            {
                ENV_PIXELS: spaces.Box(0, 255, shape=(size, size, 3), dtype=np.uint8),
                ENV_STATE: spaces.Box(ABS_ACTION_LOW, ABS_ACTION_HIGH, dtype=np.float32),
                ENV_GOAL: spaces.Box(0.0, 1.0, shape=(GOAL_WIDTH,), dtype=np.float32),
            }
        )
        low, high = (
            (ABS_ACTION_LOW, ABS_ACTION_HIGH)
            if action_mode == "absolute"
            else (REL_ACTION_LOW, REL_ACTION_HIGH)
        )
        self.action_space = spaces.Box(low.copy(), high.copy(), dtype=np.float32)

        self._goal = np.zeros(GOAL_WIDTH, np.float32)
        self._goal_offset = 0.0
        self._steps = 0
        self._seen: CellStep | None = None  # what the cell showed after the last reset / step

    @property
    def cell(self) -> DoughCell:
        """The simulator (planners attach to its ``cfg`` and ``snapshot``)."""
        return self._sim.cell

    # --- LeRobot's rollout reads these -------------------------------------------------------------------------
    @property
    def task_description(self) -> str:
        if is_task_id(self.task):
            return get_task(self.task).description
        if self.task == FREE_MODE_TASK:
            return "Free practice: shape the dough freely (no goal)."
        return f"Shape the dough into the '{task_goal_name(self.task)}' goal shape."

    @property
    def goal(self) -> np.ndarray:
        """The current goal relief vector (GOAL_WIDTH,)."""
        return self._goal.copy()

    @property
    def goal_offset(self) -> float:
        return self._goal_offset

    # --- gym API ------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        if is_task_id(self.task):
            spec: EvalTask = get_task(self.task)
            layout, gripper = spec.layout, np.asarray(spec.gripper, dtype=np.float64)
            self._goal, self._goal_offset = spec.goal(GOAL_WIDTH), spec.goal_offset
        else:
            layout, gripper = self._random_start(rng)
            self._goal, self._goal_offset = random_goal(task_goal_name(self.task), rng, GOAL_WIDTH)
        self._sim.set_goal(self._goal)
        self._seen = self._sim.reset(layout, gripper, seed=int(rng.integers(0, 2**31 - 1)))
        self._steps = 0
        return self._obs(), self._info(clamped=False, extra={})

    def step(self, action: np.ndarray):
        if self._seen is None:
            raise RuntimeError("call reset() before step()")
        # Shape and finiteness before the Box clip (which would hide an inf); the cell checks the absolute action.
        arr = as_vector(action, name=f"{self.action_mode} action")
        low, high = self.action_space.low.astype(np.float64), self.action_space.high.astype(np.float64)
        clipped = np.clip(arr, low, high)
        box_clamped = bool(np.any(clipped != arr))
        prev_iou = self._iou
        self._seen = seen = self._sim.step(self.to_absolute(clipped))
        self._steps += 1
        reward = self._iou if self.reward_mode == "absolute" else self._iou - prev_iou
        truncated = self._steps >= self.episode_length
        assert seen.report is not None
        info = self._info(clamped=box_clamped or seen.clamped, extra=seen.report.as_info())
        return self._obs(), float(reward), False, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("DoughEnv.render() called with render_mode=None")
            return None
        seen = self._seen
        frame = seen.display if seen is not None and seen.display is not None else self.cell.render_display()
        # Only the rendered frame (videos, GIFs) gets the line; observations stay the bare camera image.
        return draw_goal_line(frame, self._goal) if self.goal_outline else frame.copy()

    # --- helpers ------------------------------------------------------------------------------------------------
    def to_absolute(self, action: np.ndarray) -> np.ndarray:
        """The absolute action <x, y, gamma, d> (gamma rounded) that ``action`` commands in the current state."""
        action = np.asarray(action, dtype=np.float64)
        if self.action_mode == "relative":
            absolute = to_absolute_action(action, self.cell.gripper_state.astype(np.float64))
        else:
            absolute = action.copy()
            absolute[2] = np.round(absolute[2])
        return absolute

    def _random_start(self, rng: np.random.Generator) -> tuple[DoughLayout, np.ndarray]:
        width = float(rng.uniform(0.22, 0.34))
        centre = float(rng.uniform(0.25, 0.75))
        layout = DoughLayout.rectangle(centre, width, _START_AREA / width)
        gripper = np.array([rng.uniform(0.2, 0.8), rng.uniform(0.3, 0.5), 0.0, 1.0])
        return layout, gripper

    @property
    def _iou(self) -> float:
        """IoU of the current observation with the goal (0 before the first reset)."""
        return 0.0 if self._seen is None or self._seen.iou is None else self._seen.iou

    def _obs(self) -> dict[str, np.ndarray]:
        assert self._seen is not None and self._seen.image is not None
        return {
            ENV_PIXELS: self._seen.image.copy(),
            ENV_STATE: np.clip(self._seen.state, ABS_ACTION_LOW, ABS_ACTION_HIGH).astype(np.float32),
            ENV_GOAL: self._goal.copy(),
        }

    def _info(self, clamped: bool, extra: dict[str, Any]) -> dict[str, Any]:
        mask = None if self._seen is None else self._seen.mask
        return {
            **extra,
            "iou": float(self._iou),
            "mask": mask.copy() if mask is not None else None,
            "is_success": bool(self._iou >= self.success_threshold),
            "clamped": bool(clamped),
            "task": self.task,
            "goal_offset": float(self._goal_offset),
            "step": self._steps,
        }


def scripted_rollout(task_id: str, seed: int = 0, **env_kwargs: object) -> np.ndarray:
    """IoU of the start state and after each action of a task's reference script (absolute-action env), run by
    the one episode loop (``envs.episode``)."""
    from lerobot_dough.envs.episode import EnvWorld, ReferenceScript, run_episode

    spec = get_task(task_id)  # an evaluation task or a held-out variant; raises for anything else
    env = DoughEnv(task=task_id, action_mode="absolute", render_mode=None, **env_kwargs)  # type: ignore[arg-type]
    try:
        world = EnvWorld(env)
        start = world.reset(seed=seed)
        episode = run_episode(world, ReferenceScript(), start, max_steps=len(spec.script))
    finally:
        env.close()
    return np.asarray(episode.ious, dtype=np.float64)
