"""Tables 6.3 / 6.4 (markdown + CSV, best learned value per column in bold) and Fig. 6.8 (IoU improvement over
time): the one writer of the evaluation's tables, for ``lerobot-dough evaluate``'s files and the experiment's
``report.md`` (``summary.py``) alike.

A table's row is a group of runs that differ only in their training seed (``iql_crop3_s0`` .. ``iql_crop3_s2``
of ``iql_crop3``; the experiment passes ``groups``, run -> group): a group's number for a task is the mean over
its seeds of each seed's mean over attempts, and its interval is Student's t over the seeds. A group with one
member (``scripted``) gets its interval over attempts instead. Without ``groups`` (a standalone evaluation), a
name ``<group>_s<k>`` is read as seed k of its group.
"""

from __future__ import annotations

import csv
import math
import re
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the metrics module's package imports torch: `lerobot-dough compare` reads CSVs only
    from lerobot_dough.reward.metrics import AttemptResult

#: Two-sided 95 % quantiles of Student's t by degrees of freedom (1..30); above that, the normal 1.96.
_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
        2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
        2.045, 2.042)  # fmt: skip
_SEED = re.compile(r"^(?P<group>.+)_s(?P<seed>\d+)$")
#: Rows that are references, not learned policies: the tasks' scripts and the simulator oracle (it plans on the
#: simulator's state). They get no bold and no sentence of their own.
REFERENCES: tuple[str, ...] = ("scripted", "oracle")


def ci95(values: list[float]) -> tuple[float, float]:
    """(mean, half-width of the 95 % t-interval); the half-width is nan for fewer than two values."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        return float("nan"), float("nan")
    if arr.size < 2:
        return float(arr.mean()), float("nan")
    dof = arr.size - 1
    t = _T95[dof - 1] if dof <= len(_T95) else 1.96
    return float(arr.mean()), float(t * arr.std(ddof=1) / math.sqrt(arr.size))


def group_of(policy: str, groups: dict[str, str] | None = None) -> str:
    """The group (report row) of a policy: from ``groups`` when given, else from a ``_s<k>`` suffix."""
    if groups is not None:
        return groups.get(policy, policy)
    m = _SEED.match(policy)
    return m.group("group") if m else policy


def seed_index(policy: str) -> int | None:
    """The training seed index k of a run named ``<group>_s<k>`` (``iql_src_s2`` -> 2), else None."""
    m = _SEED.match(policy)
    return int(m.group("seed")) if m else None


def fmt_interval(mean: float, half: float) -> str:
    """``+m.mmm ± h.hhh`` (``+m.mmm`` without an interval)."""
    return f"{mean:+.3f}" if math.isnan(half) else f"{mean:+.3f} ± {half:.3f}"


def seed_table(
    rows: list[dict], metric: str, groups: dict[str, str] | None = None
) -> tuple[list[str], dict[str, dict[str, tuple[float, float]]]]:
    """tasks, and group -> task (and "Sum") -> (mean, 95 % half-width) of ``metric``."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    per_run: dict[str, dict[str, dict[str, list[float]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for r in rows:
        per_run[group_of(r["policy"], groups)][r["policy"]][r["task"]].append(float(r[metric]))
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for group, runs in per_run.items():
        cells: dict[str, tuple[float, float]] = {}
        if len(runs) > 1:  # interval over seeds
            for task in tasks:
                cells[task] = ci95([float(np.mean(v[task])) for v in runs.values() if task in v])
            cells["Sum"] = ci95([sum(float(np.mean(v[t])) for t in tasks if t in v) for v in runs.values()])
        else:  # one run: interval over its attempts
            (only,) = runs.values()
            for task in tasks:
                cells[task] = ci95(only.get(task, []))
            counts = {len(only[t]) for t in tasks if t in only}
            if len(counts) == 1:  # attempt a of every task: one sum each
                (n,) = counts
                cells["Sum"] = ci95([sum(only[t][a] for t in tasks if t in only) for a in range(n)])
            else:  # tasks with other numbers of attempts: the sum of the means, without an interval
                cells["Sum"] = (float(sum(np.mean(only[t]) for t in tasks if t in only)), float("nan"))
        out[group] = cells
    return tasks, out


def markdown_seed_table(
    rows: list[dict], metric: str, caption: str, groups: dict[str, str] | None = None
) -> str:
    tasks, table = seed_table(rows, metric, groups)
    header = ["Policy", *tasks, "Sum"]
    lines = [caption, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    learned = [g for g in table if g not in REFERENCES]
    best = {c: max(table[g][c][0] for g in learned) for c in [*tasks, "Sum"]} if learned else {}
    for group, cells in table.items():
        row = [group]
        for c in [*tasks, "Sum"]:
            text = fmt_interval(*cells[c])
            row.append(f"**{text}**" if group in learned and np.isclose(cells[c][0], best[c]) else text)
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def attempt_rows(results: Sequence[AttemptResult]) -> list[dict]:
    """The attempts as attempts.csv rows hold them (what :func:`seed_table` and ``paired.py`` read)."""
    return [
        {
            "policy": r.policy,
            "task": r.task,
            "attempt": r.attempt,
            "iou_s0": r.ious[0],
            "last_improvement": r.last,
            "best_improvement": r.best,
        }
        for r in results
    ]


def _ordered(results: Sequence[AttemptResult]) -> tuple[list[str], list[str]]:
    policies = list(dict.fromkeys(r.policy for r in results))
    tasks = list(dict.fromkeys(r.task for r in results))
    return policies, tasks


def table_rows(results: Sequence[AttemptResult], metric: str) -> tuple[list[str], list[list[object]]]:
    """Header and rows (policy, per-task means..., sum) for one metric."""
    policies, tasks = _ordered(results)
    from lerobot_dough.reward.metrics import mean_table

    means = mean_table(results, metric)
    header = ["Policy", *tasks, "Sum"]
    rows: list[list[object]] = []
    for p in policies:
        values = [means[p].get(t, float("nan")) for t in tasks]
        rows.append([p, *values, float(np.nansum(values))])
    return header, rows


def markdown_table(results: Sequence[AttemptResult], metric: str, caption: str) -> str:
    """Table 6.3 (``metric="last"``) or 6.4 (``"best"``) of one evaluation, one row per policy (each its own
    group: its interval is over its attempts)."""
    key = {"last": "last_improvement", "best": "best_improvement"}[metric]
    policies = dict.fromkeys(r.policy for r in results)
    return markdown_seed_table(attempt_rows(results), key, caption, {p: p for p in policies})


def write_csv(results: Sequence[AttemptResult], metric: str, path: Path) -> None:
    header, rows = table_rows(results, metric)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow([row[0], *(f"{v:.6f}" for v in row[1:])])


def write_attempts_csv(results: Sequence[AttemptResult], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "policy",
                "task",
                "attempt",
                "iou_s0",
                "iou_last",
                "last_improvement",
                "best_improvement",
                "decisions",
                "seconds_per_decision",
            ]
        )
        for r in results:
            times = r.decision_seconds
            writer.writerow(
                [
                    r.policy,
                    r.task,
                    r.attempt,
                    f"{r.ious[0]:.6f}",
                    f"{r.ious[-1]:.6f}",
                    f"{r.last:.6f}",
                    f"{r.best:.6f}",
                    len(times),
                    f"{sum(times) / len(times):.4f}" if times else "",
                ]
            )


def plot_improvement_over_time(results: Sequence[AttemptResult], path: Path) -> None:
    """Fig. 6.8: one panel per task; per policy, the mean over its attempts and min/max band.

    The seeds of one policy (``iql_src_s0``, ``iql_src_s1``, ...) are one line: with 5 seeds of 8 policies a line
    per seed cannot be read.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lerobot_dough.reward.metrics import improvement_band

    policies, tasks = _ordered(results)
    groups = list(dict.fromkeys(group_of(p) for p in policies))
    cols = 4
    rows = int(np.ceil(len(tasks) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols + 2, 3 * rows), squeeze=False)
    colors = plt.get_cmap("tab20" if len(groups) > 10 else "tab10")
    for k, task in enumerate(tasks):
        ax = axes[k // cols][k % cols]
        s0 = [r.ious[0] for r in results if r.task == task]
        for j, group in enumerate(groups):
            attempts = [r for r in results if r.task == task and group_of(r.policy) == group]
            if not attempts:
                continue
            mean, lo, hi = improvement_band(attempts)
            steps = np.arange(len(mean))
            ax.plot(steps, mean, color=colors(j % colors.N), label=group)
            ax.fill_between(steps, lo, hi, color=colors(j % colors.N), alpha=0.12)
        ax.axhline(0.0, color="grey", lw=0.5)
        ax.set_title(f"{task} (mean IoU s0 = {np.mean(s0):.2f})", fontsize=9)
        ax.set_xlabel("step")
        ax.set_ylabel("IoU improvement")
    for k in range(len(tasks), rows * cols):
        axes[k // cols][k % cols].axis("off")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=8)
    fig.tight_layout(rect=(0, 0, 1 - 1.6 / (4 * cols + 2), 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_start_state_error(errors: dict[str, list[float]], path: Path) -> None:
    """Fig. 6.7: mean pixel difference of each attempt's start state to the task's reference, per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.5))
    names = list(errors)
    ax.boxplot([errors[n] for n in names], whis=(0, 100))
    ax.set_xticks(range(1, len(names) + 1), names, rotation=20)
    ax.set_ylabel("mean pixel error")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report_files(results: Sequence[AttemptResult], out_dir: Path) -> dict[str, Path]:
    """Write both tables (markdown + CSV), the per-attempt CSV and Fig. 6.8; return the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "table_last_md": out_dir / "table_6_3_last_state.md",
        "table_best_md": out_dir / "table_6_4_best_state.md",
        "table_last_csv": out_dir / "table_6_3_last_state.csv",
        "table_best_csv": out_dir / "table_6_4_best_state.csv",
        "attempts_csv": out_dir / "attempts.csv",
        "figure": out_dir / "fig_6_8_improvement_over_time.png",
    }
    paths["table_last_md"].write_text(
        markdown_table(results, "last", "Mean IoU improvement of the last state compared to s_0 (Table 6.3).")
    )
    paths["table_best_md"].write_text(
        markdown_table(results, "best", "Mean IoU improvement of the best state compared to s_0 (Table 6.4).")
    )
    write_csv(results, "last", paths["table_last_csv"])
    write_csv(results, "best", paths["table_best_csv"])
    write_attempts_csv(results, paths["attempts_csv"])
    plot_improvement_over_time(results, paths["figure"])
    return paths
