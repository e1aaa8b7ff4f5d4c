"""The experiment's ``report.md``: Tables 5.1, 6.3 and 6.4 with mean and 95 % confidence intervals over training
seeds, the critics' curves per variant, the held-out action MAE and a reading of the numbers.

The tables are ``report.py``'s (its docstring: how a row's seeds and interval are counted), with the rows the
experiment passes as ``groups`` (run -> group).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path

from lerobot_dough.experiment.paired import mean_over_variants, paired_section
from lerobot_dough.experiment.report import (
    REFERENCES,
    fmt_interval,
    group_of,
    markdown_seed_table,
    seed_table,
)


def _read_attempts(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _read_csv(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def critic_summary(
    runs: dict[str, str], groups: dict[str, str] | None = None
) -> tuple[list[str], dict[str, dict[str, list[dict]]]]:
    """Markdown rows of the critics' extremes per run, and the curves per group and run."""
    lines = [
        "| run | steps | max Q (batch max) | bound r_max / (1 - gamma) | final q_loss | max q_loss | final held-out MAE |",
        "|---|---|---|---|---|---|---|",
    ]
    curves: dict[str, dict[str, list[dict]]] = defaultdict(dict)
    for name, train_dir in runs.items():
        metrics = _read_csv(Path(train_dir) / "train_metrics.csv")
        if not metrics:
            continue
        curves[group_of(name, groups)][name] = metrics
        mae = _read_csv(Path(train_dir) / "eval_mae.csv")
        final_mae = f"{mae[-1]['test_mae']:.4f}" if mae and "test_mae" in mae[-1] else "n/a"
        lines.append(
            f"| {name} | {int(metrics[-1]['step'])} | {max(m['q_max'] for m in metrics):.3f} | "
            f"{metrics[-1]['q_bound']:.3f} | {metrics[-1]['q_loss']:.4f} | {max(m['q_loss'] for m in metrics):.4f} | "
            f"{final_mae} |"
        )
    return lines, curves


def plot_curves(curves: dict[str, dict[str, list[dict]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("q_mean", "Q (mean)"), ("v_mean", "V (mean)"), ("q_loss", "critic loss")]
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.6))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (group, runs) in enumerate(sorted(curves.items())):
        colour = colours[i % len(colours)]
        for j, metrics in enumerate(runs.values()):
            steps = [m["step"] for m in metrics]
            for ax, (key, _) in zip(axes, keys, strict=True):
                ax.plot(
                    steps, [m[key] for m in metrics], color=colour, alpha=0.8, label=group if j == 0 else None
                )
    for ax, (_, title) in zip(axes, keys, strict=True):
        ax.set_xlabel("IQL step")
        ax.set_title(title)
    axes[-1].set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reading(rows: list[dict], groups: dict[str, str] | None = None) -> list[str]:
    """One sentence per learned group, written from the last-state sums: against src, BC and pi_random."""
    _, last = seed_table(rows, "last_improvement", groups)
    _, best = seed_table(rows, "best_improvement", groups)
    sentences = []

    def verdict(a: tuple[float, float], b: tuple[float, float]) -> str:
        if math.isnan(a[1]) or math.isnan(b[1]):
            return "one run each: no interval"
        if abs(a[0] - b[0]) <= a[1] + b[1]:
            return "intervals overlap"
        return "above, intervals apart" if a[0] > b[0] else "below, intervals apart"

    refs = {k: last[k]["Sum"] for k in last if k in ("iql_src", "bc", "random")}
    for group, cells in last.items():
        if not (group.startswith("iql_") or group == "wm_mpc"):
            continue
        s = cells["Sum"]
        parts = [
            f"**{group}**: last-state sum {fmt_interval(*s)}, best-state sum {fmt_interval(*best[group]['Sum'])}"
        ]
        for ref, value in refs.items():
            if ref == group:
                continue
            parts.append(f"vs {ref} {s[0] - value[0]:+.3f} ({verdict(s, value)})")
        moved = sum(1 for t, c in cells.items() if t != "Sum" and abs(c[0]) > 1e-3)
        parts.append(f"moves the IoU on {moved} of {len(cells) - 1} tasks")
        sentences.append("- " + "; ".join(parts) + ".")
    if "oracle" in last:
        gaps = [
            f"{group} {last[group]['Sum'][0] - last['oracle']['Sum'][0]:+.3f}"
            for group in last
            if group not in REFERENCES
        ]
        sentences.append(
            f"- The oracle's last-state sum {fmt_interval(*last['oracle']['Sum'])} is what the tasks allow within their "
            f"horizons at its budget; the gap of each policy to it: {', '.join(gaps)}."
        )
    return sentences


def decision_costs(rows: list[dict], groups: dict[str, str] | None = None) -> list[str]:
    """Markdown rows of the wall time per decision of each group: mean over all its decisions, and the largest
    attempt mean (``seconds_per_decision`` of attempts.csv)."""
    per_group: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for r in rows:
        if r.get("seconds_per_decision"):
            per_group[group_of(r["policy"], groups)].append(
                (int(r["decisions"]), float(r["seconds_per_decision"]))
            )
    lines = [
        "| policy | decisions | seconds per decision (mean) | largest attempt mean |",
        "|---|---|---|---|",
    ]
    for group, attempts in per_group.items():
        n = sum(d for d, _ in attempts)
        mean = sum(d * sec for d, sec in attempts) / max(n, 1)
        lines.append(f"| {group} | {n} | {mean:.4f} | {max(sec for _, sec in attempts):.4f} |")
    return lines


#: The evaluation's task sets as the report names them (``<out>/evaluate/<task set>/``).
TASK_SET_NAMES: dict[str, str] = {"practised": "practised tasks", "heldout": "held-out variants"}
_TASK_SET_NOTES: dict[str, str] = {
    "practised": "the 8 tasks at their exact start states, the kind the practice episodes of D_src shift",
    "heldout": "start states outside the practice range (docs/tasks.md); a task's column is the mean over its "
    "variants, so the sum compares with the practised one, and a policy without seeds gets its interval over its "
    "attempts on all the variants",
}


def task_set_rows(eval_dir: Path, task_set: str) -> list[dict]:
    """attempts.csv of one task set; held-out variants under their task's id (``dent@test_left`` -> ``dent``),
    so that a column is the mean over a task's variants."""
    from lerobot_dough.envs.task_variants import base_task

    path = eval_dir / task_set / "attempts.csv"
    if not path.is_file():
        return []
    rows = _read_attempts(path)
    return [{**r, "task": base_task(r["task"])} for r in rows] if task_set == "heldout" else rows


def transfer_table(rows: dict[str, list[dict]], groups: dict[str, str] | None = None) -> list[str]:
    """Markdown rows: each group's last-state sum on the practised tasks and the held-out variants, and their
    ratio held-out / practised."""
    sums = {
        k: {g: c["Sum"] for g, c in seed_table(v, "last_improvement", groups)[1].items()}
        for k, v in rows.items()
    }
    lines = [
        "| policy | practised: last-state sum | held-out: last-state sum | ratio held-out / practised |",
        "|---|---|---|---|",
    ]
    for group, practised in sums.get("practised", {}).items():
        heldout = sums.get("heldout", {}).get(group)
        if heldout is None:
            continue
        ratio = f"{heldout[0] / practised[0]:.2f}" if abs(practised[0]) > 1e-9 else "n/a"
        lines.append(f"| {group} | {fmt_interval(*practised)} | {fmt_interval(*heldout)} | {ratio} |")
    return lines


def write_report(
    out: Path,
    title: str,
    sizes: dict[str, tuple[int, int]],
    runs: dict[str, str],
    timings: dict[str, float],
    notes: list[str],
    groups: dict[str, str] | None = None,
    split: str = "dev",
) -> Path:
    """``<out>/report.md`` from the evaluation in ``<out>/evaluate/<task set>/`` (both task sets of ``split``)
    and the runs' training logs; ``groups``: run -> its row (see the module docstring)."""
    eval_dir = out / "evaluate"
    by_set = {k: task_set_rows(eval_dir, k) for k in TASK_SET_NAMES}
    by_set = {k: v for k, v in by_set.items() if v}
    rows = [r for v in by_set.values() for r in v]
    lines = [
        f"# {title}",
        "",
        "Every number below comes from the runs recorded in `stages/`.",
        "",
        *notes,
        "",
    ]
    lines += ["## Datasets (Table 5.1)", "", "| dataset | episodes | transitions (frames) |", "|---|---|---|"]
    lines += [f"| D_{v} | {e} | {f} |" for v, (e, f) in sizes.items()]
    ci_note = (
        "Mean over training seeds of each seed's mean over attempts, ± the 95 % t-interval over seeds; a policy "
        "without seeds (scripted) gets its interval over attempts. Best learned value per column in bold."
    )
    lines += ["", f"## Policy evaluation on the 8 tasks: the {split!r} split", ""]
    for number, metric, what in (
        ("6.3", "last_improvement", "IoU improvement of the last state"),
        ("6.4", "best_improvement", "best IoU improvement in the episode"),
    ):
        for task_set, set_rows in by_set.items():
            caption = (
                f"Table {number} ({split} split, {TASK_SET_NAMES[task_set]}: {_TASK_SET_NOTES[task_set]}): "
                f"{what}. {ci_note}"
            )
            lines.append(markdown_seed_table(set_rows, metric, caption, groups))
    if len(by_set) > 1:
        lines += [
            f"Held-out against practised ({split} split), last-state sums:",
            "",
            *transfer_table(by_set, groups),
            "",
        ]
    for task_set in by_set:
        lines += [
            f"![IoU improvement over time, {TASK_SET_NAMES[task_set]}](evaluate/{task_set}/"
            "fig_6_8_improvement_over_time.png)",
            "",
        ]
    lines += [
        "Per-attempt numbers: `evaluate/<task set>/attempts.csv` (the held-out variants one column each in "
        "`evaluate/heldout/table_6_3_last_state.md`); GIFs of the first seed of each row in "
        "`evaluate/<task set>/gifs/`.",
        "",
        "## What the numbers say",
        "",
    ]
    for task_set, set_rows in by_set.items():
        lines += [
            f"{TASK_SET_NAMES[task_set].capitalize()} ({split} split):",
            "",
            *reading(set_rows, groups),
            "",
        ]
    for task_set, set_rows in by_set.items():
        lines += paired_section(  # a held-out task's variants: one mean per attempt, as in its column
            mean_over_variants(set_rows),
            groups,
            heading=f"## Paired answers: {TASK_SET_NAMES[task_set]} ({split} split)",
        )
    critic_lines, curves = critic_summary(runs, groups)
    if curves:
        plot_curves(curves, out / "critic_curves.png")
        lines += [
            "## Critics and held-out action MAE",
            "",
            "Q, V and the critic loss over each whole run (one line per seed):",
            "",
            "![critic curves](critic_curves.png)",
            "",
            *critic_lines,
            "",
        ]
    lines += [
        "## Cost per decision",
        "",
        "Wall time of one `act` call in the evaluation (the evaluation's workers share the machine's cores).",
        "",
        *decision_costs(rows, groups),
        "",
    ]
    lines += ["## Stage timings", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {name} | {sec:.0f} |" for name, sec in timings.items()]
    lines.append(f"| sum (the IQL runs overlap in parallel workers) | {sum(timings.values()):.0f} |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
