"""DoughRecorder: the one crash-safe way every producer (game UI, robots, scripted collection, augmentation)
writes dough data.

The recorder checks every frame against the dough schema (``schema.py``: image, state and action
<x, y, gamma, d> through :func:`lerobot_dough.actions.as_action`, goal, IoUs, source) and writes it with LeRobot's
writer; each finished episode is committed as its own transaction, so it survives a kill of the process. How
and why that works (journal, lock, recovery of an interrupted commit) is described in ``journal.py``.
"""

from __future__ import annotations

import contextlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.dataset_writer import DatasetWriter

from lerobot_dough.actions import as_action
from lerobot_dough.constants import (
    ACTION,
    AUGMENT_PARAMS,
    AUGMENT_PARAMS_DIM,
    CORRECTION,
    DATASET_FPS,
    DONE,
    GOAL_WIDTH,
    KEYFRAME,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_IOU,
    OBS_STATE,
    PLAYER_ID,
    POLICY_IMAGE_SIZE,
    REWARD,
    SESSION,
    SOURCE,
    TRUNCATED,
    TURN,
)
from lerobot_dough.dataset.journal import (
    acquire_lock,
    clean_staging,
    commit_episode,
    open_append_writer,
    recover_interrupted_write,
    recover_locked,
)
from lerobot_dough.dataset.schema import (
    DEFAULT_USE_VIDEOS,
    OPTIONAL_COLUMNS,
    DoughSchemaError,
    dough_features,
    source_code,
    validate_dough_dataset,
)

logger = logging.getLogger(__name__)

#: Per-episode side information (source, player, free-form ``meta``), one JSON object per line.
EPISODES_SIDECAR = "meta/dough_episodes.jsonl"
#: Tolerance of an IoU outside [0, 1] (float32 round-off of producers); it is clipped into the range.
_IOU_TOL = 1e-5
#: Re-exported: the recovery that ``DoughRecorder.create`` runs is importable from here too.
__all__ = ["EPISODES_SIDECAR", "DoughRecorder", "recover_interrupted_write"]


# --- the recorder -----------------------------------------------------------------------------------------------


@dataclass
class _Episode:
    task: str
    goal: np.ndarray
    source: int
    player_id: str
    session: int
    meta: dict[str, Any]
    iou: float | None  # IoU(s_t) of the next transition
    turn: int = 0
    frames: int = 0
    keyframes: list[int] = field(default_factory=list)


class DoughRecorder:
    """Writes dough episodes into a LeRobot v3 dataset; every finished episode survives a crash.

    Usage::

        with DoughRecorder.create("user/dough", root) as rec:
            rec.start_episode("block", goal, source="scripted")
            rec.add_transition(image, state, action, reward=iou_next, iou_before=iou_now)
            index = rec.end_episode(final_image, final_state, final_iou, truncated=True)

    ``truncated`` says how the episode ended: ``True`` (the default) for a time limit (a horizon, a step limit, a
    stopped session: the dough could still improve), ``False`` for a true end (the player declared the shape
    done, the goal was reached). Trainers bootstrap from s_T after a time limit and not after a true end.
    """

    def __init__(
        self,
        repo_id: str,
        root: Path,
        fps: int,
        use_videos: bool,
        image_size: int,
        goal_width: int,
        robot_type: str | None,
        lock: contextlib.ExitStack,
    ):
        """Use :meth:`create`."""
        self.repo_id = repo_id
        self.root = root
        self.fps = fps
        self.use_videos = use_videos
        self.image_size = image_size
        self.goal_width = goal_width
        self.robot_type = robot_type
        self._lock = lock
        self._writer_: DatasetWriter | None = None
        self._episode: _Episode | None = None
        self._closed = False
        self._num_episodes = 0
        #: False when appending to a dataset recorded before the ``next.truncated`` column existed.
        self._write_truncated = True

    # -- construction ------------------------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        repo_id: str,
        root: str | Path,
        fps: int = DATASET_FPS,
        use_videos: bool = DEFAULT_USE_VIDEOS,
        resume: bool = True,
        image_size: int = POLICY_IMAGE_SIZE,
        goal_width: int = GOAL_WIDTH,
        robot_type: str | None = "dough_cell",
    ) -> DoughRecorder:
        """Open ``root`` for recording: a new dataset, or (``resume=True``) append to the one already there.

        When resuming, the stored fps / storage / image size / goal width win over the arguments only if they
        agree; a mismatch raises :class:`DoughSchemaError` naming the column (``fps`` for a rate mismatch).
        """
        root = Path(root)
        lock = acquire_lock(root)
        try:
            if root.is_dir():
                recover_locked(root)
            rec = cls(repo_id, root, fps, use_videos, image_size, goal_width, robot_type, lock)
            if (root / "meta" / "info.json").exists():
                if not resume:
                    raise FileExistsError(f"{root} already holds a dataset; pass resume=True to append to it")
                rec._check_compatible()
            else:
                if root.is_dir():
                    if any(root.iterdir()):
                        raise FileExistsError(f"{root} exists but holds no dataset (no meta/info.json)")
                    root.rmdir()  # LeRobot creates the folder itself
                ds = LeRobotDataset.create(
                    repo_id,
                    fps=fps,
                    features=dough_features(image_size, goal_width, use_videos),
                    root=root,
                    robot_type=robot_type,
                    use_videos=use_videos,
                )
                ds.finalize()  # an empty but valid dataset folder: info.json with the schema
            rec._num_episodes = rec._stored_episodes()
        except BaseException:
            lock.close()
            raise
        return rec

    def _stored_episodes(self) -> int:
        info = json.loads((self.root / "meta" / "info.json").read_text())
        return int(info["total_episodes"])

    def _check_compatible(self) -> None:
        info = json.loads((self.root / "meta" / "info.json").read_text())
        features = info["features"]
        validate_dough_dataset(features, goal_width=self.goal_width, image_size=self.image_size)
        stored_videos = features[OBS_IMAGE]["dtype"] == "video"
        if stored_videos != self.use_videos:
            logger.info(
                "resuming %s with its stored image storage (%s)", self.root, features[OBS_IMAGE]["dtype"]
            )
            self.use_videos = stored_videos
        if int(info["fps"]) != self.fps:
            raise DoughSchemaError(
                "fps", f"dataset was recorded at {info['fps']} fps, recorder asked for {self.fps}"
            )
        expected = dough_features(self.image_size, self.goal_width, self.use_videos)
        if TRUNCATED not in features:
            self._write_truncated = False
            logger.info(
                "resuming %s, recorded without %s: its new episodes are written without it too (every episode"
                " end then reads as a terminal; the episodes' ends are in %s)",
                self.root,
                TRUNCATED,
                EPISODES_SIDECAR,
            )
        missing = [key for key in expected if key not in features and key not in OPTIONAL_COLUMNS]
        if missing:
            raise DoughSchemaError(missing[0], "missing; cannot append DoughRecorder frames to this dataset")

    # -- properties --------------------------------------------------------------------------------------------

    @property
    def num_episodes(self) -> int:
        """Episodes durably stored (committed) so far, including those from before a resume."""
        return self._num_episodes

    @property
    def in_episode(self) -> bool:
        return self._episode is not None

    # -- recording ---------------------------------------------------------------------------------------------

    def _writer(self) -> DatasetWriter:
        if self._writer_ is None:
            self._writer_ = open_append_writer(self.repo_id, self.root)
        return self._writer_

    def _require_open(self) -> None:
        if self._closed:
            raise RuntimeError("DoughRecorder is closed")

    def start_episode(
        self,
        task: str,
        goal: np.ndarray,
        source: int | str,
        player_id: str = "",
        meta: dict[str, Any] | None = None,
        *,
        session: int = -1,
        initial_iou: float | None = None,
    ) -> None:
        """Begin an episode (one goal of a session). ``task`` names the goal (e.g. ``"block"``).

        ``meta`` (JSON-serialisable) goes to ``meta/dough_episodes.jsonl``; ``initial_iou`` is IoU(s_0), needed
        unless the first transition passes ``iou_before``.
        """
        self._require_open()
        if self._episode is not None:
            raise RuntimeError(
                "an episode is already in progress; call end_episode() or discard_episode() first"
            )
        if not isinstance(task, str) or not task:
            raise ValueError(f"task must be a non-empty string naming the goal, got {task!r}")
        meta = dict(meta or {})
        try:
            json.dumps(meta)
        except TypeError as err:
            raise ValueError(f"episode meta must be JSON-serialisable: {err}") from err
        self._writer()
        self._episode = _Episode(
            task=task,
            goal=self._goal(goal),
            source=source_code(source),
            player_id=str(player_id),
            session=int(session),
            meta=meta,
            iou=None if initial_iou is None else self._unit(initial_iou, "initial_iou"),
        )

    def add_transition(
        self,
        image: np.ndarray,
        state: np.ndarray,
        action: np.ndarray,
        reward: float,
        goal: np.ndarray | None = None,
        iou_before: float | None = None,
        *,
        keyframe: bool = False,
        correction: bool = False,
        augment_params: np.ndarray | None = None,
    ) -> None:
        """Add one transition: image and state of s_t, absolute action a_t, ``reward`` = IoU(s_{t+1}).

        ``iou_before`` = IoU(s_t) defaults to the previous transition's reward (or ``initial_iou``). ``goal``
        overrides the episode's goal for this frame. Pass everything after ``state`` by keyword.
        """
        ep = self._active()
        iou = ep.iou if iou_before is None else self._unit(iou_before, "iou_before")
        if iou is None:
            raise ValueError(
                "iou_before is required for the first transition (or pass initial_iou to start_episode)"
            )
        reward = self._unit(reward, "reward")
        frame = self._frame(
            image,
            state,
            action,
            reward=reward,
            iou=iou,
            goal=ep.goal if goal is None else self._goal(goal),
            done=False,
            truncated=False,
            keyframe=keyframe,
            correction=correction,
            augment_params=augment_params,
        )
        self._writer().add_frame(frame)
        if keyframe:
            ep.keyframes.append(ep.frames)
        ep.iou = reward
        ep.turn += 1
        ep.frames += 1

    def end_episode(
        self,
        final_image: np.ndarray,
        final_state: np.ndarray,
        final_iou: float,
        *,
        truncated: bool = True,
    ) -> int:
        """Write the terminal frame (s_T, hold action, IoU(s_T), done) and commit the episode durably.

        ``truncated``: the episode was cut by a time limit (the default; ``next.truncated`` on the terminal
        frame) rather than truly ended (``False``: the player ended it, the goal was reached). Returns the
        episode's index in the dataset.
        """
        ep = self._active()
        final_iou = self._unit(final_iou, "final_iou")
        final_state = as_action(final_state, name=OBS_STATE, in_range=True).astype(np.float32)
        if ep.iou is not None and abs(ep.iou - final_iou) > 1e-3 and ep.frames > 0:
            logger.warning("final_iou %.4f differs from the last transition's reward %.4f", final_iou, ep.iou)
        frame = self._frame(
            final_image,
            final_state,
            final_state.copy(),  # hold action: the relative action of the terminal frame is 0
            reward=final_iou,
            iou=final_iou,
            goal=ep.goal,
            done=True,
            truncated=bool(truncated),
            keyframe=False,
            correction=False,
            augment_params=None,
        )
        writer = self._writer()
        writer.add_frame(frame)
        index = self._num_episodes
        try:
            commit_episode(self.root, writer, lambda: self._append_sidecar(index, ep, bool(truncated)))
        finally:
            # Committed or rolled back, the episode is over and the writer is spent.
            self._writer_ = None
            self._episode = None
        self._num_episodes += 1
        logger.debug("committed episode %d (%d frames)", index, ep.frames + 1)
        return index

    def discard_episode(self) -> None:
        """Drop the episode in progress (nothing of it reaches the dataset)."""
        if self._episode is None:
            return
        if self._writer_ is not None:
            self._writer_.clear_episode_buffer()
        self._episode = None

    def close(self) -> None:
        """Finish recording: an unfinished episode is discarded; the folder is a finalized dataset."""
        if self._closed:
            return
        if self._episode is not None:
            logger.warning(
                "closing with an unfinished episode (%d transitions): discarded", self._episode.frames
            )
            self.discard_episode()
        if self._writer_ is not None:
            self._writer_.finalize()
            self._writer_ = None
        clean_staging(self.root)
        self._closed = True
        self._lock.close()

    def load(self, **kwargs: Any) -> LeRobotDataset:
        """Open what has been recorded so far for reading (``kwargs`` go to ``LeRobotDataset``)."""
        if self._episode is not None:
            raise RuntimeError("cannot load while an episode is in progress")
        return LeRobotDataset(self.repo_id, root=self.root, **kwargs)

    def __enter__(self) -> DoughRecorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None:
            self.discard_episode()
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            if not self._closed:
                self.close()

    # -- helpers -----------------------------------------------------------------------------------------------

    def _active(self) -> _Episode:
        self._require_open()
        if self._episode is None:
            raise RuntimeError("no episode in progress; call start_episode() first")
        return self._episode

    def _append_sidecar(self, index: int, ep: _Episode, truncated: bool) -> None:
        record = {
            "episode_index": index,
            "task": ep.task,
            "source": ep.source,
            "player_id": ep.player_id,
            "session": ep.session,
            "length": ep.frames + 1,
            "keyframes": ep.keyframes,
            "truncated": truncated,
            "meta": ep.meta,
        }
        with open(self.root / EPISODES_SIDECAR, "a") as fh:
            fh.write(json.dumps(record) + "\n")

    def _frame(
        self,
        image: np.ndarray,
        state: np.ndarray,
        action: np.ndarray,
        *,
        reward: float,
        iou: float,
        goal: np.ndarray,
        done: bool,
        truncated: bool,
        keyframe: bool,
        correction: bool,
        augment_params: np.ndarray | None,
    ) -> dict[str, Any]:
        ep = self._episode
        assert ep is not None
        if augment_params is None:
            params = np.zeros(AUGMENT_PARAMS_DIM, dtype=np.float32)
        else:
            params = np.asarray(augment_params, dtype=np.float32).reshape(-1)
            if params.size > AUGMENT_PARAMS_DIM or not np.all(np.isfinite(params)):
                raise ValueError(
                    f"augment_params must be at most {AUGMENT_PARAMS_DIM} finite values, got {params.size}"
                )
            params = np.pad(params, (0, AUGMENT_PARAMS_DIM - params.size))
        frame = {
            OBS_IMAGE: self._image(image),
            # The one action rule, in range (its InvalidActionError is a ValueError naming the column).
            OBS_STATE: as_action(state, name=OBS_STATE, in_range=True).astype(np.float32),
            OBS_GOAL: goal,
            ACTION: as_action(action, name=ACTION, in_range=True).astype(np.float32),
            REWARD: np.array([reward], dtype=np.float32),
            DONE: np.array([done], dtype=bool),
            OBS_IOU: np.array([iou], dtype=np.float32),
            TURN: np.array([ep.turn], dtype=np.int64),
            SESSION: np.array([ep.session], dtype=np.int64),
            PLAYER_ID: ep.player_id,
            SOURCE: np.array([ep.source], dtype=np.int64),
            AUGMENT_PARAMS: params,
            KEYFRAME: np.array([bool(keyframe)], dtype=bool),
            CORRECTION: np.array([bool(correction)], dtype=bool),
            "task": ep.task,
        }
        if self._write_truncated:
            frame[TRUNCATED] = np.array([truncated], dtype=bool)
        return frame

    def _image(self, image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.ndim == 3 and img.shape[0] == 3 and img.shape[2] != 3:
            img = np.transpose(img, (1, 2, 0))  # CHW -> HWC
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"{OBS_IMAGE}: expected an (H, W, 3) RGB image, got shape {img.shape}")
        if img.dtype != np.uint8:
            if not np.issubdtype(img.dtype, np.floating):
                raise ValueError(f"{OBS_IMAGE}: expected uint8 or float in [0, 1], got dtype {img.dtype}")
            if not np.all(np.isfinite(img)) or img.min() < 0 or img.max() > 1:
                raise ValueError(f"{OBS_IMAGE}: float images must hold finite values in [0, 1]")
            img = np.round(img * 255).astype(np.uint8)
        size = self.image_size
        if img.shape[:2] != (size, size):
            # The display image and the policy image share the field of view (design.md): a plain resize.
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(img)

    def _goal(self, goal: np.ndarray) -> np.ndarray:
        g = np.asarray(goal, dtype=np.float32).reshape(-1)
        if g.shape != (self.goal_width,):
            raise DoughSchemaError(
                OBS_GOAL, f"expected a relief vector of width {self.goal_width}, got {g.shape}"
            )
        if not np.all(np.isfinite(g)) or g.min() < 0 or g.max() > 1:
            raise DoughSchemaError(
                OBS_GOAL, "relief values must be finite fractions of the image height in [0, 1]"
            )
        return g

    @staticmethod
    def _unit(value: float, name: str) -> float:
        v = float(np.asarray(value, dtype=np.float64).reshape(()))
        if not np.isfinite(v) or v < -_IOU_TOL or v > 1 + _IOU_TOL:
            raise ValueError(f"{name} must be an IoU in [0, 1], got {value!r}")
        return min(max(v, 0.0), 1.0)
