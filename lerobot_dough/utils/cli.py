"""Helpers shared by the ``lerobot-dough`` commands."""

from __future__ import annotations

import logging
from collections.abc import Callable

import draccus


def init_logging(level: int = logging.INFO) -> None:
    """LeRobot-style logging: one line per record, time and level first."""
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", force=True)


def run_command[T](config_cls: type[T], main_fn: Callable[[T], object], argv: list[str] | None) -> None:
    """Parse ``argv`` into ``config_cls`` with draccus (``--key=value``, ``--config_path=x.yaml``) and run."""
    init_logging()
    cfg = draccus.parse(config_class=config_cls, args=argv)
    main_fn(cfg)
