"""The experiment's correction rounds: two rounds per seed chain (each proposed by the chain's last policy), the
more-data control with as many transitions, retraining of IQL (every round) and of BC and the control (the last
round, ``baselines="last"``), their evaluation (the practised tasks alone, ``heldout=False``) and the round
table."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_pipeline import TINY

from lerobot_dough.constants import SOURCE, SOURCE_CODES
from lerobot_dough.experiment import pipeline, round_stage
from lerobot_dough.experiment.rounds import INTERVENTION, AcceptanceRule, RoundsSettings

SETTINGS = replace(
    TINY,
    variants=("src",),
    planners=(),
    rounds=RoundsSettings(
        k=2,
        episodes=1,
        corrector="player",
        baselines="last",
        heldout=False,
        acceptance=AcceptanceRule(same_place_px=20.0),
    ),
)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, list]]:
    out = tmp_path_factory.mktemp("rounds_experiment")
    proposers: list[str] = []
    real = round_stage.simulated_round

    def recorded(settings, checkpoint, root, repo_id, seed, round_index):
        proposers.append(f"{round_index}:{checkpoint}")
        return real(settings, checkpoint, root, repo_id, seed, round_index)

    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(pipeline.PRESETS, "tiny-rounds", SETTINGS)
        patch.setattr(round_stage, "simulated_round", recorded)
        pipeline.run_experiment(pipeline.ExperimentConfig(preset="tiny-rounds", output_dir=out, workers=1))
        yield out, proposers


def test_each_chain_proposes_with_its_last_policy(experiment) -> None:
    out, proposers = experiment
    expected = ["1:iql_src_s0", "1:iql_src_s1", "2:iql_src_r1_s0", "2:iql_src_r1_s1"]
    assert len(proposers) == len(expected)
    for got, want in zip(proposers, expected, strict=True):
        r, run = want.split(":")
        assert got.startswith(f"{r}:{out}/train/{run}/checkpoints/") and got.endswith("/pretrained_model")
    stages = {p.stem for p in (out / "stages").glob("*.json")}
    for r in (1, 2):
        # every round gathers its data and retrains IQL
        assert {f"round{r}_s0", f"control{r}_s1", f"features_r{r}", f"iql_src_r{r}_s1"} <= stages
    # BC and the control: the last round only, on the data of both rounds
    assert {"bc_r2_s0", "bc_r2_s1", "iql_src_ctrl2_s0", "iql_src_ctrl2_s1"} <= stages
    assert not {"bc_r1_s0", "bc_r1_s1", "iql_src_ctrl1_s0", "iql_src_ctrl1_s1"} & stages
    pretrained = out / "train" / "iql_src_ctrl2_s0" / "checkpoints" / "last" / "pretrained_model"
    config = pretrained / "fast_train_config.json"
    extra = {Path(d["root"]).name for d in json.loads(config.read_text())["extra_datasets"]}
    assert extra == {"control1_s0", "control2_s0"}


def test_round_and_control_data_match_and_carry_the_columns(experiment) -> None:
    from lerobot.datasets import LeRobotDataset

    out, _ = experiment
    rounds = json.loads((out / round_stage.ROUNDS_FILE).read_text())
    assert len(rounds) == 4 and all(
        0 <= r["corrections"] <= r["proposals"] == r["transitions"] for r in rounds
    )
    for r in rounds:
        name = f"round{r['round']}_s{r['chain']}"
        # the preset's acceptance rule reached the corrector
        assert (
            json.loads((out / "stages" / f"{name}.json").read_text())["acceptance"]["same_place_px"] == 20.0
        )
        ds = LeRobotDataset(f"local/dough_{name}", root=out / "data" / "rounds" / name)
        frames = ds.hf_dataset.with_format("numpy")
        assert INTERVENTION in ds.meta.features
        assert set(np.asarray(frames[SOURCE]).reshape(-1)) == {SOURCE_CODES["correction"]}
        flags = np.asarray(frames[INTERVENTION]).reshape(-1)
        assert int(flags.sum()) == r["corrections"]
        cname = f"control{r['round']}_s{r['chain']}"
        ctrl = LeRobotDataset(f"local/dough_{cname}", root=out / "data" / "rounds" / cname)
        # the same number of added transitions (frames minus one terminal frame per episode)
        assert ctrl.meta.total_frames - ctrl.meta.total_episodes == r["transitions"]


def test_report_has_the_round_table_and_rows_for_every_retrained_policy(experiment) -> None:
    out, _ = experiment
    report = (out / "report.md").read_text()
    table = report.split("## Correction rounds")[1]
    for row in ("| 0 | iql_src |", "| 1 | iql_src_r1 |", "| 2 | bc_r2 |", "| 2 | iql_src_ctrl2 |"):
        assert row in table
    assert "±" in table.split("| 2 | iql_src_r2 |")[1].splitlines()[0]  # an interval over the two seeds
    attempts = (out / "evaluate" / "practised" / "attempts.csv").read_text()
    assert "iql_src_r2_s1," in attempts and "iql_src_ctrl2_s0," in attempts
    assert "iql_src_ctrl1_s0," not in attempts and "| 1 | bc_r1 |" not in table
    # heldout=False: the rounds' policies on the practised tasks alone, the main runs on both sets
    heldout = (out / "evaluate" / "heldout" / "attempts.csv").read_text()
    assert "iql_src_s0," in heldout and "bc_s1," in heldout
    assert not any(
        f"{run}," in heldout for run in ("iql_src_r1_s0", "iql_src_r2_s1", "bc_r2_s0", "iql_src_ctrl2_s1")
    )
