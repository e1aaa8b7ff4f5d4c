"""``lerobot-dough evaluate``: run policies and planners on the 8 evaluation tasks: Tables 6.3 and 6.4 (docs/experiment.md)."""

from __future__ import annotations

from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(EvaluateConfig, evaluate, argv)


if __name__ == "__main__":
    main()
