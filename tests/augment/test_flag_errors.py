"""Bad flags of ``augment`` and ``train-world-model`` are named before anything is written or read."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from lerobot_dough.augment.generate import AugmentConfig, augment
from lerobot_dough.dataset.loading import load_dough_dataset

BIN = Path(sys.executable).parent


def _dough(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", HF_LEROBOT_HOME=str(tmp_path / "home"))
    return subprocess.run(
        [str(BIN / "lerobot-dough"), *args], capture_output=True, text=True, env=env, timeout=300, check=False
    )


def test_train_world_model_names_a_bad_image_size(tmp_path: Path) -> None:
    proc = _dough(
        ["train-world-model", "--repo_id=local/none", f"--root={tmp_path / 'none'}", "--image_size=0"],
        tmp_path,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "error: --image_size must be >= 1, got 0" in proc.stderr
    proc = _dough(["train-world-model", "--repo_id=local/none", "--image_size=100"], tmp_path)
    assert proc.returncode == 2 and "--image_size=100 must be a multiple of 8" in proc.stderr, proc.stderr[
        -3000:
    ]


def test_a_bad_crop_scale_is_refused_and_leaves_nothing_that_blocks_the_fix(
    toy_root: Path, tmp_path: Path
) -> None:
    out = tmp_path / "crop"
    common = [
        "augment",
        "--method=crop",
        "--source_repo_id=local/toy",
        f"--source_root={toy_root}",
        "--output_repo_id=local/crop",
        f"--output_root={out}",
    ]
    proc = _dough([*common, "--crop_scale_min=0"], tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert (
        "--crop_scale_min and --crop_scale_max must satisfy 0 < min <= max <= 1, got 0.0 and 1.0"
        in proc.stderr
    )
    assert not out.exists() and not (tmp_path / "crop.parts").exists()
    # A plan left by an earlier start under which no part finished does not block the corrected run.
    parts = tmp_path / "crop.parts"
    parts.mkdir()
    (parts / "plan.json").write_text(json.dumps({"config": {"crop_scale_min": 1.5}}))
    cfg = AugmentConfig(
        source_repo_id="local/toy",
        source_root=str(toy_root),
        output_repo_id="local/crop",
        output_root=str(out),
        method="crop",
        crop_scale_min=0.6,
    )
    augment(cfg)
    assert load_dough_dataset("local/crop", root=out).num_episodes == 6


def test_parts_finished_under_other_settings_are_refused_with_the_difference(
    toy_root: Path, tmp_path: Path
) -> None:
    import pytest

    from lerobot_dough.utils.errors import DoughUserError

    out = tmp_path / "crop"
    parts = tmp_path / "crop.parts"
    parts.mkdir()
    (parts / "plan.json").write_text(json.dumps({"config": {"crop_scale_min": 0.5, "seed": 3}}))
    (parts / "part-00000.done.json").write_text("{}")  # a finished part: the plan stays
    cfg = AugmentConfig(
        source_repo_id="local/toy",
        source_root=str(toy_root),
        output_repo_id="local/crop",
        output_root=str(out),
    )
    with pytest.raises(
        DoughUserError, match=r"holds parts generated .*config\.seed: recorded 3, now 0.*to start over"
    ):
        augment(cfg)
    assert json.loads((parts / "plan.json").read_text())["config"]["seed"] == 3  # left as it was
