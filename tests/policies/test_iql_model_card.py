"""The dough model card: written with every checkpoint, pushed by LeRobot's ``push_model_to_hub``, updated by an
evaluation of the same weights, and its commands run as documented."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from huggingface_hub import HfApi, ModelCard
from iql_data import tiny_checkpoint

from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.model_card import (
    CARD_FILE,
    EVALUATION_FILE,
    evaluation_record,
    record_evaluation,
    run_commands,
)
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.reward.metrics import AttemptResult

BIN = Path(sys.executable).parent


def _rows(text: str, section: str) -> list[str]:
    """The table rows of one ``## `` section of a card."""
    part = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return [line for line in part.splitlines() if line.startswith("| ")]


def skeleton(text: str) -> list[str]:
    """A card's headings and table header rows: what any card of one generator shares."""
    lines = text.splitlines()
    return [
        line
        for i, line in enumerate(lines)
        if line.startswith("#") or (i + 1 < len(lines) and lines[i + 1].startswith("| ---"))
    ]


def _blocks(text: str, language: str) -> list[str]:
    return [b.split("```", 1)[0] for b in text.split(f"```{language}\n")[1:]]


def test_every_checkpoint_carries_the_dough_card(dough_like_root: Path, tmp_path: Path) -> None:
    model = tiny_checkpoint(dough_like_root, tmp_path / "run", relief_input=True)
    card = ModelCard.load(model / CARD_FILE)
    assert card.data.library_name == "lerobot" and card.data.pipeline_tag == "robotics"
    assert card.data.datasets == ["test/dough_like"] and "iql" in card.data.tags
    inputs = _rows(card.text, "What the policy expects")
    config = json.loads((model / "config.json").read_text())
    # The inputs to supply: the config's, without the bookkeeping column and the derived relief.
    expected = [k for k in config["input_features"] if k not in ("observation.iou", "observation.relief")]
    assert [row.split("`")[1] for row in inputs[2:] if row.startswith("| `")][: len(expected)] == expected
    assert not any("observation.iou" in row or "observation.relief" in row for row in inputs)
    assert "`observation.relief` (ENV, `(256,)`) is not an input to supply" in card.text
    assert "Not inputs, though the dataset has them: `observation.iou`" in card.text
    assert "lerobot-rollout" not in card.text and "--robot.port" not in card.text
    assert "- **test/dough_like**: 3 episodes, 21 frames at 5 FPS" in card.text
    assert "_No evaluation results yet._" in card.text
    assert "| Trainer | `lerobot-dough train` |" in card.text and "| Training steps | 3 |" in card.text
    (lerobot_eval, dough_evaluate) = _blocks(card.text, "bash")
    assert f"--policy.path={model} --env.type=dough --env.task=dent" in lerobot_eval
    assert "--env.action_mode" not in lerobot_eval  # absolute actions: the env's default
    assert f"'--policies=[iql={model}]'" in dough_evaluate
    # The last checkpoint (the symlink's target) has it too.
    assert (model.parents[1] / "last" / "pretrained_model" / CARD_FILE).read_text() == card.content


def test_an_evaluation_belongs_to_the_weights_it_measured(dough_like_root: Path, tmp_path: Path) -> None:
    model = tiny_checkpoint(dough_like_root, tmp_path / "run")
    results = [
        AttemptResult("iql", "dent", 0, (0.2, 0.5, 0.4)),
        AttemptResult("iql", "dent", 1, (0.3, 0.3, 0.3)),
        AttemptResult("iql", "cut", 0, (0.1, 0.0)),
        AttemptResult("random_s0", "dent", 0, (0.2, 0.1)),
        AttemptResult("random_s0", "cut", 0, (0.1, 0.1)),
    ]
    settings = {"n_attempts": 2, "fidelity": "fast", "seed": 7, "where": "the simulated cell"}
    record_evaluation(model, evaluation_record(results, "iql", ["random_s0"], settings))
    text = (model / CARD_FILE).read_text()
    assert "(2 attempt(s) per task, fidelity\n`fast`, start-state seeds from 7)" in text
    assert _rows(text, "Evaluation")[2:] == [
        "| dent | 2 | +0.100 | +0.150 | -0.100 |",  # last: (0.2 + 0.0) / 2, best: (0.3 + 0.0) / 2
        "| cut | 1 | -0.100 | +0.000 | +0.000 |",
        "| **mean** | 3 | +0.000 | +0.075 | -0.050 |",
    ]
    assert "| Trainer | `lerobot-dough train` |" in text and "| Training steps | 3 |" in text
    # The committed example (docs/examples/make_examples.py) is this generator's card.
    example = (Path(__file__).parents[2] / "docs" / "examples" / "model_card.md").read_text()
    assert skeleton(example) == skeleton(text)

    # Other weights saved into the same folder: the stored evaluation is not theirs.
    policy = IQLPolicy.from_pretrained(model)
    with torch.no_grad():
        next(policy.parameters()).add_(1.0)
    policy.save_pretrained(model)
    assert (model / EVALUATION_FILE).is_file() and "_No evaluation results yet._" in (
        model / CARD_FILE
    ).read_text()


def test_the_card_shows_the_practised_and_the_held_out_table(dough_like_root: Path, tmp_path: Path) -> None:
    """One table per split and task set: a held-out task's row is the mean over its variants; evaluating a
    task set again replaces its table; an older single-table file still reads."""
    model = tiny_checkpoint(dough_like_root, tmp_path / "run")
    practised = [
        AttemptResult("iql", "dent", 0, (0.2, 0.5, 0.4)),
        AttemptResult("random_s0", "dent", 0, (0.2, 0.1)),
    ]
    heldout = [
        AttemptResult("iql", "dent@test_left", 0, (0.2, 0.4)),  # last +0.2
        AttemptResult("iql", "dent@test_right", 0, (0.2, 0.2)),  # last +0.0
        AttemptResult("random_s0", "dent@test_left", 0, (0.2, 0.0)),
        AttemptResult("random_s0", "dent@test_right", 0, (0.2, 0.0)),
    ]
    base = {
        "n_attempts": 1,
        "fidelity": "fast",
        "seed": 5000000,
        "split": "test",
        "where": "the simulated cell",
    }
    record_evaluation(
        model, evaluation_record(practised, "iql", ["random_s0"], {**base, "task_set": "practised"})
    )
    # an older file: the practised table alone, at the file's top level
    old = json.loads((model / EVALUATION_FILE).read_text())
    (model / EVALUATION_FILE).write_text(
        json.dumps({**old["evaluations"][0], "weights_sha256": old["weights_sha256"]})
    )
    record_evaluation(
        model, evaluation_record(heldout, "iql", ["random_s0"], {**base, "task_set": "heldout"})
    )
    text = (model / CARD_FILE).read_text()
    assert "on the 8 tasks at their start states, test split (1 attempt(s) per task," in text
    flat = " ".join(text.split())
    assert (
        "on the held-out task variants (a task's row: the mean over its variants), test split (1 attempt(s) per variant,"
        in flat
    )
    rows = [line for line in text.splitlines() if line.startswith("| dent |")]
    assert rows == ["| dent | 1 | +0.200 | +0.300 | -0.100 |", "| dent | 2 | +0.100 | +0.100 | -0.200 |"]
    # the practised task set again, with other numbers: its table is replaced, the held-out one kept
    again = [AttemptResult("iql", "dent", 0, (0.2, 0.2)), AttemptResult("random_s0", "dent", 0, (0.2, 0.1))]
    record_evaluation(
        model, evaluation_record(again, "iql", ["random_s0"], {**base, "task_set": "practised"})
    )
    rows = [line for line in (model / CARD_FILE).read_text().splitlines() if line.startswith("| dent |")]
    assert rows == ["| dent | 1 | +0.000 | +0.000 | -0.100 |", "| dent | 2 | +0.100 | +0.100 | -0.200 |"]
    assert [e["task_set"] for e in json.loads((model / EVALUATION_FILE).read_text())["evaluations"]] == [
        "practised",
        "heldout",
    ]


@pytest.mark.parametrize("output_to", ["relative", "absolute"])
def test_no_checkpoint_needs_an_env_action_mode(output_to: str) -> None:
    """Checkpoints of the older format said ``output_to``; every post-processor now hands out absolute actions,
    the env's default."""
    lerobot_eval = run_commands(IQLConfig(output_to=output_to), "m")["lerobot_eval"]
    assert "--env.type=dough --env.task=dent \\" in lerobot_eval and "action_mode" not in lerobot_eval


def test_the_hub_push_uploads_the_dough_card(dough_like_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """LeRobot's own push path (what lerobot-train calls at the end) with the upload replaced."""
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    meta = LeRobotDatasetMetadata("test/dough_like", root=dough_like_root)
    config = IQLConfig(device="cpu", hidden_dims=(32, 32), encoder_channels=(8, 8, 16, 16))
    config.repo_id = "someone/iql_dough"
    policy = make_policy(config, ds_meta=meta)
    cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id="test/dough_like"), policy=config, steps=5)
    uploaded: dict[str, str] = {}

    def upload_folder(self, **kw):
        uploaded.update({"card": (Path(kw["folder_path"]) / CARD_FILE).read_text(), "repo": kw["repo_id"]})
        return type("Info", (), {"repo_url": type("Url", (), {"url": "https://hub/someone/iql_dough"})()})()

    monkeypatch.setattr(
        HfApi, "create_repo", lambda self, **kw: type("Repo", (), {"repo_id": kw["repo_id"]})()
    )
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    monkeypatch.setattr(ModelCard, "validate", lambda self, repo_type=None: None)  # asks the Hub
    policy.push_model_to_hub(cfg, dataset_meta=meta)
    card = uploaded["card"]
    assert uploaded["repo"] == "someone/iql_dough" and "# Model Card for iql (dough shaping)" in card
    assert "--policy.path=someone/iql_dough --env.type=dough" in card
    assert "| Trainer | `lerobot-train` |" in card and "| Training steps | 5 |" in card
    assert "- **test/dough_like**: 3 episodes" in card and "lerobot-rollout" not in card


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=500, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_the_cards_commands_run_as_documented(dough_like_root: Path, tmp_path: Path) -> None:
    """The card's lerobot-eval, lerobot-dough evaluate and Python lines, run as a user copies them (sizes made
    small: the last of a repeated flag wins)."""
    model = tiny_checkpoint(dough_like_root, tmp_path / "run")
    text = (model / CARD_FILE).read_text()
    lerobot_eval, dough_evaluate = (shlex.split(b.replace("\\\n", " ")) for b in _blocks(text, "bash"))
    assert lerobot_eval[0] == "lerobot-eval" and dough_evaluate[:2] == ["lerobot-dough", "evaluate"]

    small_eval = [
        "--env.fidelity=fast",
        "--env.episode_length=2",
        "--eval.n_episodes=1",
        "--policy.device=cpu",
    ]
    _run([str(BIN / lerobot_eval[0]), *lerobot_eval[1:], *small_eval], tmp_path)
    metrics = json.loads((tmp_path / "outputs" / "eval" / "dent" / "dough_metrics.json").read_text())
    assert metrics["env"]["action_mode"] == "absolute" and metrics["aggregated"]["n_episodes"] == 1

    small = ["--tasks=[dent]", "--n_attempts=1", "--save_gifs=false", "--workers=1", "--fidelity=fast"]
    _run([str(BIN / dough_evaluate[0]), *dough_evaluate[1:], *small, "--update_model_cards=true"], tmp_path)
    out = tmp_path / "outputs" / "evaluate" / "iql"
    (attempt,) = json.loads((out / "results.json").read_text())
    evaluation = _rows((model / CARD_FILE).read_text(), "Evaluation")
    last = attempt["ious"][-1] - attempt["ious"][0]
    assert evaluation[2].startswith(f"| dent | 1 | {last:+.3f} |"), evaluation

    (python,) = _blocks(text, "python")
    proc = _run(
        [sys.executable, "-c", python + "\nprint(type(policy).__name__, len(preprocessor.steps))"], tmp_path
    )
    assert proc.stdout.split()[-2] == "IQLPolicy" and int(proc.stdout.split()[-1]) > 0


def test_loading_a_checkpoint_prints_nothing(
    dough_like_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """LeRobot prints a line at every local load; an evaluation loads each checkpoint once per worker."""
    model = tiny_checkpoint(dough_like_root, tmp_path / "run")
    capsys.readouterr()
    policy = IQLPolicy.from_pretrained(model)
    assert capsys.readouterr().out == "" and isinstance(policy, IQLPolicy)
