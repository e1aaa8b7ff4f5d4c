"""The packaged configs: the presets they hold, how ``--preset`` and ``--config_path`` read them, and that an
installed wheel carries them. The configs run through the stock scripts in tests/test_documented_commands.py."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from dataclasses import asdict, replace
from pathlib import Path

import pytest
import yaml

from lerobot_dough.constants import CONFIGS_DIR
from lerobot_dough.dataset import collect
from lerobot_dough.experiment import pipeline
from lerobot_dough.experiment.settings import Presets
from lerobot_dough.sim.config import CellConfig
from lerobot_dough.utils import configs
from lerobot_dough.utils.cli import build_parser
from lerobot_dough.utils.errors import DoughUserError

ROOT = Path(__file__).parents[1]
#: A fingerprint of every packaged preset (sha256 of its values as settings.json records them): a preset that
#: changes, in its file or through a default of a stage's config, fails here. Experiment folders made with the
#: earlier preset then no longer resume (their settings.json differs); if the change is meant, put the new
#: fingerprint that the failure names here.
FINGERPRINTS = json.loads((Path(__file__).parent / "preset_fingerprints.json").read_text())


def _fingerprint(value: object) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _preset_values() -> dict[str, dict[str, object]]:
    return {
        "experiment": {n: pipeline.resume_settings(n, 0, pipeline.PRESETS[n]) for n in pipeline.PRESETS},
        "collect": {n: asdict(p) for n, p in collect.PRESETS.items()},
        "sim": {n: asdict(CellConfig.preset(n)) for n in collect.FIDELITIES},
    }


def test_every_preset_keeps_its_fingerprint() -> None:
    values = _preset_values()
    found = {kind: {n: _fingerprint(v) for n, v in presets.items()} for kind, presets in values.items()}
    changed = [
        f"{k}/{n}: {found[k][n]}" for k in found for n in found[k] if FINGERPRINTS[k].get(n) != found[k][n]
    ]
    assert not changed and found == FINGERPRINTS, (
        f"presets changed (new fingerprints: {changed}): folders made with the earlier ones no longer resume"
    )
    # Overrides still apply on top of a simulator preset, and every call gets its own copy.
    fast = CellConfig.preset("fast", grid_res=50)
    assert fast.grid_res == 50 and fast.dt == CellConfig.preset("fast").dt
    assert CellConfig.preset("fast").grid_res != 50
    with pytest.raises(ValueError, match="unknown fidelity 'turbo'; choose one of"):
        CellConfig.preset("turbo")  # type: ignore[arg-type]
    for name, preset in collect.PRESETS.items():
        cfg = collect.CollectConfig(preset=name)
        assert (cfg.sessions, cfg.step_limit) == (preset.sessions, preset.max_steps)
        assert cfg.recording_settings()["fidelity"] == preset.fidelity


def test_the_top_level_configs_folder_is_the_packaged_one() -> None:
    assert (ROOT / "configs").resolve() == CONFIGS_DIR.resolve()
    assert CONFIGS_DIR.parent == Path(pipeline.__file__).parents[1]  # inside the package, for wheels
    kinds = {p.name for p in CONFIGS_DIR.iterdir() if p.is_dir()}
    assert kinds == {"train", "eval", "experiment", "collect", "sim"}


def _parse(argv: list[str]) -> pipeline.ExperimentConfig:
    """``lerobot-dough experiment ARGV`` up to the parsed config, as its main() parses it."""
    args, _ = pipeline.preset_file_args(argv)
    return build_parser(pipeline.ExperimentConfig).parse_args(args)


def test_preset_and_config_path_read_the_same_file_and_flags_change_one_setting() -> None:
    study = pipeline.PRESETS["study"]
    by_name = _parse(["--preset=study"])
    by_file = _parse([f"--config_path={CONFIGS_DIR / 'experiment' / 'study.yaml'}"])
    assert by_name.settings == by_file.settings == study and by_name.preset == by_file.preset == "study"
    assert _parse([]).settings == pipeline.PRESETS["quick"]  # the default preset
    # docs/experiment.md's flags: each changes one setting of the tree, the rest of its section stays.
    flags = ["--settings.train.steps=500", "--settings.seeds=[0,1]", "--settings.train.policy.discount=0.95"]
    cfg = _parse(["--preset", "study", *flags])
    policy = replace(study.train.policy, discount=0.95)
    assert cfg.settings == replace(study, train=replace(study.train, steps=500, policy=policy), seeds=(0, 1))
    # The CPU presets share their policy settings (configs/experiment/shared/iql_cpu.yaml); each adds its own.
    quick = pipeline.PRESETS["quick"]
    assert quick.train.policy == study.train.policy and quick.train.policy.deadband > 0
    assert quick.train.policy.freeze_encoder and quick.device == "cpu"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--preset=bogus"],
            "--preset must be one of ['quick', 'single_task', 'study', 'thesis'], got 'bogus'",
        ),
        (["--settings.variants=[src,crop2]"], "variants ['crop2'] are not among"),
        (["--settings.pretrain_on=all"], "pretrain_on must be 'src' or 'each', got 'all'"),
        (["--settings.train.output_dir=x"], "train.output_dir is set by the experiment itself"),
        (["--preset=study", "--variants=[model9]"], "--variants: ['model9'] not among preset 'study''s"),
    ],
)
def test_bad_experiment_settings_end_in_one_line(argv: list[str], message: str) -> None:
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "lerobot-dough"), "experiment", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        check=False,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert message in proc.stderr, proc.stderr[-3000:]


@pytest.fixture
def configs_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the packaged configs that the loaders read instead."""
    copy = tmp_path / "configs"
    shutil.copytree(CONFIGS_DIR, copy)
    monkeypatch.setattr(configs, "CONFIGS_DIR", copy)
    return copy


def _edit(path: Path, edit) -> None:
    """Edit a config file's values (its ``!include`` blocks written out in place)."""
    data = configs.read_config(path)
    edit(data)
    path.write_text(yaml.safe_dump(data))


def test_a_preset_is_its_file_a_key_per_field(configs_copy: Path) -> None:
    # The packaged presets, read before any edit: pipeline.PRESETS reads a preset when first asked for and keeps
    # it for the whole process, so reading it after the edits would hand the edited one to later tests.
    before = {n: pipeline.PRESETS[n] for n in ("quick", "study")}
    study = configs_copy / "experiment" / "study.yaml"
    shared = configs_copy / "experiment" / "shared" / "iql_cpu.yaml"
    _edit(shared, lambda d: d.update(discount=0.8))  # both CPU presets include it
    text = study.read_text()  # a field the file left out (the file keeps its include)
    study.write_text(text.replace("  evaluate:\n", "  evaluate:\n    save_gifs: false\n"))
    _edit(configs_copy / "collect" / "quick.yaml", lambda d: d.update(max_steps=3))
    presets = Presets()
    policy = replace(before["study"].train.policy, discount=0.8)
    assert presets["study"] == replace(
        before["study"],
        train=replace(before["study"].train, policy=policy),
        evaluate=replace(before["study"].evaluate, save_gifs=False),
    )
    assert presets["quick"].train.policy == policy
    assert configs.load_presets("collect", collect.CollectPreset)["quick"].max_steps == 3


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: d["settings"]["train"].update(step=5),
            "The fields `step` are not valid for FastTrainConfig",
        ),
        (lambda d: d["settings"]["train"].update(steps="many"), "Couldn't parse 'many' into an int"),
        (lambda d: d.update(preset="other"), "must hold 'preset: study' and a 'settings:' mapping"),
        (lambda d: d["settings"]["augment"].update(reproject="some"), "augment.reproject must be none | all"),
        (lambda d: d["settings"]["collect"].update(seed=3), "collect.seed is set by the experiment itself"),
        (lambda d: d["settings"]["collect"].update(preset="huge"), "--preset must be one of"),
    ],
    ids=["unknown-key", "bad-type", "wrong-name", "bad-value", "set-by-the-experiment", "nested-refusal"],
)
def test_a_bad_preset_file_is_named_with_the_problem(configs_copy: Path, edit, message: str) -> None:
    path = configs_copy / "experiment" / "study.yaml"
    _edit(path, edit)
    with pytest.raises(DoughUserError) as err:
        Presets()["study"]
    assert str(path) in str(err.value) and message in str(err.value)


def test_the_configs_ship_in_the_wheel_and_load_from_an_installed_package(tmp_path: Path) -> None:
    """A wheel built from the sources, unpacked as pip installs it, outside any checkout."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src)
    shutil.copytree(
        ROOT / "lerobot_dough", src / "lerobot_dough", ignore=shutil.ignore_patterns("__pycache__")
    )
    build = f"from setuptools import build_meta; print(build_meta.build_wheel({str(tmp_path / 'dist')!r}))"
    proc = subprocess.run(
        [sys.executable, "-c", build], cwd=src, capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    wheel = tmp_path / "dist" / proc.stdout.split()[-1]
    packaged = sorted(p.relative_to(CONFIGS_DIR.parents[1]).as_posix() for p in CONFIGS_DIR.rglob("*.yaml"))
    with zipfile.ZipFile(wheel) as zf:
        assert set(packaged) <= set(zf.namelist())
        zf.extractall(tmp_path / "site")
    script = (
        "import lerobot_dough, json\n"
        "from lerobot_dough.experiment.pipeline import PRESETS\n"
        "from lerobot_dough.dataset.collect import PRESETS as COLLECT\n"
        "from lerobot_dough.utils.configs import config_file\n"
        "print(json.dumps([lerobot_dough.__file__, PRESETS['study'].train.steps, COLLECT['thesis'].sessions,\n"
        "                  str(config_file('train', 'iql'))]))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site"), "OMP_NUM_THREADS": "1"}
    run = tmp_path / "elsewhere"
    run.mkdir()
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=run,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    module, iql_steps, sessions, iql_config = json.loads(proc.stdout.splitlines()[-1])
    assert Path(module).is_relative_to(tmp_path / "site")  # the unpacked wheel, not the checkout
    assert (iql_steps, sessions) == (
        pipeline.PRESETS["study"].train.steps,
        collect.PRESETS["thesis"].sessions,
    )
    assert Path(iql_config).is_file() and Path(iql_config).is_relative_to(tmp_path / "site")
