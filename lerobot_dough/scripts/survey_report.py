"""``lerobot-dough survey-report``: SUS and NASA-TLX scores and figures from the game's questionnaires."""

from __future__ import annotations

from lerobot_dough.teleoperators.dough_game.survey import SurveyReportConfig, survey_report
from lerobot_dough.utils.cli import run_command


def main(argv: list[str] | None = None) -> None:
    run_command(SurveyReportConfig, survey_report, argv)


if __name__ == "__main__":
    main()
