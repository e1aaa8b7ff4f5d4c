"""Stage records of ``lerobot-dough experiment``: written whole or not at all, and a damaged one is named."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_dough.experiment.stages import Stages
from lerobot_dough.utils.errors import DoughUserError

BIN = Path(sys.executable).parent

#: A child process that records one stage with a 64-byte file-size limit (a full disk, a kill mid-write).
FULL_DISK_CHILD = """
import resource, signal, sys
from pathlib import Path
from lerobot_dough.experiment.stages import Stages
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond the limit then fails with EFBIG
stages = Stages(Path(sys.argv[1]), force=False)
resource.setrlimit(resource.RLIMIT_FSIZE, (64, 64))
stages.run("collect", lambda: {"root": "x" * 500, "episodes": 20})
"""


def test_a_failed_write_leaves_no_half_record_and_the_stage_runs_again(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", FULL_DISK_CHILD, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0 and "File too large" in proc.stderr, proc.stderr[-2000:]
    assert [p.name for p in (tmp_path / "stages").iterdir()] == []  # neither the record nor a temporary file
    ran = []
    data = Stages(tmp_path, force=False).run("collect", lambda: ran.append(1) or {"episodes": 20})
    assert ran == [1] and data["episodes"] == 20
    assert Stages(tmp_path, force=False).run("collect", lambda: pytest.fail("ran twice"))["episodes"] == 20


def test_a_record_cut_short_is_named_with_the_fix(tmp_path: Path) -> None:
    stages = tmp_path / "stages"
    stages.mkdir()
    (stages / "collect.json").write_text('{\n "repo_id": "local/dough_src",\n "root": "outp')
    with pytest.raises(DoughUserError, match=r"stage 'collect'.*collect\.json.*cut short.*delete it"):
        Stages(tmp_path, force=False).run("collect", lambda: {})
    # The command says the same, without a traceback.
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", HF_LEROBOT_HOME=str(tmp_path / "home"))
    proc = subprocess.run(
        [str(BIN / "lerobot-dough"), "experiment", f"--output_dir={tmp_path}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and str(stages / "collect.json") in proc.stderr


def _pid_stage(tag: str) -> dict:
    """A stage run in a worker process (module level: the worker imports it by name)."""
    return {"tag": tag, "pid": os.getpid()}


def _must_not_run(tag: str) -> dict:
    raise AssertionError(f"stage {tag} ran although its record exists")


def test_parallel_stages_run_in_workers_write_their_records_and_resume(tmp_path: Path) -> None:
    stages = Stages(tmp_path, force=False)
    stages.run("round1_s2", lambda: {"tag": "earlier"})  # finished before: read back, not run again
    jobs = {
        "round1_s0": (_pid_stage, ("a",)),
        "round1_s1": (_pid_stage, ("b",)),
        "round1_s2": (_must_not_run, ("c",)),
    }
    done = stages.run_parallel(jobs, workers=2)
    assert list(done) == list(jobs)  # in the order asked, whatever the order they finished in
    assert [done[n]["tag"] for n in jobs] == ["a", "b", "earlier"]
    assert os.getpid() not in {done["round1_s0"]["pid"], done["round1_s1"]["pid"]}
    assert all(done[n]["_seconds"] >= 0 and n in stages.timings for n in jobs)
    # every stage has its record now: a rerun runs none of them, one worker or two
    again = {n: (_must_not_run, (n,)) for n in jobs}
    for workers in (1, 2):
        resumed = Stages(tmp_path, force=False).run_parallel(again, workers=workers)
        assert {n: r["tag"] for n, r in resumed.items()} == {n: done[n]["tag"] for n in jobs}
    # one worker: here, in this process
    mine = Stages(tmp_path / "one", force=False).run_parallel({"x": (_pid_stage, ("x",))}, workers=1)
    assert mine["x"]["pid"] == os.getpid()
