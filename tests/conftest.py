"""Test-wide settings: offline, headless, private LeRobot home, one torch thread per xdist worker."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator

# Nothing may reach the Hub from tests; LeRobot reads these at import time.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("WANDB_MODE", "disabled")

import pytest
import torch

if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _lerobot_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Point LeRobot's dataset/calibration home at a per-test folder, never at the user's."""
    home = tmp_path_factory.mktemp("lerobot_home")
    monkeypatch.setenv("HF_LEROBOT_HOME", str(home))
    monkeypatch.setenv("HF_LEROBOT_CALIBRATION", str(home / "calibration"))


@pytest.fixture(autouse=True)
def _root_logging() -> Iterator[None]:
    """Undo what a command run in-process did to the root logger (``basicConfig(force=True)``).

    Its handler writes to the stream the test had: with ``capsys`` a buffer closed after the test, so any later
    log record in the same worker (a Modbus server's "listening") would end in logging's "--- Logging error ---".
    """
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
