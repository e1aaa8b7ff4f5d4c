"""The packaged configs: the presets they hold, how ``--preset`` and ``--config_path`` read them, and that an
installed wheel carries them. The configs run through the stock scripts in tests/test_documented_commands.py."""

from __future__ import annotations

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
from lerobot_dough.sim.config import CellConfig
from lerobot_dough.utils import configs
from lerobot_dough.utils.cli import build_parser
from lerobot_dough.utils.errors import DoughUserError

ROOT = Path(__file__).parents[1]
#: Every preset as the code defined it before the presets moved into configs/ (written by that code): the
#: experiment presets with their stage-record settings, the collect sizes and the simulator fidelities.
REFERENCE = json.loads((Path(__file__).parent / "preset_reference.json").read_text())


def _as_json(value: object) -> object:
    return json.loads(json.dumps(value, default=str))  # as settings.json holds it: tuples become lists


def _typed(value: object) -> object:
    """``value`` with the type of every leaf, so that 30 and 30.0, or 1 and True, count as different."""
    if isinstance(value, dict):
        return [(k, _typed(v)) for k, v in value.items()]
    if isinstance(value, list | tuple):
        return [_typed(v) for v in value]
    return (type(value).__name__, value)


@pytest.mark.parametrize("name", sorted(REFERENCE["experiment"]))
def test_an_experiment_preset_from_its_file_has_the_settings_it_had_in_code(name: str) -> None:
    # A failure here means experiment folders made with the earlier preset no longer resume (settings.json
    # differs): if the change is meant, rewrite preset_reference.json.
    ref = REFERENCE["experiment"][name]
    preset = pipeline.PRESETS[name]
    assert _typed(_as_json(asdict(preset))) == _typed(ref["preset"])
    settings = pipeline.resume_settings(pipeline.ExperimentConfig(preset=name), preset)
    assert _typed(_as_json(settings)) == _typed(ref["resume_settings"])


def test_collect_and_simulator_presets_from_their_files_have_the_values_they_had_in_code() -> None:
    assert list(collect.PRESETS) == list(REFERENCE["collect"])
    for name, ref in REFERENCE["collect"].items():
        assert asdict(collect.PRESETS[name]) == ref
        cfg = collect.CollectConfig(preset=name)
        assert (cfg.sessions, cfg.step_limit) == (ref["sessions"], ref["max_steps"])
        assert cfg.recording_settings()["fidelity"] == ref["fidelity"]
    assert sorted(collect.FIDELITIES) == sorted(REFERENCE["sim"])
    for name, ref in REFERENCE["sim"].items():
        assert _typed(asdict(CellConfig.preset(name))) == _typed(ref)
    # Overrides still apply on top, and every call gets its own copy.
    fast = CellConfig.preset("fast", grid_res=50)
    assert (fast.grid_res, fast.dt) == (50, REFERENCE["sim"]["fast"]["dt"])
    assert CellConfig.preset("fast").grid_res == REFERENCE["sim"]["fast"]["grid_res"]
    with pytest.raises(ValueError, match="unknown fidelity 'turbo'; choose one of"):
        CellConfig.preset("turbo")  # type: ignore[arg-type]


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
    assert pipeline.resume_settings(by_file, by_file.settings) == pipeline.resume_settings(
        pipeline.ExperimentConfig(preset="study"), study
    )
    assert _parse([]).settings == pipeline.PRESETS["quick"]  # the default preset
    # docs/experiment.md's flags: each changes one setting; a mapping is merged key by key, as draccus merges
    # a config file and the command line.
    flags = ["--settings.iql_steps=500", "--settings.seeds=[0,1]", "--settings.iql_options={discount: 0.95}"]
    cfg = _parse(["--preset", "study", *flags])
    options = {**study.iql_options, "discount": 0.95}
    assert cfg.settings == replace(study, iql_steps=500, seeds=(0, 1), iql_options=options)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--preset=bogus"], "--preset must be one of ['quick', 'study', 'thesis'], got 'bogus'"),
        (["--settings.variants=[src,crop2]"], "variants ['crop2'] are not among"),
        (["--settings.pretrain_on=all"], "pretrain_on must be 'src' or 'each', got 'all'"),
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
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))


def test_a_preset_is_its_file_a_key_per_field(configs_copy: Path) -> None:
    study = configs_copy / "experiment" / "study.yaml"
    _edit(study, lambda d: d["settings"]["iql_options"].update(discount=0.8))
    _edit(study, lambda d: d["settings"].update(eval_seed=7))  # a field the file left at its default
    _edit(configs_copy / "collect" / "quick.yaml", lambda d: d.update(max_steps=3))
    presets = pipeline._load_presets()
    assert presets["study"] == replace(
        pipeline.PRESETS["study"],
        iql_options={**pipeline.PRESETS["study"].iql_options, "discount": 0.8},
        eval_seed=7,
    )
    assert presets["quick"] == pipeline.PRESETS["quick"]
    assert configs.load_presets("collect", collect.CollectPreset)["quick"].max_steps == 3


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["settings"].update(iql_step=5), "The fields `iql_step` are not valid for Preset"),
        (lambda d: d["settings"].pop("iql_steps"), "Missing required field(s) `iql_steps`"),
        (lambda d: d["settings"].update(iql_steps="many"), "Couldn't parse 'many' into an int"),
        (lambda d: d.update(preset="other"), "must hold 'preset: study' and a 'settings:' mapping"),
        (lambda d: d["settings"].update(model_reproject="some"), "model_reproject must be none | all"),
    ],
    ids=["unknown-key", "missing-key", "bad-type", "wrong-name", "bad-value"],
)
def test_a_bad_preset_file_is_named_with_the_problem(configs_copy: Path, edit, message: str) -> None:
    path = configs_copy / "experiment" / "study.yaml"
    _edit(path, edit)
    with pytest.raises(DoughUserError) as err:
        pipeline._load_presets()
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
        "print(json.dumps([lerobot_dough.__file__, PRESETS['study'].iql_steps, COLLECT['thesis'].sessions,\n"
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
    assert (iql_steps, sessions) == (pipeline.PRESETS["study"].iql_steps, collect.PRESETS["thesis"].sessions)
    assert Path(iql_config).is_file() and Path(iql_config).is_relative_to(tmp_path / "site")
