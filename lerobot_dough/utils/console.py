"""A readable console inside our commands: libraries' tracebacks-as-warnings and per-shard bars, tamed.

Opening a LeRobot dataset where torchcodec cannot load FFmpeg logs a page of tracebacks, every time a dataset
is opened, before LeRobot falls back to pyav; ``datasets`` draws "Map" and "Generating train split" bars for
every shard it reads; LeRobot's aggregation logs each of its steps. Inside a ``lerobot-dough`` command (see
:func:`quiet_libraries`) the fallback is reported in one line and then chosen for good, the ``datasets`` bars are
off and the step logs are below the shown level, while the libraries' real warnings still come through.
Worker processes that a command spawns inherit :data:`QUIET_ENV` and quiet themselves the same way when they
import this package (``lerobot_dough/__init__.py``), without the one-line notice (the parent gives it).
"""

from __future__ import annotations

import importlib
import logging
import os
import re
import sys
import warnings

#: Set by :func:`quiet_libraries` for the command's process and inherited by its workers.
QUIET_ENV = "LEROBOT_DOUGH_QUIET"
#: The logger LeRobot reports the decoder fallback on, and the modules that hold its backend chooser.
_BACKEND_LOGGER = "lerobot.utils.import_utils"
_BACKEND_MODULES = (
    "lerobot.utils.import_utils",
    "lerobot.datasets.lerobot_dataset",
    "lerobot.datasets.video_utils",
)
#: Loggers whose INFO lines are the library's own step-by-step progress (and matplotlib's first-run font scan).
_CHATTY_LOGGERS = ("lerobot.datasets.aggregate", "lerobot.configs.video", "matplotlib.font_manager")
#: Loggers whose warnings say nothing a user can act on: torch's C++ extension builder notes, on every
#: compiled IQL run of a CPU machine, that there is no CUDA runtime.
_CPU_ONLY_NOTES = ("torch.utils.cpp_extension",)
#: INFO lines logged on the root logger that only repeat what the command already knows.
_ROOT_CHATTER = ("Imported third-party plugin",)


def _pin_video_backend(name: str) -> None:
    """Make LeRobot's decoder choice final: later datasets use ``name`` without trying torchcodec again."""

    def chosen() -> str:
        return name

    for module in _BACKEND_MODULES:
        mod = sys.modules.get(module)
        if mod is not None and hasattr(mod, "get_safe_default_video_backend"):
            mod.get_safe_default_video_backend = chosen  # type: ignore[attr-defined]


def fallback_notice(message: str) -> str:
    """One line for LeRobot's torchcodec fallback message (which embeds every FFmpeg load traceback)."""
    missing = sorted(set(re.findall(r"(lib[\w.+-]+\.so[\w.]*): cannot open shared object file", message)))
    if "not available in your platform" in message:
        why = "torchcodec is not available on this platform"
    elif missing:
        why = f"torchcodec cannot load FFmpeg ({', '.join(missing[:3])} not found)"
    else:
        why = "torchcodec cannot be loaded"
    return f"video decoding: {why}; LeRobot decodes videos with pyav (install FFmpeg 4-8 for torchcodec)"


class _DecoderFallbackFilter(logging.Filter):
    """Shortens LeRobot's decoder fallback to one line (shown once, only by a command's own process) and pins
    pyav so that the next dataset does not try torchcodec again."""

    announce = False

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if "torchcodec" not in message or "pyav" not in message:
            return True
        _pin_video_backend("pyav")
        if not self.announce:
            return False
        self.announce = False
        record.msg, record.args, record.exc_info = fallback_notice(message), (), None
        return True


_DECODER_FILTER = _DecoderFallbackFilter()


class _RootChatterFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.levelno <= logging.INFO and str(record.msg).startswith(_ROOT_CHATTER))


def _install_filters() -> None:
    backend_logger = logging.getLogger(_BACKEND_LOGGER)
    if _DECODER_FILTER not in backend_logger.filters:
        backend_logger.addFilter(_DECODER_FILTER)
    root = logging.getLogger()
    if not any(isinstance(f, _RootChatterFilter) for f in root.filters):
        root.addFilter(_RootChatterFilter())
    for name in _CHATTY_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    for name in _CPU_ONLY_NOTES:
        logging.getLogger(name).setLevel(logging.ERROR)


def _disable_datasets_bars() -> None:
    # ``datasets`` reads the variable when it is imported, and it then outranks LeRobot's reads, which switch
    # the bars off and back on around every parquet read (each time with a warning that the variable wins).
    os.environ["HF_DATASETS_DISABLE_PROGRESS_BARS"] = "1"
    warnings.filterwarnings("ignore", message="Cannot enable progress bars")
    if "datasets" in sys.modules:  # imported already: give the running module the same setting
        # (the submodule by its name: ``datasets.utils.tqdm`` as an attribute is the tqdm class it exports)
        datasets_tqdm = importlib.import_module("datasets.utils.tqdm")
        datasets_tqdm.HF_DATASETS_DISABLE_PROGRESS_BARS = True
        datasets_tqdm.disable_progress_bars()


def quiet_libraries() -> None:
    """In a command's process: quiet the libraries for the rest of it and for the workers it starts."""
    os.environ[QUIET_ENV] = "1"
    _disable_datasets_bars()
    _install_filters()
    _DECODER_FILTER.announce = True


def quiet_worker() -> None:
    """In a process spawned by a command (``QUIET_ENV`` set): the same, without the decoder notice."""
    if os.environ.get(QUIET_ENV) == "1":
        _disable_datasets_bars()
        _install_filters()
