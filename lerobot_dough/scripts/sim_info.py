"""``lerobot-dough sim-info``: print the simulated cell's parameters and render a preview."""

from __future__ import annotations

from lerobot_dough.sim.info import SimInfoConfig, sim_info
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(SimInfoConfig, sim_info, argv)


if __name__ == "__main__":
    main()
