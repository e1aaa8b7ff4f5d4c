"""The console of our commands: LeRobot's decoder fallback in one line, once, and then final."""

from __future__ import annotations

import logging
import sys

import pytest

from lerobot_dough.utils import console

#: What LeRobot logs (and torchcodec builds) when FFmpeg is missing, shortened.
FALLBACK = (
    "Could not load libtorchcodec. Likely causes:\n  1. FFmpeg is not properly installed\n"
    'FFmpeg version 7:\nTraceback (most recent call last):\n  File "x.py", line 1, in load\n'
    "OSError: libavutil.so.59: cannot open shared object file: No such file or directory\n"
    "FFmpeg version 6:\nTraceback (most recent call last):\n"
    "OSError: libavutil.so.58: cannot open shared object file: No such file or directory\n"
    "[end of libtorchcodec loading traceback].\n'torchcodec' is installed but cannot be loaded (see the error "
    "above). Falling back to 'pyav' as a default decoder."
)


def test_the_decoder_fallback_is_one_line_once_and_then_final(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import lerobot.utils.import_utils as import_utils

    for name in console._BACKEND_MODULES:  # the pin below is undone after the test
        if hasattr(module := sys.modules.get(name), "get_safe_default_video_backend"):
            monkeypatch.setattr(
                module, "get_safe_default_video_backend", module.get_safe_default_video_backend
            )
    logger = logging.getLogger("lerobot.utils.import_utils")
    monkeypatch.setattr(logger, "filters", [])
    monkeypatch.setattr(console._DECODER_FILTER, "announce", False)
    console._install_filters()
    console._DECODER_FILTER.announce = True
    with caplog.at_level(logging.INFO):
        logger.warning(FALLBACK)
        logger.warning(FALLBACK)  # a second dataset opened: nothing more
        logger.warning("a real warning about torchcodec")
    lines = [r.getMessage() for r in caplog.records if r.name == "lerobot.utils.import_utils"]
    assert lines[0] == (
        "video decoding: torchcodec cannot load FFmpeg (libavutil.so.58, libavutil.so.59 not found); LeRobot "
        "decodes videos with pyav (install FFmpeg 4-8 for torchcodec)"
    )
    assert lines[1:] == ["a real warning about torchcodec"]
    assert "Traceback" not in caplog.text
    # The choice is final: later datasets get pyav without trying to load torchcodec again.
    assert import_utils.get_safe_default_video_backend() == "pyav"


def test_warp_start_up_drops_only_the_missing_driver_line(
    monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    import os

    from lerobot_dough.sim import kernels

    def native_init() -> None:  # what Warp's C++ start-up writes, straight to file descriptor 2
        os.write(2, b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution ...\n")
        os.write(2, b"Warp error: something else\n")

    monkeypatch.setattr(kernels.wp, "init", native_init)
    kernels._init_warp()
    err = capfd.readouterr().err
    assert "NVIDIA CUDA driver" not in err
    assert "Warp error: something else" in err


def test_a_simulator_process_writes_nothing_to_stderr() -> None:
    import subprocess

    code = "from lerobot_dough.sim import DoughCell; c = DoughCell(); c.reset(seed=0); c.render()"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
