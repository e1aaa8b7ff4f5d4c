"""Paired answers: the difference of two report rows on the same training seeds and the same start states, with
its paired 95 % t-interval; the report's "Paired answers" section and ``lerobot-dough compare``.

Every policy of one evaluation attempts the same tasks from the same start states (attempt a of task i starts
from seed + 1000 a + i), and the variants share their training seeds (``iql_src_s0`` and ``iql_model1_s0`` are
both seed index 0). For rows A and B, per seed index k,

    d_k = (sum over tasks of A's seed-k mean over attempts) - (the same for B's seed k),

and per task the same without the sum. The mean of the d_k is the difference of the two rows of Tables 6.3 / 6.4;
its interval (:func:`report.ci95` over the d_k, Student's t with n - 1 degrees of freedom) leaves out what a
seed or a start state does to both rows alike, which is why it can exclude 0 where the rows' own intervals
overlap.

How two rows are paired (said in every table):

- **by seed**: both rows are seeds ``<group>_s<k>`` (``random_s<k>`` too) and one of them has more than one;
  every seed index of each must have its partner in the other;
- **by attempt**: one run each (``scripted`` against ``oracle``, a one-seed preset): d per attempt, summed over
  the tasks, as the tables give a one-run row its interval over attempts;
- **one run against every seed**: a row of one run without seeds (``scripted``, ``oracle``) against a row of
  seeds; the interval is then the seeded row's alone.

Pairing is checked, not assumed: the two runs of a pair, and every run of both rows, must hold the same
(task, attempt)s, and where both have ``iou_s0`` the same start IoU; else :class:`PairingError` names the first
missing or differing one.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_dough.experiment.report import ci95, fmt_interval, group_of, seed_index
from lerobot_dough.utils.errors import DoughUserError

#: The two metrics (attempts.csv columns) and the state each measures (Tables 6.3 and 6.4).
METRICS: dict[str, str] = {"last_improvement": "last", "best_improvement": "best"}
#: Largest difference of two ``iou_s0`` that still counts as one start state (attempts.csv keeps 6 decimals; two
#: machines' simulators may differ in the last of them).
IOU_TOLERANCE = 1e-4

Key = tuple[str, int]  # (task, attempt)


class PairingError(DoughUserError):
    """Two rows (or two evaluations) that cannot be paired: a missing partner, attempt or differing start state."""


@dataclass(frozen=True)
class PairedDifference:
    """A - B of one metric: per pair (seed or attempt) and column (each task and ``"Sum"``)."""

    a: str
    b: str
    metric: str
    #: How the pairs were formed, as the tables say it.
    pairing: str
    #: One label per pair (``s0``, ``attempt 2``) and its two runs (A's, B's).
    labels: tuple[str, ...]
    runs: tuple[tuple[str, str], ...]
    tasks: tuple[str, ...]
    #: column -> d per pair, in the order of ``labels``.
    values: dict[str, tuple[float, ...]] = field(default_factory=dict)

    def interval(self, column: str = "Sum") -> tuple[float, float]:
        """(mean of d, half-width of its paired 95 % t-interval; nan for one pair)."""
        return ci95(list(self.values[column]))


def verdict(mean: float, half: float) -> str:
    """Where the paired interval lies: ``above 0`` / ``below 0`` when it excludes 0, else ``overlaps 0``."""
    if math.isnan(half):
        return "one pair: no interval"
    if mean - half > 0:
        return "above 0"
    if mean + half < 0:
        return "below 0"
    return "overlaps 0"


def read_attempts(path: Path) -> list[dict]:
    """The rows of an ``attempts.csv`` (``path`` the file or its evaluation folder)."""
    path = Path(path)
    if not path.exists():
        raise PairingError(f"{path}: not found (an evaluation folder, holding attempts.csv, or that file)")
    file = path / "attempts.csv" if path.is_dir() else path
    if not file.is_file():
        raise PairingError(f"{file}: no such file; is {path} an evaluation folder?")
    with file.open(newline="") as f:
        rows = list(csv.DictReader(f))
    needed = {"policy", "task", "attempt", *METRICS}
    if rows and (missing := needed - set(rows[0])):
        raise PairingError(f"{file}: no column(s) {sorted(missing)}; is it an evaluation's attempts.csv?")
    return rows


def mean_over_variants(rows: Sequence[dict]) -> list[dict]:
    """One row per (policy, task, attempt): the mean of the rows that share them (the held-out variants of a
    task, read under the task's id, are attempts of the same number on other start states), so that a task's
    paired difference is the mean over its variants, as its column in Tables 6.3 / 6.4."""
    merged: dict[tuple[str, str, str], list[dict]] = {}
    for row in rows:
        merged.setdefault((row["policy"], row["task"], row["attempt"]), []).append(row)
    numeric = ("iou_s0", "iou_last", *METRICS)
    return [
        group[0]
        if len(group) == 1
        else {
            **group[0],
            **{
                c: f"{np.mean([float(r[c]) for r in group]):.6f}"
                for c in numeric
                if all(r.get(c) not in (None, "") for r in group)
            },
        }
        for group in merged.values()
    ]


def by_task(rows: Sequence[dict]) -> list[dict]:
    """Rows of held-out variants (``dent@test_left``) under their task's id, averaged per attempt over the
    task's variants (:func:`mean_over_variants`); rows of the practised tasks as they are."""
    from lerobot_dough.envs.task_variants import base_task

    return mean_over_variants([{**r, "task": base_task(r["task"])} for r in rows])


def _key(row: dict) -> Key:
    if row.get("attempt") in (None, ""):
        raise PairingError(f"an attempt of {row['policy']} on {row['task']} has no attempt number")
    return row["task"], int(row["attempt"])


def _runs(rows: Sequence[dict], group: str, groups: dict[str, str] | None) -> dict[str, dict[Key, dict]]:
    """run -> (task, attempt) -> row, for the runs of ``group``."""
    out: dict[str, dict[Key, dict]] = {}
    for row in rows:
        if group_of(row["policy"], groups) != group:
            continue
        run = out.setdefault(row["policy"], {})
        key = _key(row)
        if key in run:
            raise PairingError(f"{row['policy']} has attempt {key[1]} of task {key[0]} twice")
        run[key] = row
    if not out:
        present = sorted({group_of(r["policy"], groups) for r in rows})
        raise PairingError(f"no runs of {group!r}; the rows present: {present}")
    return out


def _seeds(group: str, runs: dict[str, dict]) -> dict[int, str] | None:
    """seed index -> run when every run of ``group`` is named ``_s<k>`` (one run per index), else None."""
    seeds: dict[int, str] = {}
    for run in runs:
        k = seed_index(run)
        if k is None:
            return None
        if k in seeds:
            raise PairingError(f"{group}: {seeds[k]} and {run} are both seed index {k}")
        seeds[k] = run
    return seeds


def _pairs(
    a: str, a_runs: dict[str, dict], b: str, b_runs: dict[str, dict]
) -> tuple[str, list[str], list[tuple[str, str]], bool]:
    """(pairing sentence, pair labels, (A run, B run) pairs, by attempt?)."""
    if len(a_runs) == 1 and len(b_runs) == 1:
        ((ra, _),), ((rb, _),) = a_runs.items(), b_runs.items()
        runs = ra if ra == rb else f"{ra}, {rb}"
        return f"by attempt (one run each: {runs})", [], [(ra, rb)], True
    a_seeds, b_seeds = _seeds(a, a_runs), _seeds(b, b_runs)
    if a_seeds is not None and b_seeds is not None:
        for one, mine, other, theirs in ((a, a_seeds, b, b_seeds), (b, b_seeds, a, a_seeds)):
            if missing := [k for k in sorted(mine) if k not in theirs]:
                raise PairingError(
                    f"{mine[missing[0]]} has no partner in {other}: {other} has seed index(es) "
                    f"{sorted(theirs)}, {one} has {sorted(mine)}"
                )
        ks = sorted(a_seeds)
        return (
            f"by seed (k = {', '.join(map(str, ks))})",
            [f"s{k}" for k in ks],
            [(a_seeds[k], b_seeds[k]) for k in ks],
            False,
        )
    for single_is_b, s_runs, seeded, seeds in ((True, b_runs, a, a_seeds), (False, a_runs, b, b_seeds)):
        if len(s_runs) == 1 and seeds is not None:
            (run,) = s_runs
            ks = sorted(seeds)
            pairs = [(seeds[k], run) if single_is_b else (run, seeds[k]) for k in ks]
            return f"{run}: one run, against every seed of {seeded}", [f"s{k}" for k in ks], pairs, False
    raise PairingError(
        f"cannot pair {a} ({sorted(a_runs)}) with {b} ({sorted(b_runs)}): a row of several runs needs names "
        "<group>_s<k>, so that its seeds can be matched"
    )


def _check_same_attempts(runs: dict[str, dict[Key, dict]], tasks: list[str], iou_tol: float) -> None:
    """Every run holds the same (task, attempt)s, and runs that report ``iou_s0`` the same start states."""
    (first, ref), *rest = runs.items()
    order = sorted(set().union(*(r.keys() for r in runs.values())), key=lambda k: (tasks.index(k[0]), k[1]))
    for name, run in rest:
        for key in order:
            if (key in ref) != (key in run):
                has, lacks = (first, name) if key in ref else (name, first)
                raise PairingError(f"{lacks} has no attempt {key[1]} of task {key[0]} ({has} has it)")
            x, y = ref[key].get("iou_s0"), run[key].get("iou_s0")
            if x not in (None, "") and y not in (None, "") and abs(float(x) - float(y)) > iou_tol:
                raise PairingError(
                    f"start states differ at task {key[0]} attempt {key[1]}: iou_s0 {float(x):.6f} ({first}) "
                    f"vs {float(y):.6f} ({name})"
                )


def paired_difference(
    rows_a: Sequence[dict],
    a: str,
    rows_b: Sequence[dict],
    b: str,
    metric: str = "last_improvement",
    groups: dict[str, str] | None = None,
    iou_tol: float = IOU_TOLERANCE,
    sides: tuple[str, str] = ("A", "B"),
) -> PairedDifference:
    """Row ``a`` of ``rows_a`` minus row ``b`` of ``rows_b`` (attempts.csv rows; the same list for two rows of
    one evaluation), paired as the module docstring says; ``groups``: run -> row, else ``_s<k>`` names;
    ``sides``: what the errors call the two when their runs have the same names (two evaluations)."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {list(METRICS)}, got {metric!r}")
    a_runs, b_runs = _runs(rows_a, a, groups), _runs(rows_b, b, groups)
    pairing, labels, pairs, by_attempt = _pairs(a, a_runs, b, b_runs)
    tasks = list(dict.fromkeys(key[0] for run in (*a_runs.values(), *b_runs.values()) for key in run))
    same_names = not a_runs.keys().isdisjoint(b_runs)  # two evaluations of one row: name the side too
    involved = {
        f"{run} of {side}" if same_names else run: run_rows
        for side, side_runs in zip(sides, (a_runs, b_runs), strict=True)
        for run, run_rows in side_runs.items()
    }
    _check_same_attempts(involved, tasks, iou_tol)

    def value(run: dict[Key, dict], key: Key) -> float:
        return float(run[key][metric])

    values: dict[str, list[float]] = {t: [] for t in (*tasks, "Sum")}
    if by_attempt:
        ((ra, rb),) = pairs
        run_a, run_b = a_runs[ra], b_runs[rb]
        attempts = sorted({k[1] for k in run_a})
        if any((t, n) not in run_a for t in tasks for n in attempts):
            raise PairingError(f"{ra}: pairing by attempt needs the same attempts of every task")
        labels = [f"attempt {n}" for n in attempts]
        pairs = [(ra, rb)] * len(attempts)
        for n in attempts:
            per_task = [value(run_a, (t, n)) - value(run_b, (t, n)) for t in tasks]
            for t, d in zip(tasks, per_task, strict=True):
                values[t].append(d)
            values["Sum"].append(float(sum(per_task)))
    else:
        for ra, rb in pairs:
            run_a, run_b = a_runs[ra], b_runs[rb]
            per_task = [
                float(np.mean([value(run_a, k) for k in run_a if k[0] == t]))
                - float(np.mean([value(run_b, k) for k in run_b if k[0] == t]))
                for t in tasks
            ]
            for t, d in zip(tasks, per_task, strict=True):
                values[t].append(d)
            values["Sum"].append(float(sum(per_task)))
    return PairedDifference(
        a,
        b,
        metric,
        pairing,
        tuple(labels),
        tuple(pairs),
        tuple(tasks),
        {k: tuple(v) for k, v in values.items()},
    )


def _cell(diff: PairedDifference, column: str) -> str:
    """``+m.mmm ± h.hhh``, bold when the paired interval excludes 0."""
    mean, half = diff.interval(column)
    text = fmt_interval(mean, half)
    return f"**{text}**" if verdict(mean, half) in ("above 0", "below 0") else text


def summary_table(
    comparisons: Sequence[tuple[str, dict[str, PairedDifference] | str]], label: str
) -> list[str]:
    """One row per comparison: its pairing, the number of pairs, and per metric the mean of d ± its paired
    interval and the verdict; ``comparisons``: (name, metric -> difference, or why it could not be paired)."""
    lines = [
        f"| {label} | paired | pairs | {' | '.join(f'{m}-state sum | verdict' for m in METRICS.values())} |",
        "|" + "---|" * (3 + 2 * len(METRICS)),
    ]
    for name, diffs in comparisons:
        if isinstance(diffs, str):
            lines.append(f"| {name} | not paired: {diffs} |" + " |" * (1 + 2 * len(METRICS)))
            continue
        any_diff = next(iter(diffs.values()))
        cells = []
        for metric in METRICS:
            mean, half = diffs[metric].interval()
            cells += [fmt_interval(mean, half), verdict(mean, half)]
        lines.append(f"| {name} | {any_diff.pairing} | {len(any_diff.labels)} | {' | '.join(cells)} |")
    return lines


def task_table(
    comparisons: Sequence[tuple[str, dict[str, PairedDifference] | str]], metric: str, label: str
) -> list[str]:
    """Per task (and the sum): the mean of d ± its paired interval, bold where it excludes 0."""
    paired = [(n, d[metric]) for n, d in comparisons if not isinstance(d, str)]
    if not paired:
        return []
    tasks = list(dict.fromkeys(t for _, d in paired for t in d.tasks))
    lines = [f"| {label} | {' | '.join(tasks)} | Sum |", "|" + "---|" * (len(tasks) + 2)]
    for name, diff in paired:
        cells = [_cell(diff, t) if t in diff.values else "" for t in (*tasks, "Sum")]
        lines.append(f"| {name} | {' | '.join(cells)} |")
    return lines


def seed_rows(comparisons: Sequence[tuple[str, dict[str, PairedDifference] | str]], label: str) -> list[str]:
    """Each pair's d of the two sums (which runs were set against each other)."""
    header = " | ".join(f"d, {m}-state sum" for m in METRICS.values())
    lines = [f"| {label} | pair | runs | {header} |", "|---|---|---|---|---|"]
    for name, diffs in comparisons:
        if isinstance(diffs, str):
            continue
        first = next(iter(diffs.values()))
        for i, (pair, (ra, rb)) in enumerate(zip(first.labels, first.runs, strict=True)):
            ds = " | ".join(f"{diffs[m].values['Sum'][i]:+.3f}" for m in METRICS)
            lines.append(f"| {name} | {pair} | {ra if ra == rb else f'{ra} - {rb}'} | {ds} |")
    return lines


def _both_metrics(
    rows_a: Sequence[dict],
    a: str,
    rows_b: Sequence[dict],
    b: str,
    groups: dict[str, str] | None,
    iou_tol: float,
) -> dict[str, PairedDifference]:
    return {m: paired_difference(rows_a, a, rows_b, b, m, groups, iou_tol) for m in METRICS}


def report_comparisons(rows: Sequence[dict], groups: dict[str, str] | None = None) -> list[tuple[str, str]]:
    """The report's (A, B) pairs: each variant against src (``iql_<v>`` - ``iql_src``), then each IQL row
    against BC (``iql_<v>`` - ``bc``), an IQL row against a BC row on its own data (``iql_game`` -
    ``bc_game``, a round's ``iql_<v>_r<r>`` - ``bc_r<r>``), and a round's policy against its more-data control
    (``iql_<v>_r<r>`` - ``iql_<v>_ctrl<r>``: corrections or just more data); the rows the evaluation lacks are
    left out."""
    present = list(dict.fromkeys(group_of(r["policy"], groups) for r in rows))
    iql = [g for g in present if g.startswith("iql_")]
    pairs = [(g, "iql_src") for g in iql if g != "iql_src"] if "iql_src" in present else []
    pairs += [(g, "bc") for g in iql] if "bc" in present else []
    pairs += [(g, f"bc_{g[4:]}") for g in iql if f"bc_{g[4:]}" in present]
    for g in iql:
        if match := _ROUND_GROUP.fullmatch(g):
            variant, r = match.groups()
            pairs += [(g, b) for b in (f"bc_r{r}", f"iql_{variant}_ctrl{r}") if b in present]
    return pairs


#: A correction round's IQL row (experiment.round_stage): ``iql_<variant>_r<round>``.
_ROUND_GROUP = re.compile(r"iql_(.+)_r(\d+)")


def paired_section(
    rows: list[dict], groups: dict[str, str] | None = None, heading: str = "## Paired answers"
) -> list[str]:
    """The report's "Paired answers" (markdown lines) from the attempts.csv rows of one task set; empty when
    the evaluation has no pair to compare. A pair that cannot be paired gets its reason in its row."""
    comparisons: list[tuple[str, dict[str, PairedDifference] | str]] = []
    for a, b in report_comparisons(rows, groups):
        try:
            comparisons.append((f"{a} - {b}", _both_metrics(rows, a, rows, b, groups, IOU_TOLERANCE)))
        except PairingError as err:
            comparisons.append((f"{a} - {b}", str(err)))
    if not comparisons:
        return []
    lines = [
        heading,
        "",
        "Each variant against src, each IQL row against BC and each correction round against its more-data "
        "control, on the same training seeds and start states: per "
        "seed index k, d_k = (the sum over tasks of A's per-task mean over attempts) - (the same for B); the "
        "mean of d_k (the difference of the two rows above) ± its paired 95 % t-interval over the n pairs. "
        "Verdict: above / below 0 where the interval excludes 0, else overlaps 0. Two rows whose own intervals "
        "overlap can differ here, because what a seed or a start state does to both is taken out.",
        "",
        *summary_table(comparisons, "A - B"),
        "",
    ]
    for metric, name in METRICS.items():
        lines += [
            f"Per task, A - B of the {name} state (bold: the paired interval excludes 0):",
            "",
            *task_table(comparisons, metric, "A - B"),
            "",
        ]
    return lines


@dataclass
class CompareConfig:
    """Paired differences b - a of two evaluations on the same start states, e.g. two experiments' evaluate/
    folders before and after a change: for each row present in both, the runs of the same name are paired (seed
    k with seed k; a run without seeds by attempt). Refused when the start states differ."""

    #: Evaluation folder (or its attempts.csv) of the baseline, e.g. OUT1/evaluate; a folder of task-set folders
    #: (practised/, heldout/), each with its attempts.csv, is compared set by set.
    a: str | None = None
    #: Evaluation folder (or its attempts.csv) of the change; every difference is b - a.
    b: str | None = None
    #: Rows to compare, e.g. [iql_src,bc]; none named: every row present in both.
    groups: list[str] = field(default_factory=list)
    #: Also write the tables to this markdown file.
    output: str | None = None
    #: Largest difference of the start IoU (iou_s0) of one task and attempt that still counts as the same start.
    iou_tolerance: float = IOU_TOLERANCE

    def __post_init__(self) -> None:
        if not self.a or not self.b:
            raise ValueError(
                "--a and --b are both required: the two evaluation folders (each with attempts.csv)"
            )
        if not self.iou_tolerance >= 0:
            raise ValueError(f"--iou_tolerance must be >= 0, got {self.iou_tolerance}")


def check_same_start_states(rows_a: Sequence[dict], rows_b: Sequence[dict], iou_tol: float) -> int:
    """The number of (task, attempt)s, after checking that both evaluations hold the same ones with the same
    ``iou_s0``; else :class:`PairingError` names the first that differs."""
    starts: list[dict[Key, float]] = []
    for rows in (rows_a, rows_b):
        seen: dict[Key, float] = {}
        for r in rows:
            seen.setdefault(_key(r), float(r["iou_s0"]) if r.get("iou_s0") not in (None, "") else math.nan)
        starts.append(seen)
    a_start, b_start = starts
    for key in a_start:
        if key not in b_start:
            raise PairingError(
                f"b has no attempt {key[1]} of task {key[0]}, a has: other tasks or --n_attempts?"
            )
    for key in b_start:
        if key not in a_start:
            raise PairingError(
                f"a has no attempt {key[1]} of task {key[0]}, b has: other tasks or --n_attempts?"
            )
    for key, x in a_start.items():
        y = b_start[key]
        if abs(x - y) > iou_tol:  # nan (a column left empty) compares False: nothing to check
            raise PairingError(
                f"the start states differ at task {key[0]} attempt {key[1]}: iou_s0 {x:.6f} in a, {y:.6f} in b "
                f"(more than {iou_tol:g} apart; another evaluation seed or task set?)"
            )
    return len(a_start)


def attempt_files(path: Path) -> dict[str, Path]:
    """Task set -> its attempts.csv: ``path`` itself, the folder's attempts.csv (task set ""), or else one per
    sub-folder holding one (an experiment's ``evaluate/practised/`` and ``evaluate/heldout/``)."""
    path = Path(path)
    if not path.exists():
        raise PairingError(f"{path}: not found (an evaluation folder, holding attempts.csv, or that file)")
    if path.is_file():
        return {"": path}
    if (path / "attempts.csv").is_file():
        return {"": path / "attempts.csv"}
    sets = {d.name: d / "attempts.csv" for d in sorted(path.iterdir()) if (d / "attempts.csv").is_file()}
    if not sets:
        raise PairingError(
            f"{path}/attempts.csv: no such file, nor in its sub-folders; is it an evaluation folder?"
        )
    return sets


def _compare_set(rows_a: list[dict], rows_b: list[dict], cfg: CompareConfig, heading: str) -> list[str]:
    """The tables of one task set (``heading`` above them unless empty)."""
    n_starts = check_same_start_states(rows_a, rows_b, cfg.iou_tolerance)
    # held-out variants under their task's id, one mean per attempt (the report's columns); after the start-state
    # check, which compares every variant's own start
    rows_a, rows_b = by_task(rows_a), by_task(rows_b)
    in_a = list(dict.fromkeys(group_of(r["policy"]) for r in rows_a))
    in_b = list(dict.fromkeys(group_of(r["policy"]) for r in rows_b))
    both = [g for g in in_a if g in in_b]
    if cfg.groups:
        for g in cfg.groups:
            for side, present in (("a", in_a), ("b", in_b)):
                if g not in present:
                    raise PairingError(f"--groups: {g!r} is not in {side} (its rows: {present})")
        both = list(cfg.groups)
    if not both:
        raise PairingError(f"no row is in both evaluations (a: {in_a}; b: {in_b})")
    comparisons: list[tuple[str, dict[str, PairedDifference] | str]] = [
        (
            g,
            {
                m: paired_difference(rows_b, g, rows_a, g, m, None, cfg.iou_tolerance, ("b", "a"))
                for m in METRICS
            },
        )
        for g in both
    ]
    only = {s: [g for g in gs if g not in both] for s, gs in (("a", in_a), ("b", in_b))}
    not_compared = "; ".join(f"only in {s}: {', '.join(gs)}" for s, gs in only.items() if gs)
    lines = [*([heading, ""] if heading else [])]
    lines += [
        f"- start states: the same {n_starts} (task, attempt)s, iou_s0 within {cfg.iou_tolerance:g}.",
        *([f"- not compared ({not_compared})."] if not_compared and not cfg.groups else []),
        "",
        *summary_table(comparisons, "row"),
        "",
        "Each pair's d:",
        "",
        *seed_rows(comparisons, "row"),
        "",
    ]
    for metric, name in METRICS.items():
        lines += [
            f"Per task, b - a of the {name} state (bold: the paired interval excludes 0):",
            "",
            *task_table(comparisons, metric, "row"),
            "",
        ]
    return lines


def compare(cfg: CompareConfig) -> str:
    """The markdown of ``lerobot-dough compare`` (printed, and written to ``cfg.output`` when given): one set of
    tables per task set (see :func:`attempt_files`)."""
    assert cfg.a is not None and cfg.b is not None  # __post_init__
    files_a, files_b = attempt_files(Path(cfg.a)), attempt_files(Path(cfg.b))
    for one, mine, other, theirs in (("a", files_a, "b", files_b), ("b", files_b, "a", files_a)):
        if missing := [name or "attempts.csv" for name in mine if name not in theirs]:
            raise PairingError(
                f"{one} has the task set(s) {missing} that {other} has not ({other}: {[n or 'attempts.csv' for n in theirs]})"
            )
    lines = [
        "# Paired differences b - a",
        "",
        f"- a: `{cfg.a}`",
        f"- b: `{cfg.b}`",
        "",
        "Per row, the runs of the same name are paired (seed k of a with seed k of b; a run without seeds by "
        "attempt): d = (the sum over tasks of b's per-task mean over attempts) - (the same for a); the mean of d "
        "± its paired 95 % t-interval over the pairs, and where that interval lies.",
        "",
    ]
    for name, file in files_a.items():
        try:
            lines += _compare_set(
                read_attempts(file), read_attempts(files_b[name]), cfg, f"## Task set {name}" if name else ""
            )
        except PairingError as err:
            if not name:
                raise
            raise PairingError(f"task set {name}: {err}") from None
    text = "\n".join(lines)
    print(text)
    if cfg.output:
        out = Path(cfg.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return text
