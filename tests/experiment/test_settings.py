"""The settings tree reaches the stages: every value a preset holds is in the config its stage receives, and the
experiment fills in only the fields it declares its own (``settings.SET_BY_EXPERIMENT``).

The stages' library functions are replaced by recorders here (the stages themselves run in test_pipeline.py).
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from types import SimpleNamespace

import pytest

from lerobot_dough.experiment import pipeline
from lerobot_dough.experiment.settings import SET_BY_EXPERIMENT, ExperimentSettings

N_EPISODES, TEST = 30, [4, 11, 25]


def _record_stages(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, object]]:
    import lerobot.datasets.lerobot_dataset as lerobot_dataset

    import lerobot_dough.augment.generate as generate
    import lerobot_dough.augment.train_models as train_models
    import lerobot_dough.dataset.collect as collect
    import lerobot_dough.dataset.splits as splits
    import lerobot_dough.experiment.evaluate as evaluate
    import lerobot_dough.experiment.summary as summary
    import lerobot_dough.training.fast_train as fast_train
    import lerobot_dough.training.pretrain as pretrain

    calls: list[tuple[str, object]] = []

    def recorder(stage: str, result):
        return lambda cfg: calls.append((stage, cfg)) or result(cfg)

    meta = SimpleNamespace(
        total_episodes=N_EPISODES, total_frames=10 * N_EPISODES, episodes={"length": [10] * 999}
    )
    monkeypatch.setattr(lerobot_dataset, "LeRobotDataset", lambda *a, **k: SimpleNamespace(meta=meta))
    monkeypatch.setattr(lerobot_dataset, "LeRobotDatasetMetadata", lambda *a, **k: meta)
    monkeypatch.setattr(splits, "load_splits", lambda root: {"train": [], "test": TEST})
    monkeypatch.setattr(collect, "collect", recorder("collect", lambda c: Path(c.root)))
    monkeypatch.setattr(
        train_models, "train_world_models", recorder("world_models", lambda c: Path(c.output_dir))
    )
    monkeypatch.setattr(generate, "augment", recorder("augment", lambda c: Path(c.output_root)))
    monkeypatch.setattr(pretrain, "pretrain", recorder("pretrain", lambda c: Path(c.output_dir) / "encoder"))
    monkeypatch.setattr(fast_train, "cache_features", recorder("features", lambda c: None))
    monkeypatch.setattr(fast_train, "train", recorder("train", lambda c: Path(c.output_dir) / "last"))
    monkeypatch.setattr(evaluate, "evaluate", recorder("evaluate", lambda c: []))
    monkeypatch.setattr(
        summary, "write_report", lambda out, **k: calls.append(("report", k)) or out / "report.md"
    )
    return calls


def _same(section: str, preset_cfg: object, stage_cfg: object, skip: tuple[str, ...] = ()) -> None:
    """Every field of the preset's section that the experiment does not set is the stage's value."""
    for f in fields(preset_cfg):  # type: ignore[arg-type]
        if f.name in SET_BY_EXPERIMENT.get(section, ()) or f.name in skip or f.name == "policy":
            continue
        assert getattr(stage_cfg, f.name) == getattr(preset_cfg, f.name), f"{section}.{f.name}"


@pytest.mark.parametrize("name", ["quick", "study"])
def test_every_preset_value_reaches_its_stage(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = _record_stages(monkeypatch)
    settings: ExperimentSettings = pipeline.PRESETS[name]
    pipeline.run_experiment(pipeline.ExperimentConfig(preset=name, output_dir=tmp_path, workers=1, seed=7))
    by_stage: dict[str, list] = {}
    for stage, cfg in calls:
        by_stage.setdefault(stage, []).append(cfg)

    (collect,) = by_stage["collect"]
    _same("collect", settings.collect, collect)
    assert (collect.seed, collect.workers, collect.root) == (7, 1, str(tmp_path / "data" / "src"))
    (models,) = by_stage["world_models"]
    _same("world_models", settings.world_models, models)
    assert models.test_episodes == TEST and models.which == "dynamics"  # f_model without re-projection
    for aug in by_stage["augment"]:
        _same("augment", settings.augment, aug)
        assert aug.episodes == [e for e in range(N_EPISODES) if e not in TEST]  # the test episodes stay out
    (pre,) = by_stage["pretrain"]
    _same("pretrain", settings.pretrain, pre)
    policy = settings.train.policy
    assert (pre.feature_dim, pre.channels, pre.downsample) == (
        policy.encoder_feature_dim,
        policy.encoder_channels,
        policy.encoder_downsample,
    )
    runs = by_stage["train"]
    assert len(runs) == (len(settings.variants) + 1) * len(settings.seeds)  # and BC per seed
    for run in runs:
        bc = Path(run.output_dir).name.startswith("bc_")
        _same("train", settings.train, run, skip=("steps",))
        assert run.steps == (settings.bc_steps if bc else settings.train.steps)
        assert run.test_episodes == TEST and run.policy.pretrained_encoder_path == pre.output_dir + "/encoder"
        changed = {"pretrained_encoder_path", "device"} | ({"beta", "policy_extraction"} if bc else set())
        for f in fields(policy):
            if f.name not in changed:
                assert getattr(run.policy, f.name) == getattr(policy, f.name), f"train.policy.{f.name}"
        assert (run.policy.beta == 0.0) == bc
    (evaluate,) = by_stage["evaluate"]
    _same("evaluate", settings.evaluate, evaluate, skip=("seed",))
    assert evaluate.seed == settings.evaluate.seed + 7
    (report,) = by_stage["report"]
    assert report["groups"]["iql_src_s0"] == "iql_src" and report["groups"]["bc_s0"] == "bc"
