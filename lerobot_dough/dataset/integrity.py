"""Damaged dataset folders, named: which file is missing or broken, and what to do about it.

LeRobot reports a folder without ``meta/info.json`` as a Hub repository it cannot reach (even with a local
root), and a truncated parquet file as an arrow error deep inside ``datasets``. These checks run before (and,
for the parquet files, after a failed) load, so the user learns which file to restore.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq

from lerobot_dough.utils.errors import DoughUserError

INFO_FILE = "meta/info.json"


class DoughDatasetError(DoughUserError):
    """A dataset folder is incomplete or damaged; the message names the file and the fix."""


def check_dataset_folder(root: Path) -> dict:
    """The parsed ``meta/info.json`` of the local dataset at ``root``, or a :class:`DoughDatasetError`."""
    root = Path(root)
    if not root.is_dir():
        raise DoughDatasetError(f"no dataset at {root}: the folder does not exist (check --root)")
    info = root / INFO_FILE
    if not info.is_file():
        raise DoughDatasetError(
            f"{info} is missing, so {root} is not a LeRobot dataset folder (a local root is never looked up "
            "on the Hub): pass the folder that holds meta/info.json, or restore the file from a copy"
        )
    try:
        data = json.loads(info.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DoughDatasetError(f"{info} is damaged ({err}); restore it from a copy of the dataset") from None
    if not isinstance(data, dict) or not isinstance(data.get("features"), dict):
        raise DoughDatasetError(f"{info} has no 'features' table; restore it from a copy of the dataset")
    return data


def first_damaged_parquet(folder: Path) -> tuple[Path, str] | None:
    """The first parquet file under ``folder`` whose footer cannot be read (truncated, overwritten), and why."""
    for path in sorted(Path(folder).rglob("*.parquet")):
        try:
            pq.read_metadata(path)
        except Exception as err:  # pyarrow raises ArrowInvalid, OSError, ... for unreadable files
            return path, str(err).split("\n", 1)[0]
    return None


def raise_if_damaged(root: Path | None, part: str, err: BaseException) -> None:
    """After ``err`` while loading ``root``'s ``part`` ("meta" or "data"): name a damaged parquet file there."""
    if root is None:
        return
    found = first_damaged_parquet(Path(root) / part)
    if found is None:
        return
    path, why = found
    fix = (
        "restore it from a copy of the dataset"
        if part == "meta"
        else "restore it from a copy, or delete the dataset and record it again"
    )
    raise DoughDatasetError(f"{path} is damaged ({why}); {fix}") from err
