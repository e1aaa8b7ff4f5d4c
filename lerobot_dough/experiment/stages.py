"""The experiment's resume engine: named stages that run once, each leaving a JSON record of its outputs in
``<output_dir>/stages/``; a rerun skips a stage whose record exists, and only when the settings are the same.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lerobot_dough.utils.errors import DoughUserError

log = logging.getLogger(__name__)

#: The settings the records were made with, next to ``stages/``.
SETTINGS_FILE = "settings.json"


class Stages:
    """Runs named stages once; a finished stage's outputs are kept as JSON so a rerun resumes."""

    def __init__(self, out: Path, force: bool) -> None:
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.force = force
        self.timings: dict[str, float] = {}

    def check_settings(self, settings: dict[str, Any]) -> None:
        """Resume only what the same settings made: the stage records are refused when the settings differ.

        The settings are kept in ``<output_dir>/settings.json``; ``--force=true`` redoes every stage with the new
        ones.
        """
        from lerobot_dough.utils.files import write_json_atomic
        from lerobot_dough.utils.resume import as_record, check_same_settings

        path = self.dir.parent / SETTINGS_FILE
        settings = as_record(settings)
        records = sorted(p.stem for p in self.dir.glob("*.json"))
        if not self.force and records:
            for name in records:  # a damaged record is named first: it is what the user must fix
                self._read(self.dir / f"{name}.json", name)
            if not path.is_file():
                raise DoughUserError(
                    f"{self.dir} holds stage records ({', '.join(records[:3])}, ...) but no {path.name}, so "
                    "it cannot tell whether they were made with this preset; pass another --output_dir, or "
                    "--force=true to redo every stage."
                )
            fix = "pass another --output_dir, or --force=true to redo every stage with these."
            stored = self._read(path, "settings")
            if "train" not in stored:  # the flat settings of before the settings tree
                raise DoughUserError(
                    f"{self.dir.parent} was made by an earlier version of the experiment, whose settings.json "
                    f"cannot be compared with these settings; {fix}"
                )
            check_same_settings(stored, settings, f"{self.dir.parent} was made", fix)
            return  # the same settings: nothing to rewrite
        write_json_atomic(path, settings, indent=1)

    def run(self, name: str, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        record = self.dir / f"{name}.json"
        if record.is_file() and not self.force:
            data = self._read(record, name)
            self.timings[name] = data.get("_seconds", 0.0)
            log.info("stage %s: done earlier, skipped", name)
            return data
        log.info("stage %s: running", name)
        return self._write(name, _timed(fn))

    def run_parallel(
        self, jobs: dict[str, tuple[Callable[..., dict[str, Any]], tuple[Any, ...]]], workers: int
    ) -> dict[str, dict[str, Any]]:
        """Stages that do not depend on each other (name -> (function, arguments)), the unfinished ones on up to
        ``workers`` processes; each record is written as its stage finishes, so an interrupted call keeps what
        finished. With one worker (or one stage to run) they run here, one after the other, as :meth:`run`;
        otherwise ``function`` and its arguments must be picklable (a module-level function)."""
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from multiprocessing import get_context

        todo = [n for n in jobs if self.force or not (self.dir / f"{n}.json").is_file()]
        if workers <= 1 or len(todo) <= 1:
            return {n: self.run(n, lambda fn=fn, args=args: fn(*args)) for n, (fn, args) in jobs.items()}
        done = {n: self.run(n, lambda: {}) for n in jobs if n not in todo}  # the records of finished stages
        with ProcessPoolExecutor(
            max_workers=min(workers, len(todo)), mp_context=get_context("spawn")
        ) as pool:
            for n in todo:
                log.info("stage %s: running", n)
            futures = {pool.submit(_timed, jobs[n][0], *jobs[n][1]): n for n in todo}
            for future in as_completed(futures):
                name = futures[future]
                done[name] = self._write(name, future.result())
        return {n: done[n] for n in jobs}

    def _write(self, name: str, data: dict[str, Any]) -> dict[str, Any]:
        """Writes a stage's record: through a temporary file and a rename, so that a kill while writing leaves
        no half record behind."""
        from lerobot_dough.utils.files import write_json_atomic

        self.timings[name] = data["_seconds"]
        write_json_atomic(self.dir / f"{name}.json", data, indent=1, default=str)
        log.info("stage %s: finished in %.0f s", name, data["_seconds"])
        return data

    @staticmethod
    def _read(record: Path, name: str) -> dict[str, Any]:
        """A finished stage's record; a damaged one (e.g. written by an older version when killed) is named."""
        try:
            data = json.loads(record.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise DoughUserError(
                f"the record of stage {name!r}, {record}, is cut short or damaged ({err}): delete it to run "
                "that stage again (or pass --force to rerun every stage)"
            ) from None
        if not isinstance(data, dict):
            raise DoughUserError(
                f"the record of stage {name!r}, {record}, holds no JSON object: delete it to run that stage again"
            )
        return data


def _timed(fn: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    """``fn(*args)`` with its wall time as ``_seconds`` (module level: it runs in worker processes too)."""
    start = time.perf_counter()
    data = fn(*args)
    data["_seconds"] = time.perf_counter() - start
    return data
