"""README commands a LeRobot user trips on, typed as the README has them: the real console scripts, in a subprocess.

The README's command list against ``lerobot-dough --help``; its CPU training route (pre-trained frozen encoder,
cached features); the model card's evaluation lines at the data's fidelity; ``configs/train/iql.yaml``'s
DataLoader workers; ``lerobot-edit-dataset`` and the rebuilt side files; video decoding without tracebacks
(``lerobot-info``, ``lerobot-dataset-viz``); docs/tasks.md's gymnasium loop. Sizes are made small by flags
appended after the documented ones (the last of a repeated flag wins).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).parents[1]
BIN = Path(sys.executable).parent
README = REPO / "README.md"
#: One xdist worker runs them all: they share the module's collected dataset and trained checkpoint.
pytestmark = pytest.mark.xdist_group("readme_cpu_route")
#: What LeRobot prints when torchcodec cannot load FFmpeg (its ~100-line traceback and the pyav fallback).
DECODER_FAILURE = ("Traceback", "Could not load libtorchcodec", "Falling back to 'pyav'")


def _env(cwd: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    env["HF_LEROBOT_HOME"] = str(cwd / "lerobot_home")
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"  # as in a shell with the environment active
    return env


def _run(words: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(words, cwd=cwd, env=_env(cwd), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, (words, proc.stdout[-3000:], proc.stderr[-5000:])
    return proc


def _readme_commands(program: str, text: str | None = None) -> list[list[str]]:
    """The README's bash-block command lines that start with ``program``, split as a shell splits them."""
    text = README.read_text() if text is None else text
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.DOTALL):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] == program:
                commands.append(words)
    return commands


def _readme_command(program: str, *starts: str) -> list[str]:
    (command,) = [c for c in _readme_commands(program) if c[1 : 1 + len(starts)] == list(starts)]
    return command


def test_readme_lists_every_command_of_lerobot_dough_help(tmp_path: Path) -> None:
    """README's list, ``lerobot-dough --help`` and ``COMMANDS`` agree: a command added or removed shows here."""
    from lerobot_dough.scripts.cli import COMMANDS

    text = " ".join(README.read_text().split())
    listed = re.search(r"`lerobot-dough --help` lists all commands \((.*?)\);", text)
    assert listed, "the README's sentence listing the commands is gone"
    in_readme = re.findall(r"`([a-z-]+)`", listed.group(1))
    out = _run([str(BIN / "lerobot-dough"), "--help"], tmp_path).stdout
    in_help = re.findall(r"^  ([a-z][a-z-]*)  ", out, flags=re.MULTILINE)
    assert in_help == list(COMMANDS)
    assert in_readme == in_help


@pytest.fixture(scope="module")
def checkout(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder laid out like a checkout (``configs/``) where the README's collect command ran, with videos."""
    from lerobot_dough.constants import CONFIGS_DIR

    cwd = tmp_path_factory.mktemp("readme_cpu")
    (cwd / "configs").symlink_to(CONFIGS_DIR)
    small = ["--num_sessions=2", "--goals=[block]", "--max_steps=3", "--workers=1", "--use_videos=true"]
    _run([*_readme_command("lerobot-dough", "collect"), *small], cwd)
    return cwd


@pytest.fixture(scope="module")
def cpu_trained(checkout: Path) -> Path:
    """The README's CPU route: its pretrain command, then its train command (small sizes); the checkpoint."""
    pretrain = _readme_command("lerobot-dough", "pretrain")
    train = _readme_command("lerobot-dough", "train")
    _run([*pretrain, "--epochs=1", "--batch_size=4"], checkout)
    _run([*train, "--steps=2", "--batch_size=4", "--log_freq=1", "--eval_freq=0"], checkout)
    return checkout / "outputs" / "train" / "iql_fast" / "checkpoints" / "last" / "pretrained_model"


@pytest.mark.slow
def test_readme_training_command_is_the_cpu_route(checkout: Path, cpu_trained: Path) -> None:
    """The documented fast-trainer command trains IQL's heads on the frozen pre-trained encoder's cached
    features, not on images end to end (1-3 s a step on these CPUs)."""
    config = json.loads((cpu_trained / "config.json").read_text())
    assert config["freeze_encoder"] is True and config["pretrained_encoder_path"]
    assert (checkout / config["pretrained_encoder_path"]).is_file()
    assert list((checkout / "outputs" / "features").glob("*.safetensors"))  # features computed once, kept
    # The end-to-end route is still documented, marked as the GPU's.
    assert _readme_command("lerobot-train", "--policy.type=iql")


def _card_blocks(card: str) -> list[list[str]]:
    return [
        shlex.split(b.replace("\\\n", " ")) for b in re.findall(r"```bash\n(.*?)```", card, flags=re.DOTALL)
    ]


@pytest.mark.slow
def test_model_card_eval_lines_run_at_the_fidelity_of_its_table_and_data(
    checkout: Path, cpu_trained: Path
) -> None:
    from lerobot_dough.policies.iql.model_card import CARD_FILE

    collected = json.loads((checkout / "outputs/data/dough_src/meta/dough_collect_settings.json").read_text())
    assert collected["fidelity"] == "fast"  # the quick preset's
    lerobot_eval, dough_evaluate = _card_blocks((cpu_trained / CARD_FILE).read_text())
    assert "--env.fidelity=fast" in lerobot_eval and "--fidelity=fast" in dough_evaluate

    # The card's evaluate line fills the table; the table and the card's lerobot-eval line then say `fast`.
    small = [
        "--tasks=[dent]",
        "--n_attempts=1",
        "--save_gifs=false",
        "--workers=1",
        "--update_model_cards=true",
    ]
    _run([*dough_evaluate, *small], checkout)
    card = (cpu_trained / CARD_FILE).read_text()
    assert "fidelity\n`fast`" in card or "fidelity `fast`" in " ".join(card.split()), card
    lerobot_eval, _ = _card_blocks(card)
    _run([*lerobot_eval, "--env.episode_length=2", "--eval.n_episodes=1"], checkout)
    metrics = json.loads((checkout / "outputs" / "eval" / "dent" / "dough_metrics.json").read_text())
    assert metrics["env"]["fidelity"] == "fast"


@pytest.mark.slow
def test_iql_train_config_starts_no_more_loader_workers_than_a_2_core_machine_has(checkout: Path) -> None:
    """``lerobot-train --config_path=configs/train/iql.yaml`` as the README types it (LeRobot's default is 4)."""
    import yaml

    workers = yaml.safe_load((checkout / "configs" / "train" / "iql.yaml").read_text())["num_workers"]
    assert 1 <= workers <= 2
    (command,) = [c for c in _readme_commands("lerobot-train") if "--config_path=configs/train/iql.yaml" in c]
    small = [
        "--steps=1",
        "--batch_size=4",
        "--save_freq=1",
        "--log_freq=1",
        "--output_dir=outputs/train/iql_yaml",
    ]
    proc = _run([*command, *small], checkout)
    assert f"'num_workers': {workers}," in proc.stdout + proc.stderr
    assert (checkout / "outputs/train/iql_yaml/checkpoints/last/pretrained_model/model.safetensors").is_file()


@pytest.mark.slow
def test_edited_dataset_gets_its_side_files_and_card_back_in_one_log_line(checkout: Path) -> None:
    from lerobot_dough.dataset.hub import CARD_FILE

    _run(_readme_command("lerobot-edit-dataset"), checkout)
    part = checkout / "outputs" / "data" / "dough_part"
    assert not (part / CARD_FILE).exists()  # LeRobot's files only
    train = [
        "lerobot-dough",
        "train",
        "--dataset.repo_id=local/dough_part",
        f"--dataset.root={part}",
        "--output_dir=outputs/train/iql_part",
        "--steps=1",
        "--batch_size=2",
        "--eval_freq=0",
        "--test_fraction=0",
    ]
    out = _run(train, checkout).stderr
    lines = [line for line in out.splitlines() if "rebuilt the dough side files" in line]
    assert len(lines) == 1 and "lerobot-edit-dataset" in lines[0] and CARD_FILE in lines[0], out[-3000:]
    assert "episodes: 1, transitions:" in (part / CARD_FILE).read_text()


@pytest.mark.slow
def test_video_decoding_prints_no_traceback(checkout: Path) -> None:
    """torchcodec loads FFmpeg's libraries (``make setup`` installs Debian's ffmpeg): no page of tracebacks."""
    info = _run(["lerobot-info", "--help"], checkout)
    assert not any(text in info.stdout + info.stderr for text in DECODER_FAILURE), info.stderr[-3000:]
    assert "Torchcodec version" in info.stdout

    (viz,) = _readme_commands("lerobot-dataset-viz")
    videos = list((checkout / "outputs" / "data" / "dough_src" / "videos").rglob("*.mp4"))
    assert videos  # a dataset whose frames are decoded from video
    proc = _run([*viz, "--save", "1", "--output-dir", "viz", "--num-workers", "0"], checkout)
    assert not any(text in proc.stdout + proc.stderr for text in DECODER_FAILURE), proc.stderr[-3000:]
    assert (checkout / "viz" / "local_dough_src_episode_0.rrd").stat().st_size > 10_000


@pytest.mark.slow
def test_docs_gymnasium_loop_runs_a_checkpoint_in_the_env(checkout: Path, cpu_trained: Path) -> None:
    """docs/tasks.md's Python loop (gymnasium.make + LeRobot's preprocess_observation + the env processors)."""
    text = (REPO / "docs" / "tasks.md").read_text()
    section = text[text.index("### A policy in the gymnasium env from Python") :]
    (script,) = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)[:1]
    proc = _run([sys.executable, "-c", script], checkout)
    assert "IoU after 2 steps" in proc.stdout, proc.stdout[-2000:]
