"""The settings tree reaches the stages: every value a preset holds is in the config its stage receives, and the
experiment fills in only the fields it declares its own (``settings.SET_BY_EXPERIMENT``).

The stages' library functions are replaced by recorders here (the stages themselves run in test_pipeline.py).
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from types import SimpleNamespace

import pytest

from lerobot_dough.envs.task_variants import SPLIT_SEEDS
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
    import lerobot_dough.experiment.round_stage as round_stage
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
    monkeypatch.setattr(collect, "collect", recorder("collect", lambda c: _write_sidecar(Path(c.root))))
    monkeypatch.setattr(
        train_models, "train_world_models", recorder("world_models", lambda c: Path(c.output_dir))
    )
    monkeypatch.setattr(generate, "augment", recorder("augment", lambda c: Path(c.output_root)))
    monkeypatch.setattr(pretrain, "pretrain", recorder("pretrain", lambda c: Path(c.output_dir) / "encoder"))
    monkeypatch.setattr(fast_train, "cache_features", recorder("features", lambda c: None))
    monkeypatch.setattr(fast_train, "train", recorder("train", lambda c: Path(c.output_dir) / "last"))
    monkeypatch.setattr(evaluate, "evaluate", recorder("evaluate", _write_results))

    def write_report(out: Path, **k) -> Path:
        calls.append(("report", k))
        (out / "report.md").write_text("# report\n\n## Cost per decision\n")
        return out / "report.md"

    monkeypatch.setattr(summary, "write_report", write_report)
    fake_round = {"proposals": 10, "corrections": 4, "share": 0.4, "transitions": 10, "episodes": 1}

    def played(kind: str):
        def run(settings, *args):
            calls.append((kind, (settings.rounds, *args)))
            return {"repo_id": f"local/{args[1].name}", "root": str(args[1]), **fake_round}

        return run

    monkeypatch.setattr(round_stage, "simulated_round", played("round"))
    monkeypatch.setattr(round_stage, "control", played("control"))
    return calls


#: D_src's first GAME episodes are the game sessions', the rest practice episodes (practice episode p imitates
#: practice_task(p)), as collect's episode records say.
GAME = 10


def _write_sidecar(root: Path) -> Path:
    from lerobot_dough.dataset.practice import practice_task
    from lerobot_dough.dataset.recorder import EPISODES_SIDECAR

    (root / "meta").mkdir(parents=True, exist_ok=True)
    records = [
        {"episode_index": e, "meta": {} if e < GAME else {"practice": practice_task(e - GAME).task_id}}
        for e in range(N_EPISODES)
    ]
    (root / EPISODES_SIDECAR).write_text("".join(json.dumps(r) + "\n" for r in records))
    return root


def gain(policy: str, task: str) -> float:
    """The recorded evaluation's last-state improvement of ``policy`` on ``task`` (a fixed made-up number)."""
    return (sum(map(ord, policy + task)) % 97) / 1000


def _write_results(cfg) -> list:
    from lerobot_dough.envs.tasks import EVAL_TASKS

    results = [
        {"policy": p.split("=")[0], "task": t, "ious": [0.5, 0.5 + gain(p.split("=")[0], t)]}
        for p in cfg.policies
        for t in cfg.tasks or EVAL_TASKS
    ]
    Path(cfg.output_dir).mkdir(parents=True, exist_ok=True)
    (Path(cfg.output_dir) / "results.json").write_text(json.dumps(results))
    return results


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
    pre, *game_pre = by_stage["pretrain"]
    _same("pretrain", settings.pretrain, pre)
    game_train = [e for e in range(GAME) if e not in TEST]
    assert settings.game_only  # the thesis's own data: its encoder pre-trained on the game sessions alone
    (game_pre,) = game_pre
    _same("pretrain", settings.pretrain, game_pre)
    assert Path(game_pre.output_dir).name == "game" and game_pre.dataset.episodes == game_train
    policy = settings.train.policy
    assert (pre.feature_dim, pre.channels, pre.downsample) == (
        policy.encoder_feature_dim,
        policy.encoder_channels,
        policy.encoder_downsample,
    )
    runs = by_stage["train"]
    rounds = settings.rounds
    # every variant, BC, and IQL and BC on the game sessions alone, per seed; per round and seed: IQL, and BC
    # and the control's IQL in the rounds that retrain the baselines
    baseline_rounds = sum(rounds.baselines_in(r) for r in range(1, rounds.k + 1))
    assert len(runs) == (len(settings.variants) + 3 + rounds.k + 2 * baseline_rounds) * len(settings.seeds)
    game_runs = {f"{kind}_game_s{k}" for kind in ("iql", "bc") for k in settings.seeds}
    assert game_runs <= {Path(r.output_dir).name for r in runs}
    assert (
        len(by_stage.get("round", [])) == len(by_stage.get("control", [])) == rounds.k * len(settings.seeds)
    )
    for rounds_settings, *_ in by_stage.get("round", []):
        assert rounds_settings == rounds
    for run in runs:
        name = Path(run.output_dir).name
        bc = name.startswith("bc_")
        _same("train", settings.train, run, skip=("steps",))
        assert run.steps == (settings.bc_steps if bc else settings.train.steps)
        encoder = (game_pre if name in game_runs else pre).output_dir + "/encoder"
        assert run.test_episodes == TEST and run.policy.pretrained_encoder_path == encoder
        if name in game_runs:  # D_src's game episodes; the test episodes only for the held-out MAE
            assert run.dataset.root == collect.root and not run.extra_datasets
            assert sorted(set(run.dataset.episodes) - set(TEST)) == game_train
        changed = {"pretrained_encoder_path", "device"} | ({"beta", "policy_extraction"} if bc else set())
        for f in fields(policy):
            if f.name not in changed:
                assert getattr(run.policy, f.name) == getattr(policy, f.name), f"train.policy.{f.name}"
        assert (run.policy.beta == 0.0) == bc
    practised, heldout = by_stage["evaluate"]  # both task sets of the preset's split
    for evaluate, task_set in ((practised, "practised"), (heldout, "heldout")):
        _same("evaluate", settings.evaluate, evaluate, skip=("seed", "n_attempts"))
        held = task_set == "heldout"
        attempts = (
            settings.heldout_attempts if held and settings.heldout_attempts else settings.evaluate.n_attempts
        )
        assert evaluate.n_attempts == attempts
        planners = {p.split("=")[0] for p in evaluate.policies} & {p.split(":")[0] for p in settings.planners}
        assert planners == {
            p.split(":")[0]
            for p in settings.planners
            if not held or p.split(":")[0] in settings.heldout_planners
        }
        assert evaluate.task_set == task_set and evaluate.split == settings.evaluate.split == "test"
        assert evaluate.seed == SPLIT_SEEDS["test"] + 7 and settings.evaluate.seed is None
        assert evaluate.output_dir == tmp_path / "evaluate" / task_set
    assert {p.split("=")[0] for p in practised.policies} >= game_runs
    (report,) = by_stage["report"]
    assert report["groups"]["iql_src_s0"] == "iql_src" and report["groups"]["bc_s0"] == "bc"
    assert report["groups"]["iql_game_s0"] == "iql_game" and report["groups"]["bc_game_s0"] == "bc_game"
    assert report["sizes"]["game"] == (len(game_train), 10 * len(game_train))


def test_single_task_runs_see_only_their_task_and_are_evaluated_on_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lerobot_dough.dataset.practice import practice_task
    from lerobot_dough.envs.tasks import EVAL_TASKS
    from lerobot_dough.experiment.report import ci95, fmt_interval

    calls = _record_stages(monkeypatch)
    settings: ExperimentSettings = pipeline.PRESETS["single_task"]
    assert settings.single_task_variants == ("src", "model1") and not settings.single_task_tasks
    pipeline.run_experiment(pipeline.ExperimentConfig(preset="single_task", output_dir=tmp_path, workers=1))
    runs = {Path(c.output_dir).name: c for stage, c in calls if stage == "train"}
    (pre,) = [c for stage, c in calls if stage == "pretrain"]
    train = [e for e in range(N_EPISODES) if e not in TEST]
    seeds = settings.seeds
    for task in EVAL_TASKS:
        mine = [e for e in train if e >= GAME and practice_task(e - GAME).task_id == task]
        assert mine, task
        for k in seeds:
            src, model = runs[f"st_src_{task}_s{k}"], runs[f"st_model1_{task}_s{k}"]
            for run in (src, model):
                assert (
                    run.test_episodes == TEST
                    and run.policy.pretrained_encoder_path == pre.output_dir + "/encoder"
                )
                assert run.seed == runs[f"iql_src_s{k}"].seed and run.steps == settings.train.steps
            assert src.dataset.root.endswith("data/src") and sorted(src.dataset.episodes) == sorted(
                mine + TEST
            )
            # model1: the same source episodes in D_model1, then copy 1 of each of them (the i-th training
            # episode's copy is episode N_EPISODES + i)
            assert model.dataset.root.endswith("data/model1") and not model.extra_datasets
            copies = [N_EPISODES + train.index(e) for e in mine]
            assert sorted(model.dataset.episodes) == sorted(mine + TEST + copies)
    assert len(runs) == (2 + 2 * len(EVAL_TASKS)) * len(seeds)  # no BC, no game row in this preset
    evaluations = [c for stage, c in calls if stage == "evaluate"]
    main, heldout, *single = evaluations  # the preset's split: practised tasks, then the held-out variants
    assert (main.task_set, heldout.task_set) == ("practised", "heldout")
    assert not main.tasks and not any(p.startswith("st_") for p in main.policies + heldout.policies)
    assert all(c.task_set == "practised" for c in single)
    assert [c.tasks for c in single] == [[t] for t in EVAL_TASKS]
    multi = {f"iql_{v}_s{k}" for v in ("src", "model1") for k in seeds}
    for i, (task, c) in enumerate(zip(EVAL_TASKS, single, strict=True)):
        names = {p.split("=")[0] for p in c.policies}
        assert names == multi | {f"st_{v}_{task}_s{k}" for v in ("src", "model1") for k in seeds}
        assert c.seed == main.seed + i  # the main evaluation's start states of the task
    # The report's section: per task, each side's mean and interval over seeds, and model1 - src per seed.
    section = (tmp_path / "report.md").read_text().split("## Single-task policies (thesis 8.1)")[1]
    row = next(line for line in section.splitlines() if line.startswith("| dent |")).split(" | ")
    single_src = [gain(f"st_src_dent_s{k}", "dent") for k in seeds]
    single_model = [gain(f"st_model1_dent_s{k}", "dent") for k in seeds]
    multi_src = [gain(f"iql_src_s{k}", "dent") for k in seeds]
    assert row[1] == fmt_interval(*ci95(single_src)) and row[2] == fmt_interval(*ci95(multi_src))
    assert row[5] == fmt_interval(*ci95([m - s for m, s in zip(single_model, single_src, strict=True)]))


def test_single_task_settings_are_checked() -> None:
    with pytest.raises(ValueError, match=r"single_task_variants \['model1'\] are not among the variants"):
        ExperimentSettings(variants=("src",), single_task_variants=("model1",))
    with pytest.raises(ValueError, match=r"single_task_tasks \['knead'\] are not among the tasks"):
        ExperimentSettings(single_task_variants=("src",), single_task_tasks=("knead",))


def test_rounds_settings_are_checked() -> None:
    from lerobot_dough.experiment.rounds import RoundsSettings

    with pytest.raises(ValueError, match=r"rounds.baselines must be one of \['every', 'last'\], got 'first'"):
        RoundsSettings(k=2, baselines="first")
    assert [RoundsSettings(k=3).baselines_in(r) for r in (1, 2, 3)] == [True, True, True]
    assert [RoundsSettings(k=3, baselines="last").baselines_in(r) for r in (1, 2, 3)] == [False, False, True]
