"""The crash-safe write under :class:`~lerobot_dough.dataset.recorder.DoughRecorder`: a journal per episode commit,
a lock per dataset folder, and the recovery of an interrupted commit.

Why it exists. LeRobot v3's writer keeps the data and episode-metadata parquet writers open across episodes
and buffers episode metadata in memory; their footers are only written by ``finalize()``. A process killed with
SIGKILL therefore leaves parquet files without a footer (unreadable) and an ``info.json`` that counts episodes
whose metadata never reached the disk: the whole dataset fails to load. The recorder instead commits every
episode as its own small transaction:

1. frames are buffered by LeRobot as usual (``add_frame``; images go to the ``images/`` staging folder);
2. ``end_episode`` writes a journal (``.dough_txn``: copies of the top-level ``meta/`` files and the list of
   existing files), then ``save_episode()`` + ``finalize()``, then deletes the journal (:func:`commit_episode`).
   On resume LeRobot starts new data/episode/video files, so finished files are never rewritten;
3. on the next episode LeRobot's ``DatasetWriter`` is re-opened on the stored metadata (like
   ``LeRobotDataset.resume``, without re-reading every episode's metadata: :func:`open_append_writer`).

After a kill *between* episodes or *mid-episode* (the usual case: nothing of LeRobot is open then) the dataset
on disk is a finalized, loadable LeRobot dataset. After a kill *during* a commit the journal is still there and
:func:`recover_interrupted_write` (run by ``DoughRecorder.create`` and ``load_dough_dataset``) rolls the
half-written episode back. An advisory lock (``.dough_lock``) next to the folder keeps two live recorders from
sharing it and keeps recovery away from a folder that a live recorder is writing.

This module knows nothing of the dough schema: it works on any LeRobot v3 dataset folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import pyarrow.parquet as pq
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
from lerobot.datasets.dataset_writer import DatasetWriter
from lerobot.datasets.io_utils import load_info, load_stats, load_tasks
from lerobot.datasets.utils import check_version_compatibility

logger = logging.getLogger(__name__)

JOURNAL_DIR = ".dough_txn"
LOCK_FILE = ".dough_lock"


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


def clean_staging(root: Path) -> None:
    """Drop what an unfinished episode leaves: staged frames and LeRobot's temporary video folders.

    Only for a folder whose lock this process holds (a closing recorder, or recovery).
    """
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
def try_lock(root: Path, blocking: bool = False) -> Iterator[IO[str] | None]:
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


def acquire_lock(root: Path) -> contextlib.ExitStack:
    """Take the folder's lock for a live recorder; closing the returned stack releases it.

    Raises :class:`DatasetLockedError` if another live process holds it. The lock dies with the process.
    """
    stack = contextlib.ExitStack()
    if stack.enter_context(try_lock(root)) is None:
        stack.close()
        raise DatasetLockedError(f"{root} is being recorded by another live process")
    return stack


def recover_locked(root: Path) -> bool:
    """Roll back an interrupted commit and drop staged frames of a folder whose lock the caller holds."""
    journal = root / JOURNAL_DIR
    rolled_back = False
    if journal.is_dir():
        logger.warning("%s: rolling back an episode whose commit was interrupted", root)
        _rollback(root, journal)
        shutil.rmtree(journal)
        rolled_back = True
    clean_staging(root)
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
    with try_lock(root) as lock:
        if lock is None:
            logger.info("%s is being recorded by a live process; not touching it", root)
            return False
        return recover_locked(root)


def commit_episode(root: Path, writer: DatasetWriter, write_side_files: Callable[[], None]) -> None:
    """Commit the episode buffered in ``writer`` durably, as one transaction (step 2 of the module docstring).

    ``write_side_files`` writes what belongs to the episode besides LeRobot's files (inside the transaction,
    so a rollback removes it too). An exception (not a kill) inside the commit rolls it back at once, leaving
    the folder as it was. Either way ``writer`` is finalized or broken afterwards: open a new one with
    :func:`open_append_writer` for the next episode. The caller holds the folder's lock.
    """
    _begin_transaction(root)
    try:
        writer.save_episode()
        write_side_files()
        writer.finalize()  # parquet footers + episode metadata reach the disk
    except BaseException:
        recover_locked(root)
        raise
    _end_transaction(root)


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


def open_append_writer(repo_id: str, root: Path) -> DatasetWriter:
    """LeRobot's writer re-opened on the stored metadata of ``root``, appending after its last episode."""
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
