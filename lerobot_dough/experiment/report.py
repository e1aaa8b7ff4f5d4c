"""Tables 6.3 / 6.4 (markdown + CSV, best per column in bold) and Fig. 6.8 (IoU improvement over time)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lerobot_dough.reward.metrics import AttemptResult, improvement_band, mean_table


def _ordered(results: Sequence[AttemptResult]) -> tuple[list[str], list[str]]:
    policies = list(dict.fromkeys(r.policy for r in results))
    tasks = list(dict.fromkeys(r.task for r in results))
    return policies, tasks


def table_rows(results: Sequence[AttemptResult], metric: str) -> tuple[list[str], list[list[object]]]:
    """Header and rows (policy, per-task means..., sum) for one metric."""
    policies, tasks = _ordered(results)
    means = mean_table(results, metric)
    header = ["Policy", *tasks, "Sum"]
    rows: list[list[object]] = []
    for p in policies:
        values = [means[p].get(t, float("nan")) for t in tasks]
        rows.append([p, *values, float(np.nansum(values))])
    return header, rows


def markdown_table(results: Sequence[AttemptResult], metric: str, caption: str) -> str:
    header, rows = table_rows(results, metric)
    columns = list(zip(*[r[1:] for r in rows], strict=True)) if rows else []
    best = [max(col) for col in columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [str(row[0])]
        for value, top in zip(row[1:], best, strict=True):
            text = f"{value:.3f}"
            # Ties are all marked: several policies can share the best value (often 0.000).
            cells.append(f"**{text}**" if np.isclose(value, top) and len(rows) > 1 else text)
        lines.append("| " + " | ".join(cells) + " |")
    return f"{caption}\n\n" + "\n".join(lines) + "\n"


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

    from lerobot_dough.experiment.summary import group_of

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
