"""The dough side files, rebuilt from the columns when a tool that does not know them left them out.

LeRobot's tools (``lerobot-edit-dataset`` split / merge / delete_episodes, ``aggregate_datasets``) write a new
folder with LeRobot's files only: the frames with all their columns, ``meta/info.json``, ``meta/stats.json``,
``meta/tasks.parquet`` and ``meta/episodes/``. They drop

- ``meta/dough_episodes.jsonl`` (one record per episode),
- ``meta/dough_splits.json`` (the train/test split),
- ``meta/dough_collect_summary.json`` (the reward and final-IoU summary),
- ``assets/reward_histogram.png`` and the card ``README.md``.

Everything these hold that matters is in what LeRobot carries along: the per-frame columns ``source``,
``session``, ``player_id`` and ``keyframe`` (constant over an episode, except the keyframes), the episode's task,
the rewards. :func:`restore_side_files` rebuilds the missing files from them; :func:`load_dough_dataset` runs it
when a dataset with the dough bookkeeping columns has episodes that ``meta/dough_episodes.jsonl`` does not
list (a folder a stock tool wrote, or one recorded into after such an edit). What cannot be rebuilt: the
free-form ``meta`` of each episode record is reduced to what the columns tell (``method`` of an augmented
episode, ``practice`` task of a practice episode; ``restored: true`` marks such a record; the goal's x offset
and the demonstrator's profile are gone), and the split is a new one of the edited dataset (``make_splits``,
seed 0), not the original's held-out episodes.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import KEYFRAME, PLAYER_ID, SESSION, SOURCE, SOURCE_CODES, TRUNCATED
from lerobot_dough.utils.files import write_json_atomic, write_text_atomic

logger = logging.getLogger(__name__)

#: Columns a rebuilt episode record is made of (datasets without them get no rebuilt side files).
RECORD_COLUMNS: tuple[str, ...] = (SOURCE, SESSION, PLAYER_ID, KEYFRAME)


def _read_sidecar(root: Path) -> dict[int, dict[str, Any]]:
    from lerobot_dough.dataset.recorder import EPISODES_SIDECAR

    path = root / EPISODES_SIDECAR
    if not path.is_file():
        return {}
    records: dict[int, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            record = json.loads(line)
            records[int(record["episode_index"])] = record
    return records


def _restored_meta(source: int, session: int) -> dict[str, Any]:
    """The part of an episode's free-form ``meta`` that its columns tell."""
    from lerobot_dough.dataset.collect import PRACTICE_SESSION
    from lerobot_dough.dataset.practice import practice_task

    meta: dict[str, Any] = {"restored": True}
    if source in (SOURCE_CODES["crop"], SOURCE_CODES["model"]):
        meta["method"] = "crop" if source == SOURCE_CODES["crop"] else "model"
    elif source == SOURCE_CODES["scripted"] and session >= PRACTICE_SESSION:
        meta["practice"] = practice_task(session - PRACTICE_SESSION).task_id
    return meta


def episode_records(ds: LeRobotDataset) -> list[dict[str, Any]]:
    """One ``meta/dough_episodes.jsonl`` record per episode of ``ds``: the stored one where the file lists the
    episode, else rebuilt from the columns."""
    from lerobot_dough.dataset.splits import _episode_tasks

    stored = _read_sidecar(Path(ds.root))
    # the episode's end (a time limit or a true end) where the dataset has the column (older ones do not)
    extra = [TRUNCATED] if TRUNCATED in ds.meta.features else []
    cols = ds.hf_dataset.select_columns(["episode_index", *RECORD_COLUMNS, *extra]).with_format("numpy")[:]
    episode = np.asarray(cols["episode_index"]).reshape(-1)
    tasks = _episode_tasks(ds)
    records = []
    for e in range(ds.meta.total_episodes):
        if e in stored:
            records.append(stored[e])
            continue
        rows = np.flatnonzero(episode == e)
        first = int(rows[0])
        source = int(np.asarray(cols[SOURCE][first]).reshape(-1)[0])
        session = int(np.asarray(cols[SESSION][first]).reshape(-1)[0])
        keyframe = np.asarray(cols[KEYFRAME][rows]).reshape(-1).astype(bool)
        end = {"truncated": bool(np.asarray(cols[TRUNCATED][rows[-1]]).reshape(-1)[0])} if extra else {}
        records.append(
            {
                "episode_index": e,
                "task": tasks[e],
                "source": source,
                "player_id": str(np.asarray(cols[PLAYER_ID][first]).reshape(-1)[0]),
                "session": session,
                "length": len(rows),
                "keyframes": np.flatnonzero(keyframe).tolist(),
                "meta": _restored_meta(source, session),
                **end,
            }
        )
    return records


def needs_restoring(ds: LeRobotDataset) -> bool:
    """Whether ``ds`` has the columns to rebuild from and episodes its ``meta/dough_episodes.jsonl`` lacks."""
    if not all(key in ds.meta.features for key in RECORD_COLUMNS):
        return False  # not written by a dough producer: there is nothing to rebuild from
    return set(_read_sidecar(Path(ds.root))) != set(range(ds.meta.total_episodes))


def restore_side_files(ds: LeRobotDataset) -> list[str]:
    """Write the side files ``ds``'s folder lacks (see the module docstring); returns their paths in the folder.

    The episode records are completed (stored records are kept); the split, the summary, the histogram and
    the card are written where missing. A split needs at least two episodes.
    """
    from lerobot_dough.dataset.collect import SUMMARY_FILE, collection_summary
    from lerobot_dough.dataset.hub import CARD_FILE, HISTOGRAM_FILE, reward_histogram, write_dataset_card
    from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
    from lerobot_dough.dataset.splits import SPLITS_FILE, make_splits

    root = Path(ds.root)
    written = []
    if needs_restoring(ds):
        lines = [json.dumps(r) for r in episode_records(ds)]
        write_text_atomic(root / EPISODES_SIDECAR, "\n".join(lines) + "\n")
        written.append(EPISODES_SIDECAR)
    if not (root / SPLITS_FILE).is_file() and ds.meta.total_episodes >= 2:
        write_json_atomic(root / SPLITS_FILE, make_splits(ds, seed=0, write=False), indent=2)
        written.append(SPLITS_FILE)
    if not (root / SUMMARY_FILE).is_file():
        write_json_atomic(root / SUMMARY_FILE, collection_summary(ds), indent=1)
        written.append(SUMMARY_FILE)
    if not (root / CARD_FILE).is_file():
        write_dataset_card(ds)  # draws the histogram too
        written += [HISTOGRAM_FILE, CARD_FILE]
    elif not (root / HISTOGRAM_FILE).is_file():
        reward_histogram(ds)
        written.append(HISTOGRAM_FILE)
    if written:
        logger.info(
            "%s: rebuilt the dough side files that a tool which does not know them left out "
            "(lerobot-edit-dataset, aggregate_datasets): %s",
            root,
            ", ".join(written),
        )
    return written
