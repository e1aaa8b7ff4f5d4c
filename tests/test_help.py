"""Every ``lerobot-dough`` flag explains itself in ``--help``; a bad flag value ends in one clear line.

draccus takes a flag's help from its dataclass field: the inline comment, else a string right below the field,
else *every* comment line between the previous field and this one (blank lines do not stop it). So a section
heading comment between fields becomes the next field's help, and so do comments inside a multi-line default
(a ``field(default_factory=...)`` spread over several lines). The config dataclasses therefore carry one
description comment per field and name their groups in the class docstring; these tests keep it so.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from lerobot_dough.scripts import cli
from lerobot_dough.utils.cli import build_parser

BIN = Path(sys.executable).parent


def _flags(parser: argparse.ArgumentParser) -> Iterator[tuple[str, str, str]]:
    """(option, help, group) of every flag, including each robot / teleoperator type's own variant.

    draccus keeps the flags of all choice types in the groups' lists (``--robot.id`` once per robot type)
    but only the last of a name in ``parser._actions``, so the groups are what ``--help`` shows.
    """
    for group in parser._action_groups:
        for action in group._group_actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    yield option, action.help or "", group.title or ""


@pytest.fixture(scope="module")
def parsers() -> dict[str, argparse.ArgumentParser]:
    """The argparse parser of every command, built the way ``run_command`` builds it."""
    return {name: build_parser(cmd.config_class()).parser for name, cmd in cli.COMMANDS.items()}


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_every_flag_has_a_one_paragraph_description(
    name: str, parsers: dict[str, argparse.ArgumentParser]
) -> None:
    problems = []
    for option, help_text, group in _flags(parsers[name]):
        text = help_text.strip()
        if not text.lstrip(": \n"):
            problems.append(f"{option} [{group}]: no description")
        elif "---" in text:
            problems.append(f"{option} [{group}]: a section separator became its help: {text!r}")
        elif "\n\n" in text:  # comments from a multi-line default or from above another group joined in
            problems.append(f"{option} [{group}]: help picked up foreign comment lines: {text!r}")
    assert not problems, (
        f"lerobot-dough {name} --help: describe each config field with a comment directly above it "
        "(see this module's docstring):\n" + "\n".join(problems)
    )


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_help_renders_without_comment_markers(name: str, parsers: dict[str, argparse.ArgumentParser]) -> None:
    # argparse %-formats every help text (a stray "%" in a field comment would break --help), and a `#: text`
    # comment reaches draccus as ": text", which our formatter shows as "text".
    text = parsers[name].format_help()
    lines = [line.strip() for line in text.splitlines()]
    assert not [line for line in lines if line.startswith(":")], text
    assert " : " not in text, text  # the marker of a comment's second line, joined into the paragraph


def _help_of(parser: argparse.ArgumentParser, option: str) -> str:
    helps = {o: h for o, h, _ in _flags(parser)}
    return helps[option]


def test_preset_help_lists_the_choices(parsers: dict[str, argparse.ArgumentParser]) -> None:
    from lerobot_dough.dataset.collect import PRESETS as COLLECT_PRESETS
    from lerobot_dough.experiment.pipeline import PRESETS as EXPERIMENT_PRESETS

    for name, presets in (("collect", COLLECT_PRESETS), ("experiment", EXPERIMENT_PRESETS)):
        text = _help_of(parsers[name], "--preset")
        assert " | ".join(presets) in text, (
            f"{name} --preset's help must list {' | '.join(presets)}: {text!r}"
        )


def test_help_drops_the_comment_marker(parsers: dict[str, argparse.ArgumentParser]) -> None:
    text = parsers["collect"].format_help()
    assert "Override the preset's number of sessions" in text
    assert ": Override" not in text


def test_every_command_parses_the_config_class_it_declares(monkeypatch: pytest.MonkeyPatch) -> None:
    """``Command.config`` names what each ``main`` hands ``run_command`` (so the tests above check the right class)."""
    import importlib

    import lerobot_dough.utils.cli as cli_utils

    class Parsed(Exception):
        pass

    def fake_run_command(config_cls: type, *args: object, **kwargs: object) -> None:
        raise Parsed(config_cls)

    monkeypatch.setattr(cli_utils, "run_command", fake_run_command)
    for name, cmd in cli.COMMANDS.items():
        module = importlib.import_module(cmd.module)
        if hasattr(module, "run_command"):
            monkeypatch.setattr(module, "run_command", fake_run_command)
        with pytest.raises(Parsed) as parsed:
            module.main([])
        assert parsed.value.args[0] is cmd.config_class(), name


def _default(cls: type, name: str) -> object:
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def test_fields_redeclared_for_their_description_keep_lerobots_defaults() -> None:
    """Inherited LeRobot fields without a (correct) comment are re-declared only to describe them."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.configs import EnvConfig
    from lerobot.robots.config import RobotConfig
    from lerobot.teleoperators.config import TeleoperatorConfig

    from lerobot_dough.envs.configuration_dough import DoughEnvConfig
    from lerobot_dough.policies.iql.configuration_iql import IQLConfig
    from lerobot_dough.robots.ur5_robotiq.config_ur5_robotiq import UR5RobotiqConfig
    from lerobot_dough.teleoperators.dough_game.config import DoughGameConfig

    redeclared = {
        (IQLConfig, PreTrainedConfig): (
            "input_features",
            "output_features",
            "push_to_hub",
            "repo_id",
            "license",
        ),
        (DoughEnvConfig, EnvConfig): ("max_parallel_tasks", "disable_env_checker"),
        (UR5RobotiqConfig, RobotConfig): ("calibration_dir",),
        (DoughGameConfig, TeleoperatorConfig): ("id", "calibration_dir"),
    }
    for (ours, base), names in redeclared.items():
        for name in names:
            assert _default(ours, name) == _default(base, name), f"{ours.__name__}.{name}"


@pytest.mark.parametrize("name", ["collect", "experiment"])
def test_bad_preset_is_a_user_error_naming_the_choices(name: str) -> None:
    """A bad ``--preset`` fails while parsing (``__post_init__``), which ``run_command`` reports in one line."""
    import draccus.utils

    from lerobot_dough.utils.cli import _user_error

    with pytest.raises(draccus.utils.ParsingError) as err:
        build_parser(cli.COMMANDS[name].config_class()).parse_args(["--preset=nonsense"])
    message = str(_user_error(err.value))
    for word in ("--preset", "nonsense", "quick", "thesis"):
        assert word in message, message


def test_bad_preset_is_one_error_line() -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}
    proc = subprocess.run(
        [str(BIN / "lerobot-dough"), "collect", "--preset=nonsense"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, proc.stderr[-3000:]
    assert errors[0].startswith("lerobot-dough collect: error:"), errors
    for word in ("--preset", "nonsense", "quick", "thesis"):
        assert word in errors[0], errors


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_no_flag_is_listed_twice_in_one_section(
    name: str, parsers: dict[str, argparse.ArgumentParser]
) -> None:
    text = parsers[name].format_help()
    for section in re.split(r"\n(?=\S)", text):  # a section starts with an unindented title line
        flags = re.findall(r"^  (--[\w.]+)", section, flags=re.M)
        assert len(flags) == len(set(flags)), (name, sorted({f for f in flags if flags.count(f) > 1}))
