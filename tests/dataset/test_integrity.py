"""Damaged or edited dataset folders fail with the file and the fix, in the library and in the commands."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import record_synthetic

from lerobot_dough.dataset.integrity import DoughDatasetError
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.schema import DoughSchemaError

BIN = Path(sys.executable).parent
REPO = "local/dough_test"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("integrity") / "ds"
    record_synthetic(root, num_episodes=3, steps=2, repo_id=REPO)
    return root


def _truncate_data(root: Path) -> Path:
    path = sorted((root / "data").rglob("*.parquet"))[1]  # not the first: the schema check reads that one
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return path


def _garbage_episodes(root: Path) -> Path:
    path = sorted((root / "meta" / "episodes").rglob("*.parquet"))[0]
    path.write_bytes(b"not a parquet file\n" * 20)
    return path


def _drop_info(root: Path) -> Path:
    path = root / "meta" / "info.json"
    path.unlink()
    return path


def _goal_width(root: Path) -> Path:
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    info["features"]["observation.goal"]["shape"] = [64]
    path.write_text(json.dumps(info))
    return path


DAMAGES: dict[str, tuple[Callable[[Path], Path], type[Exception], str]] = {
    "truncated data parquet": (_truncate_data, DoughDatasetError, "is damaged .*record it again"),
    "garbage in meta/episodes": (_garbage_episodes, DoughDatasetError, "is damaged .*restore it"),
    "missing info.json": (_drop_info, DoughDatasetError, "is missing, so .* is not a LeRobot dataset folder"),
    "changed goal width": (_goal_width, DoughSchemaError, r"'observation.goal': shape is \(64,\)"),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_dataset_names_the_file(pristine: Path, tmp_path: Path, damage: str) -> None:
    root = tmp_path / "ds"
    shutil.copytree(pristine, root)
    mutate, error, pattern = DAMAGES[damage]
    path = mutate(root)
    with pytest.raises(error, match=pattern) as err:
        load_dough_dataset(REPO, root=root)
    assert str(path) in str(err.value)
    assert "huggingface.co" not in str(err.value)


def test_a_command_on_a_damaged_dataset_prints_the_file_not_a_traceback(
    pristine: Path, tmp_path: Path
) -> None:
    root = tmp_path / "ds"
    shutil.copytree(pristine, root)
    path = _truncate_data(root)
    stderr = _refused(
        tmp_path,
        "augment",
        "--method=crop",
        f"--source_repo_id={REPO}",
        f"--source_root={root}",
        "--output_repo_id=local/out",
        f"--output_root={tmp_path / 'out'}",
    )
    assert f"error: {path} is damaged" in stderr


def _refused(tmp_path: Path, *args: str) -> str:
    """``lerobot-dough ARGS`` must stop with exit code 2 and a message, not a traceback; returns its stderr."""
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", HF_LEROBOT_HOME=str(tmp_path / "home"))
    proc = subprocess.run(
        [str(BIN / "lerobot-dough"), *args], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    return proc.stderr


def test_training_checks_the_dough_schema_first(pristine: Path, tmp_path: Path) -> None:
    """The policy trainers read dough datasets through the schema check: a wrong goal width is named."""
    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.pretrain import PretrainConfig, pretrain

    root = tmp_path / "ds"
    shutil.copytree(pristine, root)
    info = _goal_width(root)
    with pytest.raises(DoughSchemaError, match=r"'observation.goal': shape is \(64,\)"):
        pretrain(
            PretrainConfig(dataset=FastDatasetConfig(repo_id=REPO, root=str(root)), output_dir=str(tmp_path))
        )
    stderr = _refused(
        tmp_path,
        "train",
        f"--dataset.repo_id={REPO}",
        f"--dataset.root={root}",
        f"--output_dir={tmp_path / 'out'}",
    )
    assert "'observation.goal': shape is (64,)" in stderr and str(info) in stderr
