"""Helpers shared by the ``lerobot-dough`` commands."""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import logging
import re
import sys
import types
import typing
from collections.abc import Callable
from pathlib import Path

import draccus
import draccus.argparsing
import draccus.help_formatter
import draccus.utils

from lerobot_dough.utils.console import quiet_libraries
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

#: Choice base class (module, name) -> (our package that registers its types, plug-in distribution prefixes).
#: draccus builds ``--robot.type``'s choices from the registry when it parses, so the types must be imported first.
_CHOICE_REGISTRIES: dict[tuple[str, str], tuple[str, tuple[str, ...]]] = {
    ("lerobot.robots.config", "RobotConfig"): ("lerobot_dough.robots", ("lerobot_robot_", "lerobot_camera_")),
    ("lerobot.teleoperators.config", "TeleoperatorConfig"): (
        "lerobot_dough.teleoperators",
        ("lerobot_teleoperator_",),
    ),
}


def init_logging(level: int = logging.INFO) -> None:
    """LeRobot-style logging: one line per record, time and level first."""
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", force=True)


def _field_classes(config_cls: type, seen: set[type] | None = None) -> set[type]:
    """Every class named in the (nested) dataclass fields of ``config_cls``, unions and containers unpacked."""
    seen = set() if seen is None else seen
    if config_cls in seen or not dataclasses.is_dataclass(config_cls):
        return seen
    seen.add(config_cls)
    try:
        hints = typing.get_type_hints(config_cls)
    except Exception:  # an unresolvable annotation: fall back to what the fields name
        hints = {f.name: f.type for f in dataclasses.fields(config_cls) if isinstance(f.type, type)}
    stack = list(hints.values())
    while stack:
        hint = stack.pop()
        if isinstance(hint, type) and not isinstance(hint, types.GenericAlias):
            if dataclasses.is_dataclass(hint):
                _field_classes(hint, seen)
            seen.add(hint)
        stack.extend(typing.get_args(hint))
    return seen


def _import_plugins(prefixes: tuple[str, ...]) -> None:
    """Import installed distributions named ``<prefix>*`` (LeRobot's plug-in convention), as its scripts do."""
    for dist in importlib.metadata.distributions():
        name = dist.metadata.get("Name") or ""
        if name.startswith(prefixes) and name.replace("-", "_") not in sys.modules:
            try:
                importlib.import_module(name.replace("-", "_"))
            except Exception as err:  # a broken third-party plug-in must not stop our command
                logger.warning("could not import the LeRobot plug-in %s: %s", name, err)


def register_choice_types(config_cls: type) -> None:
    """Register the robot / teleoperator types that ``config_cls``'s ``--robot.type`` etc. choose from.

    Only the registries the config actually uses are filled, so commands without a robot start fast.
    """
    classes = _field_classes(config_cls)
    for (module, name), (ours, prefixes) in _CHOICE_REGISTRIES.items():
        base = getattr(sys.modules.get(module), name, None)  # not imported: no field can name it
        if base is None or not any(isinstance(c, type) and issubclass(c, base) for c in classes):
            continue
        try:
            importlib.import_module(ours)
        except ImportError as err:  # e.g. an optional dependency of one robot is missing
            logger.warning("could not import %s: %s", ours, err)
        _import_plugins(prefixes)


#: The ``:`` that a ``#:`` field comment leaves at the start of each line of draccus's help text.
_COMMENT_MARK = re.compile(r"^[ \t]*:[ \t]?", re.MULTILINE)


class HelpFormatter(draccus.help_formatter.SimpleHelpFormatter):
    """draccus's help layout, with the ``:`` of ``#:`` field comments (the project's convention) left out."""

    def _split_lines(self, text: str, width: int) -> list[str]:  # a flag's help
        return super()._split_lines(_COMMENT_MARK.sub("", text), width)  # type: ignore[no-any-return]

    def _fill_text(self, text: str, width: int, indent: str) -> str:  # a group's description
        return super()._fill_text(_COMMENT_MARK.sub("", text), width, indent)  # type: ignore[no-any-return]

    def add_arguments(self, actions) -> None:  # one section's flags
        # draccus registers "--<field> (config file for the field)" of a nested, optional dataclass twice.
        seen: set[tuple[str, ...]] = set()
        unique = []
        for action in actions:
            key = tuple(action.option_strings)
            if key and key in seen:
                continue
            seen.add(key)
            unique.append(action)
        super().add_arguments(unique)


def build_parser[T](config_cls: type[T]) -> draccus.argparsing.ArgumentParser[T]:
    """The draccus parser of ``config_cls`` as :func:`run_command` uses it (``--help`` shows its options).

    The field descriptions are the comments above the fields (draccus's rule; see tests/test_help.py).
    """
    register_choice_types(config_cls)
    return draccus.argparsing.ArgumentParser(config_class=config_cls, formatter_class=HelpFormatter)


def _user_error(err: BaseException) -> BaseException | None:
    """The user-fixable error behind ``err``: a :class:`DoughUserError`, or a config's ``ValueError``."""
    if isinstance(err, DoughUserError):
        return err
    if isinstance(err, draccus.utils.ParsingError):  # draccus wraps what a config's __post_init__ raised
        cause = err.__cause__
        while cause is not None and not isinstance(cause, ValueError):
            cause = cause.__cause__
        return cause
    return None


def run_command[T](
    config_cls: type[T],
    main_fn: Callable[[T], object],
    argv: list[str] | None,
    rewrite_args: Callable[[list[str]], tuple[list[str], object]] | None = None,
) -> None:
    """Parse ``argv`` into ``config_cls`` with draccus (``--key=value``, ``--config_path=x.yaml``) and run.

    ``rewrite_args`` maps the arguments first (e.g. from another script's conventions); what it returns beside
    them (say, a temporary folder) is kept alive until the command ends.
    A bad flag or file (see :func:`_user_error`) ends the command with its message and exit code 2, the way
    argparse reports a bad option (an error's ``exit_code`` attribute may choose another code: a push that
    failed after the work exits 1); anything else keeps its traceback.
    """
    init_logging()
    quiet_libraries()
    parser = build_parser(config_cls)
    try:
        if rewrite_args is not None:
            argv, _keep = rewrite_args(list(sys.argv[1:] if argv is None else argv))
        cfg = parser.parse_args(argv)
        main_fn(cfg)
    except (DoughUserError, draccus.utils.ParsingError) as err:
        cause = _user_error(err)
        if cause is None:
            raise
        prog = sys.argv[0] if sys.argv[0].startswith("lerobot-dough") else Path(sys.argv[0]).name
        print(f"{prog}: error: {cause}", file=sys.stderr)
        raise SystemExit(getattr(cause, "exit_code", 2)) from None
