"""``collect`` never replaces a dataset it did not write, and resumes only with the settings it recorded with."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import record_synthetic

from lerobot_dough.dataset.collect import CollectConfig, collect
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
from lerobot_dough.utils.errors import CollectSettingsError

BIN = Path(sys.executable).parent


def _tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_collect_into_an_existing_dataset_refuses_and_keeps_it(tmp_path: Path) -> None:
    root = tmp_path / "recorded"
    record_synthetic(root, num_episodes=4, steps=2, repo_id="local/recorded")
    before = _tree_digest(root)
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", HF_LEROBOT_HOME=str(tmp_path / "home"))
    proc = subprocess.run(
        [
            str(BIN / "lerobot-dough"),
            "collect",
            "--repo_id=local/recorded",
            f"--root={root}",
            "--max_steps=1",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 2, (proc.stdout[-2000:], proc.stderr[-4000:])
    assert "Traceback" not in proc.stderr
    assert str(root) in proc.stderr and "never replaces a dataset" in proc.stderr
    assert "4 episodes" in proc.stderr
    assert _tree_digest(root) == before
    assert not (tmp_path / "recorded.shards").exists()


def _cfg(root: Path, **kw) -> CollectConfig:
    base = {"repo_id": "local/resume", "root": str(root), "goals": ("block",), "max_steps": 1, "workers": 1}
    return CollectConfig(**{**base, **kw})


def test_resume_checks_the_settings_and_never_duplicates_sessions(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    collect(_cfg(root, num_sessions=1))
    first = _tree_digest(root)
    # Another worker count would move sessions to other shards (and play one twice); another seed would
    # silently hand back the old data: both are refused, naming the difference and the flags that resume.
    with pytest.raises(CollectSettingsError, match=r"workers: recorded 1, now 2.*--workers=1"):
        collect(_cfg(root, num_sessions=2, workers=2))
    with pytest.raises(CollectSettingsError, match=r"seed: recorded 0, now 3.*--seed=0"):
        collect(_cfg(root, num_sessions=2, seed=3))
    with pytest.raises(CollectSettingsError, match=r"max_steps: recorded 1, now 2"):
        collect(_cfg(root, num_sessions=2, max_steps=2))
    assert _tree_digest(root) == first
    # The same settings resume: one more session is played, the first is not played again.
    collect(_cfg(root, num_sessions=2))
    ds = load_dough_dataset("local/resume", root=root)
    assert ds.num_episodes == 2
    lines = (root / EPISODES_SIDECAR).read_text().splitlines()
    assert sorted(json.loads(line)["session"] for line in lines) == [0, 1]


def test_a_collection_whose_shards_are_gone_is_kept(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    collect(_cfg(root, num_sessions=1))
    shutil.rmtree(tmp_path / "ds.shards")
    before = _tree_digest(root)
    with pytest.raises(CollectSettingsError, match=r"shards .* are gone"):
        collect(_cfg(root, num_sessions=1))
    assert _tree_digest(root) == before


def test_collect_flags_are_checked_before_anything_runs() -> None:
    with pytest.raises(ValueError, match=r"--seed must be in \[0, 2\*\*32\), got -1"):
        CollectConfig(seed=-1)
    with pytest.raises(ValueError, match="--fidelity must be one of"):
        CollectConfig(fidelity="ultra")


def test_practice_episodes_resume_in_their_own_sessions(tmp_path: Path) -> None:
    root = tmp_path / "practice"
    collect(_cfg(root, num_sessions=1, practice_episodes=1, practice_max_steps=2))
    with pytest.raises(CollectSettingsError, match=r"practice_max_steps: recorded 2, now 3"):
        collect(_cfg(root, num_sessions=1, practice_episodes=2, practice_max_steps=3))
    # More practice episodes resume: the first is not played again, the new one is the next task (place_l).
    collect(_cfg(root, num_sessions=1, practice_episodes=2, practice_max_steps=2))
    lines = [json.loads(line) for line in (root / EPISODES_SIDECAR).read_text().splitlines()]
    practice = sorted((r["session"], r["meta"]["practice"]) for r in lines if "practice" in r.get("meta", {}))
    assert practice == [(1_000_000, "place_r"), (1_000_001, "place_l")], lines
    assert sorted(r["session"] for r in lines) == [0, 1_000_000, 1_000_001]
