"""``lerobot-dough train`` takes lerobot-train's conventions: ``--policy.type=iql`` and lerobot-train config files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import draccus
import pytest

from lerobot_dough.training.train_args import translate_config
from lerobot_dough.utils.errors import DoughUserError

BIN = Path(sys.executable).parent


def _train(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    return subprocess.run(
        [str(BIN / "lerobot-dough"), "train", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )


def _checkpoint(out: Path, step: int) -> Path:
    return out / "checkpoints" / f"{step:06d}" / "pretrained_model" / "model.safetensors"


def test_other_policy_types_are_refused(point_mass_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "act"
    proc = _train(
        [
            "--policy.type",
            "act",
            "--dataset.repo_id=test/point_mass",
            f"--dataset.root={point_mass_root}",
            f"--output_dir={out}",
        ],
        tmp_path,
    )
    assert proc.returncode == 2
    assert "trains IQL only" in proc.stderr and "lerobot-train" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_lerobot_train_config_file_and_policy_type_run(point_mass_root: Path, tmp_path: Path) -> None:
    """The file is written by lerobot-train's own config class, as its checkpoints' train_config.json is."""
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_dough.policies.iql.configuration_iql import IQLConfig

    out = tmp_path / "from_config"
    cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id="test/point_mass", root=str(point_mass_root)),
        policy=IQLConfig(device="cpu", push_to_hub=False, hidden_dims=[16, 16]),
        output_dir=out,
        steps=3,
        batch_size=8,
        log_freq=1,
    )
    config_path = tmp_path / "train_config.json"
    with open(config_path, "w") as f, draccus.config_type("json"):  # as TrainPipelineConfig._save_pretrained
        draccus.dump(cfg, f, indent=2)
    saved = json.loads(config_path.read_text())
    assert saved["policy"]["type"] == "iql" and "wandb" in saved and "optimizer" in saved

    # --policy.type=iql as lerobot-train takes it; the command line still overrides the file.
    proc = _train(
        [f"--config_path={config_path}", "--policy.type=iql", "--eval_freq=0", "--steps=2"], tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _checkpoint(out, 2).is_file()
    assert "ignored" in proc.stderr and "wandb" in proc.stderr  # the dropped lerobot-train settings are named


def test_translate_config_keeps_shared_keys_and_refuses_other_policies() -> None:
    data = {
        "policy": {"type": "iql", "expectile": 0.8},
        "dataset": {"repo_id": "a/b", "video_backend": "pyav"},
        "steps": 5,
        "wandb": {"enable": False},
    }
    out = translate_config(data, "cfg")
    assert out == {"policy": {"expectile": 0.8}, "dataset": {"repo_id": "a/b"}, "steps": 5}
    assert data["policy"]["type"] == "iql"  # the caller's dict is not changed
    with pytest.raises(DoughUserError, match="trains IQL only"):
        translate_config({"policy": {"type": "diffusion"}}, "cfg")
