"""The thesis's two evaluation metrics and the report tables on hand-made IoU sequences."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from lerobot_dough.experiment.report import markdown_table, write_report_files
from lerobot_dough.reward.metrics import (
    AttemptResult,
    best_improvement,
    improvement_band,
    last_improvement,
    mean_table,
)


def test_last_and_best_improvement() -> None:
    ious = [0.40, 0.55, 0.70, 0.35]
    assert last_improvement(ious) == pytest.approx(-0.05)
    assert best_improvement(ious) == pytest.approx(0.30)


def test_best_improvement_counts_s0_so_it_is_never_negative() -> None:
    assert best_improvement([0.5, 0.4, 0.3]) == 0.0
    assert last_improvement([0.5, 0.4, 0.3]) == pytest.approx(-0.2)


@pytest.mark.parametrize("bad", [[], [0.2, float("nan")], [1.2], [[0.1, 0.2]]])
def test_bad_sequences_are_rejected(bad: list) -> None:
    with pytest.raises(ValueError):
        last_improvement(bad)


def _results() -> list[AttemptResult]:
    return [
        AttemptResult("iql", "dent", 0, (0.5, 0.6, 0.7)),
        AttemptResult("iql", "dent", 1, (0.5, 0.4)),
        AttemptResult("random", "dent", 0, (0.5, 0.2, 0.1)),
        AttemptResult("random", "dent", 1, (0.5, 0.5, 0.3)),
        AttemptResult("iql", "cut", 0, (0.3, 0.3)),
        AttemptResult("random", "cut", 0, (0.3, 0.35)),
    ]


def test_mean_table_averages_attempts() -> None:
    table = mean_table(_results(), "last")
    assert table["iql"]["dent"] == pytest.approx((0.2 - 0.1) / 2)
    assert table["random"]["dent"] == pytest.approx((-0.4 - 0.2) / 2)
    best = mean_table(_results(), "best")
    assert best["iql"]["dent"] == pytest.approx((0.2 + 0.0) / 2)


def test_band_pads_short_attempts_with_their_last_value() -> None:
    dent = [r for r in _results() if r.policy == "iql" and r.task == "dent"]
    mean, lo, hi = improvement_band(dent)
    np.testing.assert_allclose(mean, [0.0, 0.0, 0.05])
    np.testing.assert_allclose(lo, [0.0, -0.1, -0.1])
    np.testing.assert_allclose(hi, [0.0, 0.1, 0.2])


def test_markdown_marks_the_best_per_column() -> None:
    text = markdown_table(_results(), "last", "caption")
    iql_row = next(line for line in text.splitlines() if line.startswith("| iql"))
    random_row = next(line for line in text.splitlines() if line.startswith("| random"))
    half = 12.706 * np.std([0.2, -0.1], ddof=1) / np.sqrt(2)  # the t-interval over iql's two dent attempts
    assert f"**+0.050 ± {half:.3f}**" in iql_row  # dent: iql 0.05 beats random -0.3
    assert "**+0.050**" in random_row  # cut: random 0.05 (one attempt) beats iql 0.0
    assert iql_row.endswith("**+0.050** |")  # sum of the means: 0.05 vs -0.25


def test_report_files(tmp_path) -> None:
    paths = write_report_files(_results(), tmp_path)
    for p in paths.values():
        assert p.is_file() and p.stat().st_size > 0
    rows = list(csv.reader(paths["table_last_csv"].open()))
    assert rows[0] == ["Policy", "dent", "cut", "Sum"]
    assert float(rows[1][-1]) == pytest.approx(0.05)
