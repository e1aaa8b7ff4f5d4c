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
from lerobot_dough.experiment.report import group_of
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
    # Dent on both task sets of the dev split: its practised start state and one held-out variant.
    evaluate=EvaluateConfig(tasks=["dent@dev_left"], n_attempts=1, fidelity="fast", seed=1_000_000),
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
    results = json.loads((experiment / "evaluate" / "practised" / "results.json").read_text())
    heldout = json.loads((experiment / "evaluate" / "heldout" / "results.json").read_text())
    assert {r["task"] for r in results} == {"dent"} and {r["task"] for r in heldout} == {"dent@dev_left"}
    assert {r["policy"] for r in heldout} == {r["policy"] for r in results}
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
    for task_set, attempts in (("practised", results), ("heldout", heldout)):
        folder = experiment / "evaluate" / task_set
        assert (folder / "fig_6_8_improvement_over_time.png").stat().st_size > 0
        # GIFs of the first policy of each report group (gifs: first_seed)
        first = {group_of(r["policy"]): r["policy"] for r in reversed(attempts)}
        assert len(list((folder / "gifs").glob("*.gif"))) == sum(
            r["policy"] in first.values() for r in attempts
        )
    # Tables 6.3 / 6.4 of each task set, captioned with the split; the held-out table's column is the task's.
    assert "## Policy evaluation on the 8 tasks: the 'dev' split" in report
    for number in ("6.3", "6.4"):
        for task_set in ("practised tasks", "held-out variants"):
            assert f"Table {number} (dev split, {task_set}:" in report
    tables = report.split("Table 6.3 (dev split, held-out variants")[1].split("Table 6.4")[0]
    held_gain = next(r["ious"][-1] - r["ious"][0] for r in heldout if r["policy"] == "scripted")
    scripted_row = next(line for line in tables.splitlines() if line.startswith("| scripted |"))
    assert "| Policy | dent | Sum |" in tables and f"{held_gain:+.3f}" in scripted_row
    assert held_gain > 0.02  # the variant's reference script dents the shifted block too
    ratio = next(
        line for line in report.splitlines() if line.startswith("| scripted |") and line.count("|") == 5
    )
    assert ratio.split("|")[4].strip() == f"{held_gain / gains['scripted']:.2f}"
    # Each IQL / BC checkpoint's model card holds its row of the evaluation, next to pi_random's.
    for name in ("iql_src_s0", "bc_s1"):
        record = json.loads((experiment / "stages" / f"{name}.json").read_text())
        card = (Path(record["checkpoint"]) / "README.md").read_text()
        ious = next(r["ious"] for r in results if r["policy"] == name)
        row = f"| dent | 1 | {gains[name]:+.3f} | {max(ious) - ious[0]:+.3f} | {np.mean(pair):+.3f} |"
        assert row in card, card.split("## Evaluation")[1][:800]
        # and its held-out table: the dent row is the mean over dent's variants
        held: dict[str, list[float]] = {}
        for r in heldout:
            if r["policy"] == name:
                held.setdefault(r["task"], []).append(r["ious"][-1] - r["ious"][0])
        mean = np.mean([np.mean(v) for v in held.values()])
        attempts = sum(len(v) for v in held.values())
        assert held and f"| dent | {attempts} | {mean:+.3f} |" in card, card.split("## Evaluation")[1][:1600]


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
    # Some source episodes (a single-task policy's): those, and the copies of the training episodes among them
    # (copy c of the i-th training episode 0 1 2 4 5 6 8 9 is 10 + 8 (c - 1) + i).
    (crop3,) = variant_datasets("crop3", preset.all_factor, src, aug, episodes=[5, 3, 1])
    assert crop3 == Selection(aug["crop"], (1, 3, 5, 11, 14, 19, 22, 27, 30))
    crop, model = variant_datasets("all", preset.all_factor, src, aug, episodes=[1, 5])
    assert crop.episodes == (1, 5, 11, 14, 19, 22, 27, 30) and model.episodes == (11, 14, 19, 22, 27, 30)
    assert variant_datasets("src", preset.all_factor, src, aug, episodes=[7, 2]) == [Selection(src, (2, 7))]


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
