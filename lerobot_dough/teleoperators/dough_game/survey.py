"""``lerobot-dough survey-report``: SUS and NASA-TLX scores of the stored survey answers, and thesis Figs. 6.1-6.4.

Reads the answers the survey page stored in the game's SQLite file, prints one table row per participant
(SUS score, raw TLX), writes ``summary.json`` and the figures as PNG:

- ``fig6_1_bars.png``: response distributions of the overall rating and of the single-camera statement;
- ``fig6_2_experience.png``: box plot of the experience statements (median line, mean triangle);
- ``fig6_3_tlx.png``: box plot of the NASA-TLX subscales;
- ``fig6_4_sus.png``: SUS score per participant and the score contribution of each SUS item.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_dough.teleoperators.dough_game.config import DEFAULT_DB_PATH
from lerobot_dough.teleoperators.dough_game.questionnaire import (
    EXPERIENCE_ITEMS,
    OVERALL,
    SUS_KEYS,
    TLX_ITEMS,
    raw_tlx,
    sus_contributions,
    sus_score,
    validate_answers,
)
from lerobot_dough.teleoperators.dough_game.store import GameStore

logger = logging.getLogger(__name__)


@dataclass
class SurveyReportConfig:
    #: The game's SQLite file (the one ``lerobot-dough play`` used).
    db_path: Path = DEFAULT_DB_PATH
    #: Folder for summary.json and the figures.
    output_dir: Path = Path("outputs/survey_report")


@dataclass(frozen=True)
class SurveySummary:
    n: int
    sus: list[float]
    tlx: list[float]
    sus_mean: float
    tlx_mean: float
    tlx_items_mean: dict[str, float]
    sus_items_mean: dict[str, float]
    figures: list[str]

    def to_json(self) -> dict[str, Any]:
        return self.__dict__.copy()


def summarize(responses: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Per-participant SUS scores, raw TLX and item matrices from validated answer sheets."""
    sheets = [validate_answers(r) for r in responses]
    sus = np.array([sus_score(s) for s in sheets], dtype=float)
    tlx = np.array([raw_tlx(s) for s in sheets], dtype=float)
    items = {
        "experience": np.array([[s[k] for k, _ in EXPERIENCE_ITEMS] for s in sheets], dtype=float),
        "tlx": np.array([[s[k] for k, _, _ in TLX_ITEMS] for s in sheets], dtype=float),
        "sus_contrib": np.array([sus_contributions(s) for s in sheets], dtype=float),
        "overall": np.array([s["overall"] for s in sheets], dtype=int),
        "camera": np.array([s["camera_not_sufficient"] for s in sheets], dtype=int),
    }
    return sus, tlx, items


def _boxplot(ax: Any, data: np.ndarray, labels: list[str]) -> None:
    # matplotlib's defaults match the thesis: orange median, green mean triangle, whiskers at 1.5 IQR.
    ax.boxplot(data, showmeans=True, whis=1.5)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20, ha="right")


def draw_figures(sus: np.ndarray, tlx: np.ndarray, items: dict[str, np.ndarray], out: Path) -> list[Path]:
    """Write thesis Figs. 6.1-6.4 as PNG files into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.bar(OVERALL, [int(np.sum(items["overall"] == v)) for v in range(1, 6)], color="tab:blue")
    a.set_title("(a) Overall experience")
    a.set_ylabel("responses")
    b.bar(
        [str(v) for v in range(1, 8)],
        [int(np.sum(items["camera"] == v)) for v in range(1, 8)],
        color="tab:blue",
    )
    b.set_title("(b) The camera image is not sufficient")
    b.set_xlabel("1 (not at all) .. 7 (yes, absolutely)")
    fig.tight_layout()
    paths.append(out / "fig6_1_bars.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.2))
    _boxplot(ax, items["experience"], [text for _, text in EXPERIENCE_ITEMS])
    ax.set_ylim(0.5, 7.5)
    ax.set_ylabel("1 (not at all) .. 7 (yes, absolutely)")
    ax.set_title("Task-specific questions")
    fig.tight_layout()
    paths.append(out / "fig6_2_experience.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    _boxplot(ax, items["tlx"], [key.removeprefix("tlx_").capitalize() for key, _, _ in TLX_ITEMS])
    ax.set_ylim(-5, 105)
    ax.set_ylabel("rating (0 .. 100)")
    ax.set_title(f"NASA-TLX (raw TLX mean {float(np.mean(tlx)):.1f})")
    fig.tight_layout()
    paths.append(out / "fig6_3_tlx.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.bar([str(i + 1) for i in range(len(sus))], sus, color="tab:blue")
    a.axhline(float(np.mean(sus)), color="tab:green", linestyle="--", label=f"mean {float(np.mean(sus)):.1f}")
    a.set_ylim(0, 100)
    a.set_xlabel("participant")
    a.set_ylabel("SUS score")
    a.set_title("(a) SUS score per participant")
    a.legend()
    _boxplot(b, items["sus_contrib"], [str(i) for i in range(1, len(SUS_KEYS) + 1)])
    b.set_ylim(-0.3, 4.3)
    b.set_xlabel("SUS item")
    b.set_ylabel("score contribution (0 .. 4)")
    b.set_title("(b) Contribution of each item")
    fig.tight_layout()
    paths.append(out / "fig6_4_sus.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def survey_report(cfg: SurveyReportConfig) -> SurveySummary:
    db_path = Path(cfg.db_path)
    if not db_path.is_file():
        raise FileNotFoundError(f"no game database at {db_path} (pass --db_path=<the file 'play' used>)")
    responses = GameStore(db_path).survey_responses()
    if not responses:
        raise ValueError(f"{db_path} holds no survey responses yet")
    sus, tlx, items = summarize(responses)
    figures = draw_figures(sus, tlx, items, Path(cfg.output_dir))
    summary = SurveySummary(
        n=len(responses),
        sus=sus.tolist(),
        tlx=tlx.tolist(),
        sus_mean=float(np.mean(sus)),
        tlx_mean=float(np.mean(tlx)),
        tlx_items_mean={
            key: float(v) for (key, _, _), v in zip(TLX_ITEMS, items["tlx"].mean(0), strict=True)
        },
        sus_items_mean={k: float(v) for k, v in zip(SUS_KEYS, items["sus_contrib"].mean(0), strict=True)},
        figures=[str(p) for p in figures],
    )
    (Path(cfg.output_dir) / "summary.json").write_text(json.dumps(summary.to_json(), indent=2))
    print("| participant | SUS | raw TLX |\n| --- | --- | --- |")
    for i, (s, t) in enumerate(zip(sus, tlx, strict=True), start=1):
        print(f"| {i} | {s:.1f} | {t:.1f} |")
    print(f"| mean (n={len(sus)}) | {summary.sus_mean:.1f} | {summary.tlx_mean:.1f} |")
    weak = [f"{i}" for i, v in enumerate(items["sus_contrib"].mean(0), start=1) if v < 3]
    print(f"SUS items with a mean contribution below 3: {', '.join(weak) or 'none'}")
    logger.info("figures written to %s", cfg.output_dir)
    return summary
