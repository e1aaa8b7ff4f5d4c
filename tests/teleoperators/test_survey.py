"""Questionnaire validation, SUS / raw TLX scoring and the survey-report command (figures 6.1-6.4)."""

from __future__ import annotations

from typing import Any

import pytest

from lerobot_dough.scripts.survey_report import main
from lerobot_dough.teleoperators.dough_game.questionnaire import (
    ITEMS,
    SUS_KEYS,
    TLX_ITEMS,
    SurveyError,
    raw_tlx,
    sus_contributions,
    sus_score,
    validate_answers,
)
from lerobot_dough.teleoperators.dough_game.store import GameStore
from lerobot_dough.teleoperators.dough_game.survey import SurveyReportConfig, survey_report


def full_answers(
    sus: list[int], tlx: list[int] | None = None, camera: int = 4, overall: int = 4
) -> dict[str, Any]:
    answers: dict[str, Any] = {"gender": 0, "age": 1, "overall": overall}
    answers |= {
        "instructions_clear": 6,
        "technical_issues": 2,
        "learned_quickly": 5,
        "encouraged_high_score": 7,
    }
    answers["camera_not_sufficient"] = camera
    for (key, _, _), value in zip(TLX_ITEMS, tlx or [70, 10, 20, 40, 65, 15], strict=True):
        answers[key] = value
    answers |= dict(zip(SUS_KEYS, sus, strict=True))
    return answers


@pytest.mark.parametrize(
    ("sus", "expected"),
    [
        ([5, 1, 5, 1, 5, 1, 5, 1, 5, 1], 100.0),  # best possible
        ([1, 5, 1, 5, 1, 5, 1, 5, 1, 5], 0.0),  # worst possible
        ([3] * 10, 50.0),  # neutral
        ([4, 2, 4, 2, 4, 2, 4, 2, 4, 2], 75.0),
        ([4, 2, 5, 1, 4, 1, 3, 2, 3, 4], 72.5),  # contributions 3,3,4,4,3,4,2,3,2,1 = 29
    ],
)
def test_sus_standard_scoring(sus: list[int], expected: float) -> None:
    assert sus_score(full_answers(sus)) == expected


def test_sus_contributions_alternate_item_polarity() -> None:
    assert sus_contributions(full_answers([1, 1, 1, 1, 1, 1, 1, 1, 1, 1])) == [0, 4] * 5
    assert sus_contributions(full_answers([5] * 10)) == [4, 0] * 5


def test_raw_tlx_is_the_mean_of_the_six_subscales() -> None:
    assert raw_tlx(full_answers([3] * 10, tlx=[70, 10, 20, 40, 65, 15])) == pytest.approx(220 / 6)
    assert raw_tlx(full_answers([3] * 10, tlx=[0] * 6)) == 0.0


def test_validation_names_the_problem() -> None:
    ok = full_answers([3] * 10)
    assert validate_answers({**ok, "comment": "  nice  "})["comment"] == "nice"
    with pytest.raises(SurveyError, match="sus_7"):
        validate_answers({k: v for k, v in ok.items() if k != "sus_7"})
    with pytest.raises(SurveyError, match="tlx_mental"):
        validate_answers({**ok, "tlx_mental": 7})  # not on the 0..100 step-5 scale
    with pytest.raises(SurveyError, match="learned_quickly"):
        validate_answers({**ok, "learned_quickly": 8})
    with pytest.raises(SurveyError, match="overall"):
        validate_answers({**ok, "overall": True})
    with pytest.raises(SurveyError, match="unknown survey item"):
        validate_answers({**ok, "favourite_colour": 1})
    with pytest.raises(SurveyError, match="comment"):
        validate_answers({**ok, "comment": "x" * 5000})
    assert len(ITEMS) == 24  # 2 demographics + 1 overall + 5 experience + 6 TLX + 10 SUS (+ free comment)


def test_survey_report_scores_and_draws_the_figures(tmp_path, capsys) -> None:
    db = tmp_path / "game.sqlite"
    store = GameStore(db)
    store.add_survey_response(full_answers([4, 2, 4, 2, 4, 2, 4, 2, 4, 2], camera=2, overall=5), "Ann")
    store.add_survey_response(full_answers([3] * 10, tlx=[50] * 6, camera=6), "Bob")
    store.add_survey_response(full_answers([5, 1, 5, 1, 5, 1, 5, 1, 5, 1], tlx=[0] * 6))
    out = tmp_path / "report"
    summary = survey_report(SurveyReportConfig(db_path=db, output_dir=out))
    assert summary.n == 3
    assert summary.sus == [75.0, 50.0, 100.0]
    assert summary.sus_mean == pytest.approx(75.0)
    assert summary.tlx == pytest.approx([220 / 6, 50.0, 0.0])
    assert summary.tlx_items_mean["tlx_mental"] == pytest.approx((70 + 50 + 0) / 3)
    assert summary.sus_items_mean["sus_1"] == pytest.approx((3 + 2 + 4) / 3)
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["fig6_1_bars.png", "fig6_2_experience.png", "fig6_3_tlx.png", "fig6_4_sus.png"]
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert (out / "summary.json").is_file()
    printed = capsys.readouterr().out
    assert "| mean (n=3) | 75.0 |" in printed


def test_survey_report_command_errors_clearly(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="no game database"):
        main([f"--db_path={tmp_path / 'missing.sqlite'}", f"--output_dir={tmp_path}"])
    GameStore(tmp_path / "empty.sqlite")
    with pytest.raises(ValueError, match="no survey responses"):
        main([f"--db_path={tmp_path / 'empty.sqlite'}", f"--output_dir={tmp_path}"])
