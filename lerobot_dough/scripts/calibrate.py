"""``lerobot-dough calibrate``: AprilTag camera-to-base calibration of a dough robot (docs/hardware.md)."""

from __future__ import annotations

import lerobot_dough.robots  # noqa: F401  (registers ur5_robotiq and dough_sim for --robot.type)
from lerobot_dough.robots.calibration import CalibrateConfig, run_calibration
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(CalibrateConfig, run_calibration, argv)


if __name__ == "__main__":
    main()
