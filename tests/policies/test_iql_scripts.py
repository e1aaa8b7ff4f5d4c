"""LeRobot's own scripts with --policy.type=iql, in subprocesses (plug-in discovery, checkpoints, resume, eval)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from safetensors.torch import load_file

BIN = Path(sys.executable).parent


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def test_lerobot_train_help_lists_iql(tmp_path: Path):
    proc = _run([str(BIN / "lerobot-train"), "--help"], tmp_path)
    assert "iql" in proc.stdout


@pytest.mark.slow
def test_lerobot_train_resume_then_lerobot_eval_on_dough(dough_like_root: Path, tmp_path: Path):
    out = tmp_path / "run"
    common = [
        "--dataset.repo_id=test/dough_like",
        f"--dataset.root={dough_like_root}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.encoder_channels=[8,8,8,8]",
        "--policy.hidden_dims=[32,32]",
        "--batch_size=4",
        "--num_workers=0",
        "--log_freq=1",
        "--save_freq=2",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    _run([str(BIN / "lerobot-train"), "--policy.type=iql", "--steps=2", *common], tmp_path)
    ckpt = out / "checkpoints" / "000002"
    assert (ckpt / "pretrained_model" / "model.safetensors").is_file()
    config_path = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    proc = _run(
        [str(BIN / "lerobot-train"), f"--config_path={config_path}", "--resume=true", "--steps=3"], tmp_path
    )
    assert (out / "checkpoints" / "000003" / "pretrained_model" / "config.json").is_file()
    assert "q_loss" in proc.stdout + proc.stderr

    eval_out = tmp_path / "eval"
    _run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={out / 'checkpoints' / '000003' / 'pretrained_model'}",
            "--env.type=dough",
            "--env.fidelity=fast",
            "--env.episode_length=2",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={eval_out}",
        ],
        tmp_path,
    )
    assert list(eval_out.rglob("eval_info.json"))


def test_lerobot_train_with_the_relief_input_and_the_cosine_schedule(dent_data: Path, tmp_path: Path):
    """The pre-processor's relief step also takes lerobot-train's [current, next] frames (B, 2, ...), and
    lerobot-train takes the policy's cosine learning-rate schedule as its scheduler preset."""
    out = tmp_path / "run"
    _run(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=iql",
            "--policy.relief_input=true",
            "--policy.relief_frame=gripper",
            "--policy.optimizer_lr_schedule=cosine",
            "--dataset.repo_id=test/dent",
            f"--dataset.root={dent_data}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.encoder_channels=[8,8,8,8]",
            "--policy.hidden_dims=[32,32]",
            "--batch_size=4",
            "--num_workers=0",
            "--steps=2",
            "--save_freq=2",
            "--wandb.enable=false",
            f"--output_dir={out}",
        ],
        tmp_path,
    )
    model = out / "checkpoints" / "000002" / "pretrained_model"
    train_config = json.loads((model / "train_config.json").read_text())
    assert train_config["scheduler"]["type"] == "cosine_annealing_with_warmup"
    scheduler = json.loads((model.parent / "training_state" / "scheduler_state.json").read_text())
    assert scheduler["last_epoch"] == 2 and scheduler["_last_lr"] == [0.0]  # the end of the cosine
    config = json.loads((model / "config.json").read_text())
    assert config["relief_input"] and config["input_features"]["observation.relief"]["shape"] == [256]
    # The heads' first layers take the relief: 256 inputs more than the encoder features and the state.
    weights = load_file(str(model / "model.safetensors"))
    first = weights["actor.body.0.0.weight"]
    assert first.shape[1] == config["encoder_feature_dim"] + 4 + 256
    # lerobot-train's checkpoint carries the dough model card, with the dataset make_policy handed over.
    card = (model / "README.md").read_text()
    assert "# Model Card for iql (dough shaping)" in card and "- **test/dent**:" in card
    assert "`observation.relief` (ENV, `(256,)`) is not an input to supply" in card
    assert f"--policy.path={model} --env.type=dough" in card and "lerobot-rollout" not in card
