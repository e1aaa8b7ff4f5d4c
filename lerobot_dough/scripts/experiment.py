"""``lerobot-dough experiment``: the thesis's whole protocol as one command (docs/experiment.md).

``--preset=quick|single_task|study|thesis`` reads ``configs/experiment/<preset>.yaml``; flags override it.
"""

from __future__ import annotations

from lerobot_dough.experiment.pipeline import ExperimentConfig, preset_file_args, run_experiment
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(ExperimentConfig, run_experiment, argv, rewrite_args=preset_file_args)


if __name__ == "__main__":
    main()
