"""A tiny end-to-end experiment (collect -> crop variant -> pre-train -> cached features -> IQL and BC over two
seeds -> evaluate with pi_random and the reference scripts -> report with intervals over seeds)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.augment.train_models import TrainWorldModelConfig
from lerobot_dough.dataset.collect import CollectConfig
from lerobot_dough.experiment import pipeline
from lerobot_dough.experiment.evaluate import EvaluateConfig
from lerobot_dough.experiment.settings import ExperimentSettings
from lerobot_dough.experiment.variants import (
    Dataset,
    Selection,
    SourceData,
    augment_factors,
    variant_datasets,
)
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.training.fast_train import FastTrainConfig
from lerobot_dough.training.pretrain import PretrainConfig

TINY = ExperimentSettings(
    expected_time="a minute",
    variants=("src", "crop1"),
    all_factor=1,
    seeds=(0, 1),
    pretrain_on="src",
    bc_steps=2,
    planners=("oracle:budget=2x1x1", "wm_mpc:budget=2x1x1"),
    collect=CollectConfig(preset="quick", num_episodes=2, max_steps=2),
    world_models=TrainWorldModelConfig(
        steps_dynamics=1, steps_diffusion=1, dynamics_channels=4, diffusion_channels=4
    ),
    pretrain=PretrainConfig(epochs=1),
    train=FastTrainConfig(
        steps=4,
        batch_size=8,
        eval_freq=0,
        feature_views=2,
        policy=IQLConfig(device="cpu", freeze_encoder=True, encoder_downsample=2),
    ),
    evaluate=EvaluateConfig(tasks=["dent"], n_attempts=1, fidelity="fast", seed=1_000_000),
)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    out = tmp_path_factory.mktemp("experiment")
    # The preset is registered for this module only: other tests in the same worker list the real presets.
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(pipeline.PRESETS, "tiny-test", TINY)
        pipeline.run_experiment(pipeline.ExperimentConfig(preset="tiny-test", output_dir=out, workers=1))
        yield out


def test_every_stage_ran_and_the_report_holds_real_numbers(experiment: Path) -> None:
    stages = sorted(p.stem for p in (experiment / "stages").glob("*.json"))
    assert stages == [
        "augment_crop1",
        "bc_s0",
        "bc_s1",
        "collect",
        "evaluate",
        "features",
        "iql_crop1_s0",
        "iql_crop1_s1",
        "iql_src_s0",
        "iql_src_s1",
        "pretrain",
        "world_models",  # for the world-model planner
    ]
    report = (experiment / "report.md").read_text()
    sizes = {
        line.split("|")[1].strip(): int(line.split("|")[2])
        for line in report.splitlines()
        if line.startswith("| D_")
    }
    assert sizes["D_crop1"] > sizes["D_src"]  # the source plus augmented copies of its training episodes
    results = json.loads((experiment / "evaluate" / "results.json").read_text())
    names = {"iql_src_s0", "iql_src_s1", "iql_crop1_s0", "iql_crop1_s1", "bc_s0", "bc_s1", "random_s0"}
    assert {r["policy"] for r in results} == names | {"random_s1", "scripted", "oracle", "wm_mpc"}
    for r in results:
        assert len(r["ious"]) == 11  # s_0 and the 10 steps of the Dent task
        assert all(0.0 <= v <= 1.0 for v in r["ious"])
    # Each group's cell is the mean over its seeds with the 95 % t-interval (t = 12.706 for two seeds).
    gains = {r["policy"]: r["ious"][-1] - r["ious"][0] for r in results}
    pair = [gains["random_s0"], gains["random_s1"]]
    half = 12.706 * np.std(pair, ddof=1) / np.sqrt(2)
    row = next(line for line in report.splitlines() if line.startswith("| random |"))
    assert f"{np.mean(pair):+.3f} ± {half:.3f}" in row.replace("**", "")
    scripted = next(line for line in report.splitlines() if line.startswith("| scripted |"))
    assert f"{gains['scripted']:+.3f}" in scripted
    assert gains["scripted"] > 0.02  # the ceiling: the reference script dents the block
    # The planners' rows, the oracle as a reference (never bold), and every policy's cost per decision.
    oracle = next(line for line in report.splitlines() if line.startswith("| oracle |"))
    assert f"{gains['oracle']:+.3f}" in oracle and "**" not in oracle
    assert next(line for line in report.splitlines() if line.startswith("| wm_mpc |"))
    costs = report.split("## Cost per decision")[1].split("##")[0]
    assert {line.split("|")[1].strip() for line in costs.splitlines() if line.startswith("| ")} >= {
        "oracle",
        "wm_mpc",
        "iql_src",
        "scripted",
    }
    assert "gap of each policy to it" in report
    assert (experiment / "critic_curves.png").stat().st_size > 0
    assert "| iql_src_s0 | 4 |" in report  # the critics' table covers every run
    assert (experiment / "evaluate" / "fig_6_8_improvement_over_time.png").stat().st_size > 0
    assert len(list((experiment / "evaluate" / "gifs").glob("*.gif"))) == len(results)
    # Each IQL / BC checkpoint's model card holds its row of the evaluation, next to pi_random's.
    for name in ("iql_src_s0", "bc_s1"):
        record = json.loads((experiment / "stages" / f"{name}.json").read_text())
        card = (Path(record["checkpoint"]) / "README.md").read_text()
        ious = next(r["ious"] for r in results if r["policy"] == name)
        row = f"| dent | 1 | {gains[name]:+.3f} | {max(ious) - ious[0]:+.3f} | {np.mean(pair):+.3f} |"
        assert row in card, card.split("## Evaluation")[1][:800]


def test_variants_are_prefixes_of_one_generated_dataset_per_method() -> None:
    preset = pipeline.PRESETS["study"]
    assert augment_factors(preset.variants, preset.all_factor) == {"crop": 9, "model": 3}
    src = SourceData("s", "r", episodes=10, test_episodes=(3, 7))
    aug = {"crop": Dataset("c", "rc"), "model": Dataset("m", "rm")}
    (crop3,) = variant_datasets("crop3", preset.all_factor, src, aug)
    assert crop3 == Selection(
        aug["crop"], tuple(range(10 + 3 * 8))
    )  # the source, then 3 copies of 8 episodes
    crop, model = variant_datasets("all", preset.all_factor, src, aug)
    assert crop.episodes == tuple(range(10 + 3 * 8))
    assert model.episodes == tuple(range(10, 10 + 3 * 8))  # augmented episodes only: no second source


def test_rerun_resumes_without_redoing_stages(experiment: Path) -> None:
    records = {p: p.stat().st_mtime_ns for p in (experiment / "stages").glob("*.json")}
    pipeline.run_experiment(pipeline.ExperimentConfig(preset="tiny-test", output_dir=experiment, workers=1))
    assert {p: p.stat().st_mtime_ns for p in records} == records


def test_rerun_with_other_settings_is_refused(
    experiment: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A preset changed since the records were written (here its IQL steps) must not resume silently."""
    import shutil
    from dataclasses import replace

    from lerobot_dough.utils.errors import DoughUserError

    out = tmp_path / "changed"
    shutil.copytree(experiment, out)
    records = {p: p.read_bytes() for p in (out / "stages").glob("*.json")}
    monkeypatch.setitem(pipeline.PRESETS, "tiny-test", replace(TINY, train=replace(TINY.train, steps=5)))
    with pytest.raises(
        DoughUserError, match=r"other settings \(train\.steps: recorded 4, now 5\).*--force=true"
    ):
        pipeline.run_experiment(pipeline.ExperimentConfig(preset="tiny-test", output_dir=out, workers=1))
    assert {p: p.read_bytes() for p in records} == records  # nothing rewritten
    # Records from before settings were kept cannot be checked: refused too.
    (out / "settings.json").unlink()
    monkeypatch.setitem(pipeline.PRESETS, "tiny-test", TINY)
    with pytest.raises(DoughUserError, match=r"stage records .* but no settings\.json"):
        pipeline.run_experiment(pipeline.ExperimentConfig(preset="tiny-test", output_dir=out, workers=1))


def test_random_policy_replays_dataset_relative_actions() -> None:
    from lerobot_dough.envs.episode import Observation
    from lerobot_dough.sources.random import DatasetRandom

    rel = np.array([[0.1, 0.0, 1.0, -0.5]], dtype=np.float32)
    policy = DatasetRandom(rel, seed=0)
    obs = Observation(
        image=np.zeros((128, 128, 3), np.uint8),
        state=np.array([0.2, 0.3, 1.0, 0.9], dtype=np.float32),
        goal=np.zeros(128, np.float32),
        task="dent",
    )
    np.testing.assert_allclose(policy.act(obs), [0.3, 0.3, -1.0, 0.4], atol=1e-6)
    with pytest.raises(ValueError):
        DatasetRandom(np.zeros((0, 4), dtype=np.float32))


def test_unknown_preset_and_task_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="preset"):
        pipeline.run_experiment(pipeline.ExperimentConfig(preset="nope", output_dir=tmp_path))
    from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate

    with pytest.raises(ValueError, match="unknown evaluation task"):
        evaluate(EvaluateConfig(tasks=["no_such_task"], output_dir=tmp_path))


def test_variants_flag_trains_only_the_chosen_variants(experiment: Path, tmp_path: Path) -> None:
    import shutil

    with pytest.raises(ValueError, match=r"--variants: \['crop9'\] not among preset 'tiny-test'"):
        pipeline.ExperimentConfig(preset="tiny-test", variants=("crop9",))
    out = tmp_path / "src_only"
    shutil.copytree(experiment, out)
    for record in (out / "stages").glob("*.json"):  # keep the data stages, redo the training and evaluation
        if record.stem.startswith(("iql_", "bc_", "evaluate", "report")):
            record.unlink()
    shutil.rmtree(out / "train")
    pipeline.run_experiment(
        pipeline.ExperimentConfig(preset="tiny-test", output_dir=out, workers=1, variants=("src",))
    )
    trained = sorted(p.stem for p in (out / "stages").glob("iql_*.json"))
    assert trained == ["iql_src_s0", "iql_src_s1"]
    assert "iql_crop1" not in (out / "report.md").read_text()
