"""The experiment's ``report.md``: Tables 5.1, 6.3 and 6.4 with mean and 95 % confidence intervals over training
seeds, the critics' curves per variant, the held-out action MAE and a reading of the numbers.

Policies named ``<group>_s<k>`` are seeds of one group (``iql_crop3_s0`` .. ``iql_crop3_s2``): a group's number
for a task is the mean over its seeds of each seed's mean over attempts, and its interval is Student's t over the
seeds. A group with one member (``scripted``) gets its interval over attempts instead, and the table says so.
"""

from __future__ import annotations

import csv
import math
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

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


def group_of(policy: str) -> str:
    m = _SEED.match(policy)
    return m.group("group") if m else policy


def _fmt(mean: float, half: float) -> str:
    return f"{mean:+.3f}" if math.isnan(half) else f"{mean:+.3f} ± {half:.3f}"


def _read_attempts(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def seed_table(rows: list[dict], metric: str) -> tuple[list[str], dict[str, dict[str, tuple[float, float]]]]:
    """tasks, and group -> task (and "Sum") -> (mean, 95 % half-width) of ``metric``."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    per_run: dict[str, dict[str, dict[str, list[float]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for r in rows:
        per_run[group_of(r["policy"])][r["policy"]][r["task"]].append(float(r[metric]))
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
            n = min((len(only[t]) for t in tasks if t in only), default=0)
            cells["Sum"] = ci95([sum(only[t][a] for t in tasks if t in only) for a in range(n)])
        out[group] = cells
    return tasks, out


def markdown_seed_table(rows: list[dict], metric: str, caption: str) -> str:
    tasks, table = seed_table(rows, metric)
    header = ["Policy", *tasks, "Sum"]
    lines = [caption, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    learned = [g for g in table if g not in REFERENCES]
    best = {c: max(table[g][c][0] for g in learned) for c in [*tasks, "Sum"]} if learned else {}
    for group, cells in table.items():
        row = [group]
        for c in [*tasks, "Sum"]:
            text = _fmt(*cells[c])
            row.append(f"**{text}**" if group in learned and np.isclose(cells[c][0], best[c]) else text)
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _read_csv(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def critic_summary(runs: dict[str, str]) -> tuple[list[str], dict[str, dict[str, list[dict]]]]:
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
        curves[group_of(name)][name] = metrics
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


def reading(rows: list[dict]) -> list[str]:
    """One sentence per learned group, written from the last-state sums: against src, BC and pi_random."""
    _, last = seed_table(rows, "last_improvement")
    _, best = seed_table(rows, "best_improvement")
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
        parts = [f"**{group}**: last-state sum {_fmt(*s)}, best-state sum {_fmt(*best[group]['Sum'])}"]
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
            f"- The oracle's last-state sum {_fmt(*last['oracle']['Sum'])} is what the tasks allow within their "
            f"horizons at its budget; the gap of each policy to it: {', '.join(gaps)}."
        )
    return sentences


def decision_costs(rows: list[dict]) -> list[str]:
    """Markdown rows of the wall time per decision of each group: mean over all its decisions, and the largest
    attempt mean (``seconds_per_decision`` of attempts.csv)."""
    per_group: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for r in rows:
        if r.get("seconds_per_decision"):
            per_group[group_of(r["policy"])].append((int(r["decisions"]), float(r["seconds_per_decision"])))
    lines = [
        "| policy | decisions | seconds per decision (mean) | largest attempt mean |",
        "|---|---|---|---|",
    ]
    for group, attempts in per_group.items():
        n = sum(d for d, _ in attempts)
        mean = sum(d * sec for d, sec in attempts) / max(n, 1)
        lines.append(f"| {group} | {n} | {mean:.4f} | {max(sec for _, sec in attempts):.4f} |")
    return lines


def write_report(
    out: Path,
    title: str,
    sizes: dict[str, tuple[int, int]],
    runs: dict[str, str],
    timings: dict[str, float],
    notes: list[str],
) -> Path:
    """``<out>/report.md`` from the evaluation in ``<out>/evaluate`` and the runs' training logs."""
    eval_dir = out / "evaluate"
    rows = _read_attempts(eval_dir / "attempts.csv")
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
    lines += [
        "",
        "## Policy evaluation on the 8 tasks",
        "",
        markdown_seed_table(
            rows, "last_improvement", f"Table 6.3: IoU improvement of the last state. {ci_note}"
        ),
        markdown_seed_table(
            rows, "best_improvement", f"Table 6.4: best IoU improvement in the episode. {ci_note}"
        ),
        "![IoU improvement over time](evaluate/fig_6_8_improvement_over_time.png)",
        "",
        "Per-attempt numbers: `evaluate/attempts.csv`; one GIF per attempt in `evaluate/gifs/`.",
        "",
        "## What the numbers say",
        "",
        *reading(rows),
        "",
    ]
    critic_lines, curves = critic_summary(runs)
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
        *decision_costs(rows),
        "",
    ]
    lines += ["## Stage timings", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {name} | {sec:.0f} |" for name, sec in timings.items()]
    lines.append(f"| sum (the IQL runs overlap in parallel workers) | {sum(timings.values()):.0f} |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
