"""DoughRecorder: the one crash-safe way every producer (game UI, robots, scripted collection, augmentation)
writes dough data.

Why it exists. LeRobot v3's writer keeps the data and episode-metadata parquet writers open across episodes
and buffers episode metadata in memory; their footers are only written by ``finalize()``. A process killed with
SIGKILL therefore leaves parquet files without a footer (unreadable) and an ``info.json`` that counts episodes
whose metadata never reached the disk: the whole dataset fails to load. The recorder instead commits every
episode as its own small transaction:

1. frames are buffered by LeRobot as usual (``add_frame``; images go to the ``images/`` staging folder);
2. ``end_episode`` writes a journal (``.dough_txn``: copies of the top-level ``meta/`` files and the list of
   existing files), then ``save_episode()`` + ``finalize()``, then deletes the journal. On resume LeRobot starts
   new data/episode/video files, so finished files are never rewritten;
3. on the next episode LeRobot's ``DatasetWriter`` is re-opened on the stored metadata (like
   ``LeRobotDataset.resume``, without re-reading every episode's metadata).

After a kill *between* episodes or *mid-episode* (the usual case: nothing of LeRobot is open then) the dataset
on disk is a finalized, loadable LeRobot dataset. After a kill *during* a commit the journal is still there and
:func:`recover_interrupted_write` (run by ``DoughRecorder.create`` and ``load_dough_dataset``) rolls the
half-written episode back. An advisory lock (``.dough_lock``) next to the folder keeps two live recorders from sharing it and
keeps recovery away from a folder that a live recorder is writing.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
import pyarrow.parquet as pq
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
from lerobot.datasets.dataset_writer import DatasetWriter
from lerobot.datasets.io_utils import load_info, load_stats, load_tasks
from lerobot.datasets.utils import check_version_compatibility

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    ACTION,
    ACTION_DIM,
    AUGMENT_PARAMS,
    AUGMENT_PARAMS_DIM,
    CORRECTION,
    DATASET_FPS,
    DONE,
    GAMMA_INDEX,
    GAMMA_VALUES,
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
    TURN,
)
from lerobot_dough.dataset.schema import (
    DEFAULT_USE_VIDEOS,
    DoughSchemaError,
    dough_features,
    source_code,
    validate_dough_dataset,
)

logger = logging.getLogger(__name__)

JOURNAL_DIR = ".dough_txn"
LOCK_FILE = ".dough_lock"
#: Per-episode side information (source, player, free-form ``meta``), one JSON object per line.
EPISODES_SIDECAR = "meta/dough_episodes.jsonl"
#: Tolerance for values that must lie in a closed range (float32 round-off of producers).
_RANGE_TOL = 1e-5


class DatasetLockedError(RuntimeError):
    """Another live process is recording into the same dataset folder."""


# --- crash recovery ---------------------------------------------------------------------------------------------


def _all_files(root: Path) -> dict[str, int]:
    """Relative path -> size of every dataset file (not the staging, journal or lock entries)."""
    out: dict[str, int] = {}
    for sub in ("data", "videos", "meta"):
        base = root / sub
        if base.is_dir():
            for p in base.rglob("*"):
                if p.is_file():
                    out[p.relative_to(root).as_posix()] = p.stat().st_size
    return out


def _begin_transaction(root: Path) -> None:
    """Write the journal atomically: copies of the top-level meta files plus the list of existing files."""
    tmp = root / (JOURNAL_DIR + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "meta").mkdir(parents=True)
    meta_dir = root / "meta"
    for p in meta_dir.iterdir() if meta_dir.is_dir() else ():
        if p.is_file():
            shutil.copy2(p, tmp / "meta" / p.name)
    (tmp / "files.json").write_text(json.dumps(_all_files(root)))
    _fsync_dir(tmp)
    os.replace(tmp, root / JOURNAL_DIR)  # the commit point of "begin": the journal exists whole or not at all
    _fsync_dir(root)


def _end_transaction(root: Path) -> None:
    done = root / (JOURNAL_DIR + ".done")
    shutil.rmtree(done, ignore_errors=True)
    os.replace(root / JOURNAL_DIR, done)  # atomic: from here on the episode counts as committed
    _fsync_dir(root)
    shutil.rmtree(done, ignore_errors=True)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _is_top_level_meta(rel: str) -> bool:
    return rel.startswith("meta/") and rel.count("/") == 1


def _rollback(root: Path, journal: Path) -> None:
    before: dict[str, int] = json.loads((journal / "files.json").read_text())
    for rel, size in _all_files(root).items():
        if rel not in before:
            (root / rel).unlink()
            logger.warning("rolled back %s (written by an interrupted episode commit)", rel)
        elif size != before[rel] and not _is_top_level_meta(rel):
            # Committed files are never rewritten (LeRobot starts new files on resume); say so if one was.
            logger.error(
                "%s changed size during an interrupted commit (%d -> %d bytes)", rel, before[rel], size
            )
    saved = journal / "meta"
    for p in (root / "meta").iterdir():
        if p.is_file() and not (saved / p.name).exists():
            p.unlink()
    for p in saved.iterdir():
        shutil.copy2(p, root / "meta" / p.name)
    # Remove directories the interrupted commit created and left empty.
    for sub in ("data", "videos", "meta"):
        base = root / sub
        if base.is_dir():
            for d in sorted((d for d in base.rglob("*") if d.is_dir()), key=lambda d: -len(d.parts)):
                with contextlib.suppress(OSError):
                    d.rmdir()


def _clean_staging(root: Path) -> None:
    """Drop what an unfinished episode leaves: staged frames and LeRobot's temporary video folders."""
    shutil.rmtree(root / "images", ignore_errors=True)
    for p in root.glob("tmp*"):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
    shutil.rmtree(root / (JOURNAL_DIR + ".tmp"), ignore_errors=True)
    shutil.rmtree(root / (JOURNAL_DIR + ".done"), ignore_errors=True)


def lock_path(root: Path) -> Path:
    """The advisory lock sits next to the dataset folder (LeRobot insists on creating the folder itself)."""
    return root.parent / f".{root.name}{LOCK_FILE}"


@contextlib.contextmanager
def _try_lock(root: Path, blocking: bool = False):
    """Yield an open, exclusively locked lock file, or None if a live process holds the lock."""
    root.parent.mkdir(parents=True, exist_ok=True)
    fh = open(lock_path(root), "a+")  # noqa: SIM115 (kept open for the lifetime of the lock)
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            fh.close()
            yield None
            return
        yield fh
    finally:
        if not fh.closed:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()


def _recover_locked(root: Path) -> bool:
    journal = root / JOURNAL_DIR
    rolled_back = False
    if journal.is_dir():
        logger.warning("%s: rolling back an episode whose commit was interrupted", root)
        _rollback(root, journal)
        shutil.rmtree(journal)
        rolled_back = True
    _clean_staging(root)
    return rolled_back


def recover_interrupted_write(root: str | Path) -> bool:
    """Repair a dataset folder left by a killed recorder; returns True if a half-committed episode was undone.

    Safe to call at any time: a folder that a live recorder holds is left alone.
    """
    root = Path(root)
    if not root.is_dir():
        return False
    if not (root / JOURNAL_DIR).exists() and not (root / "images").exists():
        return False
    with _try_lock(root) as lock:
        if lock is None:
            logger.info("%s is being recorded by a live process; not touching it", root)
            return False
        return _recover_locked(root)


# --- appending without re-reading the whole dataset ---------------------------------------------------------


class _AppendMetadata(LeRobotDatasetMetadata):
    """Metadata opened for appending: like LeRobot's, but ``episodes`` holds only the last episode's row.

    ``LeRobotDataset.resume`` loads every episode-metadata file through ``datasets`` (an arrow cache copy per
    call); re-opening after every committed episode then costs seconds and grows with the dataset. LeRobot's
    writer (batch encoding off) only reads ``episodes[-1]`` to pick the next file and frame index, which is all
    this class provides.
    """

    def _load_metadata(self) -> None:
        self.info = load_info(self.root)
        check_version_compatibility(self.repo_id, self._version, CODEBASE_VERSION)
        self.tasks = load_tasks(self.root) if self.total_tasks > 0 else None
        self.episodes = _last_episode_row(self.root) if self.total_episodes > 0 else None
        self.stats = load_stats(self.root)


def _last_episode_row(root: Path) -> list[dict[str, Any]]:
    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: info.json counts episodes but meta/episodes holds no file")
    pf = pq.ParquetFile(files[-1])
    columns = [name for name in pf.schema_arrow.names if not name.startswith("stats/")]
    table = pf.read(columns=columns)
    return [{name: table.column(name)[table.num_rows - 1].as_py() for name in columns}]


def _open_writer(repo_id: str, root: Path) -> DatasetWriter:
    meta = _AppendMetadata(repo_id, root=root)
    return DatasetWriter(
        meta=meta,
        root=root,
        rgb_encoder=None,
        depth_encoder=None,
        encoder_threads=None,
        batch_encoding_size=1,
        initial_frames=meta.total_frames,
    )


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
            index = rec.end_episode(final_image, final_state, final_iou)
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
        lock: Any,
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
        lock_cm = _try_lock(root)
        lock = lock_cm.__enter__()
        if lock is None:
            raise DatasetLockedError(f"{root} is being recorded by another live process")
        try:
            if root.is_dir():
                _recover_locked(root)
            rec = cls(repo_id, root, fps, use_videos, image_size, goal_width, robot_type, lock_cm)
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
            lock_cm.__exit__(None, None, None)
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
        missing = [key for key in expected if key not in features]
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
            self._writer_ = _open_writer(self.repo_id, self.root)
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

    def end_episode(self, final_image: np.ndarray, final_state: np.ndarray, final_iou: float) -> int:
        """Write the terminal frame (s_T, hold action, IoU(s_T), done) and commit the episode durably.

        Returns the episode's index in the dataset.
        """
        ep = self._active()
        final_iou = self._unit(final_iou, "final_iou")
        final_state = self._vector(final_state, OBS_STATE)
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
            keyframe=False,
            correction=False,
            augment_params=None,
        )
        writer = self._writer()
        writer.add_frame(frame)
        index = self._num_episodes
        _begin_transaction(self.root)
        try:
            writer.save_episode()
            self._append_sidecar(index, ep)
            writer.finalize()  # parquet footers + episode metadata reach the disk
        except BaseException:
            # An exception (not a kill) inside the commit: undo it now, leaving the folder as it was.
            self._writer_ = None
            _recover_locked(self.root)
            self._episode = None
            raise
        _end_transaction(self.root)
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
        _clean_staging(self.root)
        self._closed = True
        self._lock.__exit__(None, None, None)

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

    def _append_sidecar(self, index: int, ep: _Episode) -> None:
        record = {
            "episode_index": index,
            "task": ep.task,
            "source": ep.source,
            "player_id": ep.player_id,
            "session": ep.session,
            "length": ep.frames + 1,
            "keyframes": ep.keyframes,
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
        return {
            OBS_IMAGE: self._image(image),
            OBS_STATE: self._vector(state, OBS_STATE),
            OBS_GOAL: goal,
            ACTION: self._vector(action, ACTION),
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

    def _vector(self, value: np.ndarray, name: str) -> np.ndarray:
        vec = np.asarray(value, dtype=np.float32).reshape(-1)
        if vec.shape != (ACTION_DIM,):
            raise ValueError(
                f"{name}: expected {ACTION_DIM} values <x, y, gamma, d>, got shape {np.shape(value)}"
            )
        if not np.all(np.isfinite(vec)):
            raise ValueError(f"{name}: values must be finite, got {vec.tolist()}")
        if np.any(vec < ABS_ACTION_LOW - _RANGE_TOL) or np.any(vec > ABS_ACTION_HIGH + _RANGE_TOL):
            raise ValueError(
                f"{name}: {vec.tolist()} outside the absolute range {ABS_ACTION_LOW.tolist()}..{ABS_ACTION_HIGH.tolist()}"
            )
        if float(vec[GAMMA_INDEX]) not in GAMMA_VALUES:
            raise ValueError(f"{name}: gamma must be one of {GAMMA_VALUES}, got {vec[GAMMA_INDEX]}")
        return np.clip(vec, ABS_ACTION_LOW, ABS_ACTION_HIGH)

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
        if not np.isfinite(v) or v < -_RANGE_TOL or v > 1 + _RANGE_TOL:
            raise ValueError(f"{name} must be an IoU in [0, 1], got {value!r}")
        return min(max(v, 0.0), 1.0)
