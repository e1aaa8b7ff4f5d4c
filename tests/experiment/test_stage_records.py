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
