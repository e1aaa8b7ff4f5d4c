"""A tiny end-to-end experiment (collect -> crop variant -> pre-train -> IQL -> evaluate with pi_random)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.experiment import pipeline
from lerobot_dough.experiment.policies import RandomDatasetPolicy

TINY = pipeline.Preset(
    collect_preset="quick",
    variants=("src", "crop1"),
    all_factor=1,
    world_model_steps=1,
    diffusion_steps=1,
    world_model_channels=4,
    diffusion_channels=4,
    pretrain_epochs=1,
    iql_steps=4,
    iql_eval_freq=0,
    bc_steps=1,
    n_attempts=1,
    device="cpu",
    expected_time="a minute",
    collect_episodes=2,
    collect_max_steps=2,
    tasks=("dent",),
    iql_batch=8,
    eval_fidelity="fast",
)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("experiment")
    pipeline.PRESETS["tiny-test"] = TINY
    pipeline.run_experiment(
        pipeline.ExperimentConfig(preset="tiny-test", output_dir=out, workers=1, skip_bc=True)
    )
    return out


def test_every_stage_ran_and_the_report_holds_real_numbers(experiment: Path) -> None:
    stages = sorted(p.stem for p in (experiment / "stages").glob("*.json"))
    assert stages == [
        "augment_crop1",
        "collect",
        "evaluate",
        "iql_crop1",
        "iql_src",
        "pretrain_crop1",
        "pretrain_src",
    ]
    src = json.loads((experiment / "stages" / "collect.json").read_text())
    crop = json.loads((experiment / "stages" / "augment_crop1.json").read_text())
    assert crop["episodes"] > src["episodes"]  # the source plus augmented copies of its training episodes
    results = json.loads((experiment / "evaluate" / "results.json").read_text())
    assert {r["policy"] for r in results} == {"iql_src", "iql_crop1", "random"}
    for r in results:
        assert len(r["ious"]) == 11  # s_0 and the 10 steps of the Dent task
        assert all(0.0 <= v <= 1.0 for v in r["ious"])
    report = (experiment / "report.md").read_text()
    row = next(line for line in report.splitlines() if line.startswith("| random"))
    last = next(r for r in results if r["policy"] == "random")
    assert f"{last['ious'][-1] - last['ious'][0]:.3f}" in row.replace("**", "")
    assert (experiment / "evaluate" / "fig_6_8_improvement_over_time.png").stat().st_size > 0
    assert len(list((experiment / "evaluate" / "gifs").glob("*.gif"))) == 3


def test_rerun_resumes_without_redoing_stages(experiment: Path) -> None:
    records = {p: p.stat().st_mtime_ns for p in (experiment / "stages").glob("*.json")}
    pipeline.run_experiment(
        pipeline.ExperimentConfig(preset="tiny-test", output_dir=experiment, workers=1, skip_bc=True)
    )
    assert {p: p.stat().st_mtime_ns for p in records} == records


def test_random_policy_replays_dataset_relative_actions() -> None:
    rel = np.array([[0.1, 0.0, 1.0, -0.5]], dtype=np.float32)
    policy = RandomDatasetPolicy(rel, seed=0)
    obs = {"agent_pos": np.array([0.2, 0.3, 1.0, 0.9], dtype=np.float32)}
    np.testing.assert_allclose(policy.act(obs, "dent"), [0.3, 0.3, -1.0, 0.4], atol=1e-6)
    with pytest.raises(ValueError):
        RandomDatasetPolicy(np.zeros((0, 4), dtype=np.float32))


def test_unknown_preset_and_task_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="preset"):
        pipeline.run_experiment(pipeline.ExperimentConfig(preset="nope", output_dir=tmp_path))
    from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate

    with pytest.raises(ValueError, match="unknown evaluation task"):
        evaluate(EvaluateConfig(tasks=["no_such_task"], output_dir=tmp_path))
