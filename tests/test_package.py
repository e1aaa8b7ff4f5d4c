"""The package installs, its console script answers, and LeRobot's stock scripts see our plug-in types."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_dough.scripts import cli

BIN = Path(sys.executable).parent


def _help(script: str) -> str:
    proc = subprocess.run(
        [str(BIN / script), "--help"], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def _choices(help_text: str, option: str) -> set[str]:
    match = re.search(re.escape(option) + r" \{([^}]*)\}", help_text)
    assert match, f"{option} not in --help output"
    return set(match.group(1).split(","))


def test_import_and_version() -> None:
    import lerobot_dough

    assert re.fullmatch(r"\d+\.\d+\.\d+", lerobot_dough.__version__)


def test_cli_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    cli.main(["--help"])
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


def test_cli_rejects_unknown_command() -> None:
    with pytest.raises(SystemExit) as err:
        cli.main(["no-such-command"])
    assert err.value.code == 2


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_every_command_module_has_main(name: str) -> None:
    import importlib

    module = importlib.import_module(cli.COMMANDS[name].module)
    assert callable(module.main)


def test_console_script_help() -> None:
    proc = subprocess.run(
        [str(BIN / "lerobot-dough"), "collect", "--help"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "--repo_id" in proc.stdout


# `lerobot-train --help` listing iql is tested with the policy (tests/policies/test_iql_scripts.py).


@pytest.mark.slow
def test_lerobot_eval_resolves_dough_env() -> None:
    assert "dough" in _choices(_help("lerobot-eval"), "--env.type")


@pytest.mark.slow
def test_lerobot_record_resolves_robots_and_teleop() -> None:
    text = _help("lerobot-record")
    assert {"ur5_robotiq", "dough_sim"} <= _choices(text, "--robot.type")
    assert "dough_game" in _choices(text, "--teleop.type")
