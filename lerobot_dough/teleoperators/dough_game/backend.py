"""Cell backends: where the game's actions go and where its camera frames come from.

The game only needs three things from a cell: an observation (display-size RGB image + absolute state
<x, y, gamma, d>), a way to execute an absolute action, and to know whether the camera changes on its own.
:class:`SimCellBackend` drives the simulated cell directly, :class:`RobotBackend` any LeRobot ``Robot``
(``dough_sim`` or the real UR5), and the teleoperator uses :class:`BridgeBackend`, fed by a LeRobot loop.
Any failure of the robot is re-raised as :class:`CellOutage` so that the game can show it and keep the
recorded episodes.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import cv2
import numpy as np

from lerobot_dough.constants import DISPLAY_IMAGE_HW
from lerobot_dough.robots.features import STATE_KEYS, robot_action_dict, state_from_observation

if TYPE_CHECKING:
    from lerobot_dough.envs.sim_cell import CellStep, SimulatedCell

logger = logging.getLogger(__name__)


class CellOutage(RuntimeError):
    """The robot (or simulator) did not answer; the message is shown to the player."""


@dataclass(frozen=True)
class CellObservation:
    """What the player sees: the display image (DISPLAY_IMAGE_HW, RGB uint8) and the absolute state."""

    image: np.ndarray
    state: np.ndarray

    @staticmethod
    def make(image: np.ndarray, state: Any) -> CellObservation:
        return CellObservation(
            to_display(image), np.asarray(state, dtype=np.float32).reshape(len(STATE_KEYS))
        )


def to_display(image: np.ndarray) -> np.ndarray:
    """An RGB uint8 image at the display size: a centred 4:3 crop (960x720 of 1280x720, thesis 5.1.1) + resize.

    A square (policy-size) image is only resized: it already shows the display field of view (design.md).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"camera image must be (H, W, 3) RGB, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = np.clip(np.asarray(img, dtype=np.float32) * (255.0 if img.max() <= 1.0 else 1.0), 0, 255)
        img = img.astype(np.uint8)
    h, w = img.shape[:2]
    dh, dw = DISPLAY_IMAGE_HW
    if h != w and abs(w / h - dw / dh) > 1e-3 and w / h > dw / dh:
        crop_w = round(h * dw / dh)
        x0 = (w - crop_w) // 2
        img = img[:, x0 : x0 + crop_w]
    if img.shape[:2] != (dh, dw):
        img = cv2.resize(
            img, (dw, dh), interpolation=cv2.INTER_AREA if img.shape[0] > dh else cv2.INTER_LINEAR
        )
    return np.ascontiguousarray(img)


@runtime_checkable
class CellBackend(Protocol):
    """The game's view of a dough cell."""

    #: True when the camera image changes without actions (a real camera): the server then polls frames.
    live: bool

    def connect(self) -> None: ...

    def reset(self, seed: int | None = None) -> CellObservation:
        """Start a session: a fresh dough in the simulator; the real cell is only observed."""
        ...

    def observe(self) -> CellObservation: ...

    def act(self, action: np.ndarray) -> CellObservation:
        """Execute an absolute action <x, y, gamma, d> and return the observation after the motion."""
        ...

    def disconnect(self) -> None: ...


class SimCellBackend:
    """The simulated cell (``lerobot_dough.sim.DoughCell``), driven in-process through the stepping loop that the
    env and the ``dough_sim`` robot use (``lerobot_dough.envs.sim_cell.SimulatedCell``, display camera)."""

    live = False

    def __init__(self, cell: Any = None, seed: int = 0, config: Any = None):
        self._sim: SimulatedCell | None = None
        if cell is not None:
            self._sim = _display_cell(cell)
        self._config = config
        self._seed = seed

    @property
    def sim(self) -> SimulatedCell:
        """The stepping loop (connected backends only)."""
        if self._sim is None:
            raise CellOutage("the simulated cell is not connected")
        return self._sim

    @property
    def cell(self) -> Any:
        """The ``DoughCell`` itself (connected backends only)."""
        return self.sim.cell

    def connect(self) -> None:
        if self._sim is None:
            from lerobot_dough.sim import CellConfig, DoughCell

            self._sim = _display_cell(DoughCell(self._config or CellConfig(), seed=self._seed))
            # the cell holds no dough (and renders nothing) before a reset
            self._sim.reset(seed=self._seed, observe=False)

    def reset(self, seed: int | None = None) -> CellObservation:
        return _cell_observation(self.sim.reset(seed=seed))

    def observe(self) -> CellObservation:
        return _cell_observation(self.sim.observe())

    def act(self, action: np.ndarray) -> CellObservation:
        # float32, as the game records the action: the cell executes exactly what the dataset holds
        return _cell_observation(self.sim.step(np.asarray(action, dtype=np.float32)))

    def disconnect(self) -> None:
        self._sim = None


def _display_cell(cell: Any) -> SimulatedCell:
    from lerobot_dough.envs.sim_cell import SimulatedCell

    return SimulatedCell(cell, display=True)


def _cell_observation(seen: CellStep) -> CellObservation:
    assert seen.display is not None  # a display cell renders the display image
    return CellObservation.make(seen.display, seen.state)


class RobotBackend:
    """Any LeRobot ``Robot`` whose actions are ``{x, y, gamma, d}`` and whose observation holds one camera."""

    def __init__(self, robot: Any, camera_key: str | None = None, live: bool | None = None):
        self.robot = robot
        self.camera_key = camera_key
        # A simulated robot only changes when it is commanded; a real camera keeps moving.
        self.live = live if live is not None else getattr(robot, "name", "") != "dough_sim"

    def connect(self) -> None:
        if not self.robot.is_connected:
            self.robot.connect()

    def reset(self, seed: int | None = None) -> CellObservation:
        reset = getattr(self.robot, "reset", None)
        if callable(reset):
            reset(seed=seed)
        return self.observe()

    def observe(self) -> CellObservation:
        obs = self.robot.get_observation()
        return observation_from_robot(obs, self.camera_key)

    def act(self, action: np.ndarray) -> CellObservation:
        self.robot.send_action(robot_action_dict(action))
        return self.observe()

    def disconnect(self) -> None:
        if self.robot.is_connected:
            self.robot.disconnect()


def observation_from_robot(obs: dict[str, Any], camera_key: str | None = None) -> CellObservation:
    """Pick the camera image and the state <x, y, gamma, d> out of a LeRobot observation dict.

    The state is read by ``robots.features.state_from_observation`` (the ``.pos`` keys or the older plain ones);
    the image is ``camera_key`` or the only (H, W, 3) array present.
    """
    if camera_key is not None:
        if camera_key not in obs:
            raise KeyError(f"observation has no camera {camera_key!r}; keys: {sorted(obs)}")
        image = obs[camera_key]
    else:
        images = [k for k, v in obs.items() if isinstance(v, np.ndarray) and v.ndim == 3]
        if len(images) != 1:
            raise KeyError(
                f"expected exactly one camera image in the observation, found {images}; set camera_key"
            )
        image = obs[images[0]]
    return CellObservation.make(image, state_from_observation(obs))


class BridgeBackend:
    """Backend of the teleoperator: a LeRobot loop feeds observations in, clicks are handed out as actions.

    ``act`` queues the action for ``take_action`` (called by ``get_action``) and waits until the loop sends
    the next observation (``feed``), which then shows the result of the motion.
    """

    live = True

    def __init__(self, feedback_timeout_s: float = 10.0):
        self.feedback_timeout_s = feedback_timeout_s
        self._cond = threading.Condition()
        self._obs: CellObservation | None = None
        self._seq = 0
        self._pending: np.ndarray | None = None
        self._taken_at_seq: int | None = None
        self._last_action: np.ndarray | None = None
        self._closed = False

    def connect(self) -> None:
        self._closed = False

    def disconnect(self) -> None:
        with self._cond:
            self._pending = None
            self._closed = True  # a click waiting for its result frame ends now (the loop is gone)
            self._cond.notify_all()

    def feed(self, obs: CellObservation) -> None:
        with self._cond:
            self._obs = obs
            self._seq += 1
            self._cond.notify_all()

    def wait_first_frame(self, timeout: float) -> bool:
        """Wait up to ``timeout`` seconds until an observation has been fed; True if there is one."""
        with self._cond:
            return self._cond.wait_for(lambda: self._obs is not None, timeout=timeout)

    def reset(self, seed: int | None = None) -> CellObservation:
        return self.observe()

    def observe(self) -> CellObservation:
        with self._cond:
            # Short wait: before the loop's first frame the game shows an outage and probes again later.
            if self._obs is None and not self._cond.wait_for(
                lambda: self._obs is not None, timeout=min(1.0, self.feedback_timeout_s)
            ):
                raise CellOutage(
                    "no camera frame from the robot loop yet (it starts after the robot connects)"
                )
            assert self._obs is not None
            return self._obs

    def act(self, action: np.ndarray) -> CellObservation:
        deadline = time.monotonic() + self.feedback_timeout_s
        with self._cond:
            self._pending = np.asarray(action, dtype=np.float32).copy()
            self._taken_at_seq = None
            self._cond.notify_all()
            ok = self._cond.wait_for(
                lambda: self._closed or (self._taken_at_seq is not None and self._seq > self._taken_at_seq),
                timeout=max(0.0, deadline - time.monotonic()),
            )
            if self._closed:
                self._pending = None
                raise CellOutage("the robot loop has ended (the recording or teleoperation is over)")
            if not ok:
                self._pending = None
                raise CellOutage(
                    f"the robot loop sent no new frame within {self.feedback_timeout_s:.0f} s after the click"
                )
            assert self._obs is not None
            return self._obs

    def take_action(self, timeout: float | None) -> np.ndarray | None:
        """The next clicked action (blocking up to ``timeout`` seconds); None on timeout."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._pending is not None, timeout=timeout):
                return None
            action, self._pending = self._pending, None
            self._taken_at_seq = self._seq
            self._last_action = action
            self._cond.notify_all()
            return action

    def hold_action(self) -> np.ndarray | None:
        """The action that keeps the robot where it is: the last one sent, else the last observed state."""
        with self._cond:
            if self._last_action is not None:
                return self._last_action.copy()
            return None if self._obs is None else self._obs.state.copy()
