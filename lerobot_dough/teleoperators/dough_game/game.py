"""The game's rules and bookkeeping, independent of the web layer (thesis 5.1).

A session is one player playing the 5 goals in order (or free practice, or correction mode). Each goal is one
dataset episode: every click is a transition (s_t, a_t, IoU(s_{t+1})); "Next" commits the episode and adds the
running score to the total. A robot outage commits what was recorded so far and pauses the session until the
cell answers again. All methods are thread-safe; the server calls them from one worker thread.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from lerobot_dough.actions import InvalidActionError, as_action
from lerobot_dough.constants import (
    DISPLAY_IMAGE_HW,
    FREE_MODE_TASK,
    GOAL_LINE_COLORS,
    GOAL_LINE_DASH,
    GOAL_LINE_WIDTH,
    GOAL_NAMES,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
)
from lerobot_dough.envs.episode import ActionSource, Observation
from lerobot_dough.sources.correction import shown_proposal
from lerobot_dough.teleoperators.dough_game.backend import CellBackend, CellObservation
from lerobot_dough.teleoperators.dough_game.store import GameStore

logger = logging.getLogger(__name__)

#: Points of the goal line sent to the browser (it is drawn over the full image width).
GOAL_LINE_POINTS = 160
#: How the browser draws the goal line: the constants DoughEnv.render() draws it with, so the game and
#: lerobot-eval's videos look alike (dash and width in pixels of the display-sized canvas).
GOAL_LINE_STYLE: dict[str, Any] = {
    "colors": ["#{:02x}{:02x}{:02x}".format(*c) for c in GOAL_LINE_COLORS],
    "dash": GOAL_LINE_DASH,
    "width": GOAL_LINE_WIDTH,
}


class GameError(RuntimeError):
    """A command that the game cannot carry out now (no session, wrong mode, busy); shown to the player."""


@dataclass
class Session:
    player: str
    player_id: int
    mode: str
    session_id: int
    goal_index: int = 0
    goal_name: str = ""
    goal: np.ndarray = field(default_factory=lambda: np.zeros(GOAL_WIDTH, np.float32))
    goal_offset: float = 0.0
    turn: int = 0
    turns_total: int = 0
    running_score: float = 0.0
    total_score: float = 0.0
    finished: bool = False
    rank: int | None = None
    episode_open: bool = False
    episode_transitions: int = 0
    proposals: list[list[float]] = field(default_factory=list)
    episodes: list[int] = field(default_factory=list)


class GameController:
    """Turns, goals, scores, recording, leaderboard and correction proposals of the one active session."""

    def __init__(
        self,
        backend: CellBackend,
        store: GameStore,
        recorder: Any = None,
        proposer: ActionSource | None = None,
        seed: int = 0,
        goal_names: tuple[str, ...] = GOAL_NAMES,
        reset_on_start: bool = True,
    ):
        from lerobot_dough.reward import compute_reward, goal_polyline, make_goal, random_goal

        self._compute_reward = compute_reward
        self._goal_polyline = goal_polyline
        self._make_goal = make_goal
        self._random_goal = random_goal
        self.backend = backend
        self.store = store
        self.recorder = recorder
        self.proposer = proposer
        self.goal_names = tuple(goal_names)
        self.reset_on_start = reset_on_start
        self._rng = np.random.default_rng(seed)
        self._seed = seed
        self._lock = threading.RLock()
        self._busy = False
        self.session: Session | None = None
        self.obs: CellObservation | None = None
        self.last_action: np.ndarray | None = None
        self.proposal: np.ndarray | None = None
        self.outage: str | None = None
        self.frame_version = 0
        self.state_version = 0
        self._jpeg_cache: tuple[int, bytes] | None = None
        self._sessions_started = 0
        self.last_step_s: float | None = None

    # --- observation / frames ------------------------------------------------------------------------------
    def connect(self) -> None:
        try:
            self.backend.connect()
            self._set_obs(self.backend.observe())
        except Exception as exc:
            self._enter_outage(exc)

    def _set_obs(self, obs: CellObservation) -> None:
        self.obs = obs
        self.frame_version += 1
        self._changed()

    def _changed(self) -> None:
        self.state_version += 1

    def frame_jpeg(self, quality: int = 80) -> tuple[int, bytes] | None:
        """The current display frame as JPEG bytes with its version (encoded once per version)."""
        with self._lock:
            obs, version = self.obs, self.frame_version
            cached = self._jpeg_cache
        if obs is None:
            return None
        if cached is not None and cached[0] == version:
            return cached
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
        )
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        result = (version, buf.tobytes())
        with self._lock:
            self._jpeg_cache = result
        return result

    def poll_frame(self) -> bool:
        """Refresh the observation from a live camera (no-op while a motion runs); True if it changed."""
        if not self.backend.live or self._busy or self.outage is not None:
            return False
        with self._lock:
            if self._busy:
                return False
            try:
                obs = self.backend.observe()
            except Exception as exc:
                self._enter_outage(exc)
                return False
            if obs is self.obs:  # the teleoperator's bridge: no new frame from the loop since the last poll
                return False
            self._set_obs(obs)
        return True

    def _score(self, obs: CellObservation, goal: np.ndarray) -> float:
        return float(self._compute_reward(obs.image, goal).iou)

    def refresh_score(self) -> float | None:
        """Recompute the running score from the current image (the server calls this every second)."""
        with self._lock:
            s = self.session
            if s is None or self.obs is None or s.mode == "free" or s.finished:
                return None
            score = self._score(self.obs, s.goal)
            if abs(score - s.running_score) > 1e-9:
                s.running_score = score
                self._changed()
            return score

    # --- sessions ------------------------------------------------------------------------------------------
    def start(self, player: str, mode: str = "game") -> None:
        """Start a session for ``player``; an unfinished previous session is closed first (its data kept)."""
        if mode not in ("game", "free", "correction"):
            raise GameError(f"unknown mode {mode!r}")
        if mode == "correction" and self.proposer is None:
            raise GameError("correction mode needs a policy: start the game with --policy_path=<checkpoint>")
        with self._lock:
            self._require_idle()
            self.stop()
            self._sessions_started += 1
            self.session = Session(
                player=player,
                player_id=self.store.player_id(player),
                mode=mode,
                session_id=int(time.time() * 1000) % (2**62),
            )
            try:
                if self.reset_on_start:
                    self._set_obs(self.backend.reset(seed=self._seed + self._sessions_started))
                elif self.obs is None:
                    self._set_obs(self.backend.observe())
                self.outage = None
            except Exception as exc:
                self._enter_outage(exc)
                return
            self._begin_goal()

    def _begin_goal(self) -> None:
        s = self.session
        assert s is not None and self.obs is not None
        if s.mode == "free":
            s.goal_name, s.goal, s.goal_offset = (
                FREE_MODE_TASK,
                self._make_goal(FREE_MODE_TASK, GOAL_WIDTH),
                0.0,
            )
        else:
            s.goal_name = self.goal_names[s.goal_index]
            s.goal, s.goal_offset = self._random_goal(s.goal_name, self._rng, GOAL_WIDTH)
        s.turn = 0
        s.running_score = 0.0 if s.mode == "free" else self._score(self.obs, s.goal)
        s.proposals = []
        self._open_episode()
        self._propose()
        self._changed()

    def _open_episode(self) -> None:
        s = self.session
        assert s is not None and self.obs is not None
        s.episode_transitions = 0
        s.episode_open = True
        if self.recorder is None:
            return
        self.recorder.start_episode(
            s.goal_name,
            s.goal,
            source="correction" if s.mode == "correction" else "human",
            player_id=str(s.player_id),
            meta={"mode": s.mode, "goal_index": s.goal_index, "goal_offset": s.goal_offset},
            session=s.session_id,
            initial_iou=self._score(self.obs, s.goal),
        )

    def _close_episode(self, truncated: bool = True) -> int | None:
        """Commit the open episode (a terminal frame of the current observation); empty ones are dropped.

        ``truncated=False`` when the player ended the goal ("Next goal": a true end); a stopped session or an
        outage cuts the episode (a time limit: the dough could still have improved)."""
        s = self.session
        if s is None or not s.episode_open:
            return None
        s.episode_open = False
        if self.recorder is None:
            return None
        if s.episode_transitions == 0 or self.obs is None:
            self.recorder.discard_episode()
            return None
        index = self.recorder.end_episode(
            self.obs.image, self.obs.state, self._score(self.obs, s.goal), truncated=truncated
        )
        s.episodes.append(index)
        logger.info("episode %d committed (%s, %d transitions)", index, s.goal_name, s.episode_transitions)
        return index

    def stop(self) -> None:
        """End the session (its finished transitions are committed) and release the cell."""
        with self._lock:
            if self.session is None:
                return
            try:
                self._close_episode()
            finally:
                self.session = None
                self.proposal = None
                self._changed()

    def _require_idle(self) -> None:
        if self._busy:
            raise GameError("the robot is still moving; wait for the new image")

    def _require_session(self) -> Session:
        if self.session is None:
            raise GameError("no game in progress: enter your name and press Start")
        if self.session.finished:
            raise GameError("this game is over; start a new one from the menu")
        if self.outage is not None:
            raise GameError(f"the robot is unavailable: {self.outage}")
        return self.session

    # --- turns ---------------------------------------------------------------------------------------------
    def click(self, action: Any, *, correction: bool | None = None) -> None:
        """Execute a player's action and record the transition (thesis 5.1: one click = one turn).

        ``action`` is an absolute <x, y, gamma, d> (a 4-sequence or an ``{x, y, gamma, d}`` dict); one that
        is not valid or out of range raises :class:`GameError` before anything moves.
        """
        try:
            # float32: the dtype the dataset and the backends store, so proposals compare exactly.
            act = as_action(action, in_range=True).astype(np.float32)
        except InvalidActionError as exc:
            raise GameError(str(exc)) from None
        with self._lock:
            s = self._require_session()
            self._require_idle()
            self._busy = True
            self._changed()
        try:
            self._execute(s, act, correction)
        finally:
            with self._lock:
                self._busy = False
                self._changed()

    def accept(self) -> None:
        """Correction mode: execute the policy's proposal as it is."""
        with self._lock:
            s = self._require_session()
            if s.mode != "correction" or self.proposal is None:
                raise GameError("there is no policy proposal to accept (only in correction mode)")
            proposal = self.proposal.copy()
        self.click(proposal, correction=False)

    def _execute(self, s: Session, act: np.ndarray, correction: bool | None) -> None:
        before = self.obs
        assert before is not None
        iou_before = self._score(before, s.goal)
        t0 = time.perf_counter()
        try:
            after = self.backend.act(act)
        except Exception as exc:
            with self._lock:
                self._enter_outage(exc)
            raise GameError(f"the robot is unavailable: {self.outage}") from exc
        self.last_step_s = time.perf_counter() - t0
        with self._lock:
            if s.mode == "correction":
                proposal = self.proposal
                flag = (
                    bool(correction)
                    if correction is not None
                    else proposal is None or not np.allclose(proposal, act, atol=1e-6)
                )
                s.proposals.append([] if proposal is None else [float(v) for v in proposal])
            else:
                flag = False
            reward = self._score(after, s.goal)
            if self.recorder is not None:
                self.recorder.add_transition(
                    before.image, before.state, act, reward=reward, iou_before=iou_before, correction=flag
                )
            s.episode_transitions += 1
            s.turn += 1
            s.turns_total += 1
            if s.mode != "free":
                s.running_score = reward
            self.last_action = act
            self._set_obs(after)
            self._propose()

    def next_goal(self) -> None:
        """Bank the running score, commit the episode and present the next goal (or finish the game)."""
        with self._lock:
            s = self._require_session()
            self._require_idle()
            if s.mode != "free":
                s.running_score = self._score(self.obs, s.goal)
                s.total_score += s.running_score
            self._close_episode(truncated=False)
            if s.mode == "free":
                self._begin_goal()
                return
            s.goal_index += 1
            if s.goal_index >= len(self.goal_names):
                s.finished = True
                self.proposal = None
                if s.mode == "game":
                    s.rank = self.store.add_score(
                        s.player, s.total_score, s.goal_index, s.turns_total, mode=s.mode
                    )
                self._changed()
                return
            self._begin_goal()

    # --- correction proposals ------------------------------------------------------------------------------
    def policy_inputs(self) -> dict[str, np.ndarray]:
        """The current state as policy inputs (dataset keys, policy-size image)."""
        assert self.obs is not None and self.session is not None
        image = cv2.resize(
            self.obs.image, (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE), interpolation=cv2.INTER_AREA
        )
        return {OBS_IMAGE: image, OBS_STATE: self.obs.state.copy(), OBS_GOAL: self.session.goal.copy()}

    def _propose(self) -> None:
        s = self.session
        self.proposal = None
        if s is None or s.mode != "correction" or self.proposer is None or self.obs is None:
            return
        try:
            observation = Observation.from_inputs(self.policy_inputs(), iou=self._score(self.obs, s.goal))
            # A fresh decision per state: the player may have corrected the last proposal.
            self.proposer.reset()
            self.proposal = shown_proposal(self.proposer.act(observation), name="policy proposal")
        except Exception as exc:  # a broken policy must not end the session: the player just corrects
            logger.warning("policy proposal failed: %s", exc)
            self.proposal = None

    # --- outages -------------------------------------------------------------------------------------------
    def _enter_outage(self, exc: BaseException) -> None:
        message = str(exc) or type(exc).__name__
        logger.error("cell outage: %s", message)
        self.outage = message
        # What was recorded up to the last good observation is committed now, so an outage loses nothing.
        try:
            self._close_episode()
        except Exception:
            logger.exception("could not commit the episode after an outage")
        self._changed()

    def try_recover(self) -> bool:
        """Probe the cell after an outage; on success the session continues with a new episode."""
        with self._lock:
            if self.outage is None:
                return True
            try:
                obs = self.backend.observe()
            except Exception as exc:
                self.outage = str(exc) or type(exc).__name__
                return False
            self.outage = None
            self._set_obs(obs)
            s = self.session
            if s is not None and not s.finished:
                if not s.goal_name:  # the outage hit while the session was starting
                    self._begin_goal()
                else:
                    s.running_score = 0.0 if s.mode == "free" else self._score(obs, s.goal)
                    self._open_episode()
                    self._propose()
            logger.info("cell answers again")
            self._changed()
            return True

    # --- view ----------------------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self._busy

    def snapshot(self) -> dict[str, Any]:
        """The state shown by the browser (JSON-ready)."""
        with self._lock:
            s = self.session
            view: dict[str, Any] = {
                "type": "state",
                "version": self.state_version,
                "frame_version": self.frame_version,
                "display_hw": list(DISPLAY_IMAGE_HW),
                "goal_names": list(self.goal_names),
                "goal_line_style": GOAL_LINE_STYLE,
                "n_goals": len(self.goal_names),
                "busy": self._busy,
                "outage": self.outage,
                "correction_available": self.proposer is not None,
                "gripper": None if self.obs is None else [round(float(v), 4) for v in self.obs.state],
                "last_action": None if self.last_action is None else [float(v) for v in self.last_action],
                "proposal": None if self.proposal is None else [float(v) for v in self.proposal],
                "session": None,
            }
            if s is not None:
                line = None
                if s.mode != "free":
                    h, w = DISPLAY_IMAGE_HW
                    pts = self._goal_polyline(s.goal, h, w)
                    idx = np.linspace(0, len(pts) - 1, GOAL_LINE_POINTS).round().astype(int)
                    line = [[round(float(x) / w, 4), round(float(y) / h, 4)] for x, y in pts[idx]]
                view["session"] = {
                    "player": s.player,
                    "mode": s.mode,
                    "goal_index": s.goal_index,
                    "goal_name": s.goal_name,
                    "turn": s.turn,
                    "turns_total": s.turns_total,
                    "running_score": round(s.running_score, 4),
                    "total_score": round(s.total_score, 4),
                    "finished": s.finished,
                    "rank": s.rank,
                    "episodes": list(s.episodes),
                    "goal_line": line,
                }
            return view
