"""Paired differences on hand-made attempts: the numbers by hand, the pairings, the refusals, the report's section
and ``lerobot-dough compare`` as a user types it (the console script, in a subprocess)."""

from __future__ import annotations

import csv
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_dough.experiment.paired import (
    CompareConfig,
    PairingError,
    check_same_start_states,
    compare,
    paired_difference,
    paired_section,
    report_comparisons,
    verdict,
)
from lerobot_dough.experiment.report import seed_table
from lerobot_dough.experiment.summary import write_report

DOUGH = str(Path(sys.executable).parent / "lerobot-dough")
DOCS = Path(__file__).parents[2] / "docs" / "experiment.md"
#: Student's t quantile (two-sided 95 %) for 2 degrees of freedom: three pairs.
T2 = 4.303
#: Start IoU of each (task, attempt): the same for every policy of one evaluation.
S0 = {("dent", 0): 0.5, ("dent", 1): 0.51, ("cut", 0): 0.4, ("cut", 1): 0.41}
FIELDS = ["policy", "task", "attempt", "iou_s0", "iou_last", "last_improvement", "best_improvement"]


def _row(policy: str, task: str, attempt: int, last: float, best: float | None = None) -> dict:
    s0 = S0.get((task, attempt), 0.3)
    return {
        "policy": policy,
        "task": task,
        "attempt": str(attempt),
        "iou_s0": f"{s0:.6f}",
        "iou_last": f"{s0 + last:.6f}",
        "last_improvement": f"{last:.6f}",
        "best_improvement": f"{last if best is None else best:.6f}",
    }


def _three_seeds() -> list[dict]:
    """bc_s<k>: dent attempts (0.1k, 0.1k + 0.2), cut (0, 0); iql_model1_s<k>: dent 0.1 higher on both attempts,
    cut (0.1, 0.1), (0.1, 0.2), (0.2, 0.2); its best-state values are its last-state ones + 0.1."""
    rows = []
    cut_a = [(0.1, 0.1), (0.1, 0.2), (0.2, 0.2)]
    for k in range(3):
        for attempt, dent in enumerate((0.1 * k, 0.1 * k + 0.2)):
            rows.append(_row(f"bc_s{k}", "dent", attempt, dent))
            rows.append(_row(f"iql_model1_s{k}", "dent", attempt, dent + 0.1, dent + 0.2))
        for attempt in range(2):
            rows.append(_row(f"bc_s{k}", "cut", attempt, 0.0))
            rows.append(_row(f"iql_model1_s{k}", "cut", attempt, cut_a[k][attempt], cut_a[k][attempt] + 0.1))
    return rows


def test_three_seeds_whose_own_intervals_overlap_are_told_apart_by_the_paired_interval() -> None:
    rows = _three_seeds()
    # Unpaired (Tables 6.3's cells): bc's sums 0.1, 0.2, 0.3 -> 0.2 ± 4.303 * 0.1 / sqrt 3 = 0.248;
    # iql_model1's 0.3, 0.45, 0.6 -> 0.45 ± 4.303 * 0.15 / sqrt 3 = 0.373: [-0.048, 0.448] and [0.077, 0.823].
    _, table = seed_table(rows, "last_improvement")
    (bc, bc_half), (iql, iql_half) = table["bc"]["Sum"], table["iql_model1"]["Sum"]
    assert bc == pytest.approx(0.2) and bc_half == pytest.approx(T2 * 0.1 / math.sqrt(3))
    assert iql == pytest.approx(0.45) and iql_half == pytest.approx(T2 * 0.15 / math.sqrt(3))
    assert iql - iql_half < bc + bc_half  # the intervals overlap
    # Paired: d_k = 0.2, 0.25, 0.3 -> 0.25 ± 4.303 * 0.05 / sqrt 3 = 0.124, which excludes 0.
    diff = paired_difference(rows, "iql_model1", rows, "bc")
    assert diff.pairing == "by seed (k = 0, 1, 2)" and diff.labels == ("s0", "s1", "s2")
    assert diff.runs == (("iql_model1_s0", "bc_s0"), ("iql_model1_s1", "bc_s1"), ("iql_model1_s2", "bc_s2"))
    assert diff.values["Sum"] == pytest.approx((0.2, 0.25, 0.3))
    mean, half = diff.interval()
    assert mean == pytest.approx(0.25) and half == pytest.approx(0.124217, abs=1e-6)
    assert verdict(mean, half) == "above 0"
    assert mean == pytest.approx(iql - bc)  # the mean is the difference of the table's rows
    # Per task: dent 0.1 on every seed (no spread: above 0), cut 0.1, 0.15, 0.2.
    assert diff.interval("dent") == pytest.approx((0.1, 0.0), abs=1e-12)
    assert diff.interval("cut") == pytest.approx((0.15, T2 * 0.05 / math.sqrt(3)))
    # Best state: 0.1 more on each attempt of each task, so 0.2 more on each sum.
    best = paired_difference(rows, "iql_model1", rows, "bc", "best_improvement")
    assert best.values["Sum"] == pytest.approx((0.4, 0.45, 0.5))
    # B - A is the mirror image.
    assert paired_difference(rows, "bc", rows, "iql_model1").interval() == pytest.approx((-mean, half))


def test_verdicts() -> None:
    assert verdict(0.25, 0.124) == "above 0"
    assert verdict(-0.25, 0.124) == "below 0"
    assert verdict(0.1, 0.124) == "overlaps 0"
    assert verdict(0.1, math.nan) == "one pair: no interval"


def test_one_run_each_pairs_by_attempt() -> None:
    # oracle - scripted per attempt, summed over dent and cut: (0.1 + 0.1), (0 + 0), (-0.1 - 0.1).
    rows = []
    for attempt, (dent, cut) in enumerate([(0.1, 0.0), (0.2, 0.1), (0.3, 0.2)]):
        rows += [_row("scripted", "dent", attempt, dent), _row("scripted", "cut", attempt, cut)]
        rows += [_row("oracle", "dent", attempt, 0.2), _row("oracle", "cut", attempt, 0.1)]
    diff = paired_difference(rows, "oracle", rows, "scripted")
    assert diff.pairing == "by attempt (one run each: oracle, scripted)"
    assert diff.labels == ("attempt 0", "attempt 1", "attempt 2")
    assert diff.values["Sum"] == pytest.approx((0.2, 0.0, -0.2))
    assert diff.interval() == pytest.approx((0.0, T2 * 0.2 / math.sqrt(3)))
    assert diff.values["dent"] == pytest.approx((0.1, 0.0, -0.1))


def test_one_run_against_every_seed_and_pi_random_by_seed_index() -> None:
    rows = _three_seeds()
    # scripted: dent (0.1, 0.3), cut (0, 0.2): its sum 0.3 against iql_model1's 0.3, 0.45, 0.6.
    for attempt, (dent, cut) in enumerate([(0.1, 0.0), (0.3, 0.2)]):
        rows += [_row("scripted", "dent", attempt, dent), _row("scripted", "cut", attempt, cut)]
    diff = paired_difference(rows, "iql_model1", rows, "scripted")
    assert diff.pairing == "scripted: one run, against every seed of iql_model1"
    assert diff.runs == tuple((f"iql_model1_s{k}", "scripted") for k in range(3))
    assert diff.values["Sum"] == pytest.approx((0.0, 0.15, 0.3))
    assert paired_difference(rows, "scripted", rows, "iql_model1").values["Sum"] == pytest.approx(
        (0, -0.15, -0.3)
    )
    # random_s<k> is seed index k: paired with iql_model1_s<k>.
    rows += [
        {**r, "policy": r["policy"].replace("bc_", "random_")} for r in rows if r["policy"].startswith("bc_")
    ]
    groups = {f"{g}_s{k}": g for g in ("iql_model1", "bc") for k in range(3)} | {
        f"random_s{k}": "random" for k in range(3)
    }
    diff = paired_difference(rows, "iql_model1", rows, "random", groups=groups)
    assert diff.runs[2] == ("iql_model1_s2", "random_s2") and diff.values["Sum"] == pytest.approx(
        (0.2, 0.25, 0.3)
    )


def test_a_missing_partner_attempt_or_start_state_is_named() -> None:
    rows = _three_seeds()
    without_seed = [r for r in rows if r["policy"] != "bc_s2"]
    with pytest.raises(
        PairingError, match=r"iql_model1_s2 has no partner in bc: bc has seed index\(es\) \[0, 1\]"
    ):
        paired_difference(without_seed, "iql_model1", without_seed, "bc")
    without_iql = [r for r in rows if r["policy"] != "iql_model1_s2"]
    with pytest.raises(PairingError, match=r"bc_s2 has no partner in iql_model1"):
        paired_difference(without_iql, "iql_model1", without_iql, "bc")
    without_attempt = [r for r in rows if (r["policy"], r["task"], r["attempt"]) != ("bc_s1", "cut", "1")]
    with pytest.raises(PairingError, match=r"bc_s1 has no attempt 1 of task cut \(iql_model1_s0 has it\)"):
        paired_difference(without_attempt, "iql_model1", without_attempt, "bc")
    moved = [
        {**r, "iou_s0": "0.600000"} if (r["policy"], r["task"], r["attempt"]) == ("bc_s1", "dent", "0") else r
        for r in rows
    ]
    with pytest.raises(
        PairingError,
        match=r"start states differ at task dent attempt 0: iou_s0 0.500000 \(iql_model1_s0\) vs 0.600000 \(bc_s1\)",
    ):
        paired_difference(moved, "iql_model1", moved, "bc")
    with pytest.raises(PairingError, match=r"no runs of 'iql_src'; the rows present: \['bc', 'iql_model1'\]"):
        paired_difference(rows, "iql_src", rows, "bc")
    with pytest.raises(PairingError, match="bc_s0 has attempt 0 of task dent twice"):
        paired_difference([*rows, rows[0]], "iql_model1", [*rows, rows[0]], "bc")
    # Several runs of a row without seed names cannot be matched.
    renamed = [{**r, "policy": r["policy"].replace("iql_model1_s", "run")} for r in rows]
    groups = {"run0": "x", "run1": "x", "run2": "x", **{f"bc_s{k}": "bc" for k in range(3)}}
    with pytest.raises(PairingError, match=r"cannot pair x \(\['run0', 'run1', 'run2'\]\) with bc"):
        paired_difference(renamed, "x", renamed, "bc", groups=groups)


def test_two_evaluations_with_other_attempts_are_refused() -> None:
    rows = _three_seeds()
    assert check_same_start_states(rows, rows, 1e-4) == 4
    fewer = [r for r in rows if r["attempt"] == "0"]
    with pytest.raises(PairingError, match="b has no attempt 1 of task dent, a has"):
        check_same_start_states(rows, fewer, 1e-4)


def _write(path: Path, rows: list[dict]) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    with (path / "attempts.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_the_report_has_the_paired_section(tmp_path: Path) -> None:
    rows = _three_seeds()
    rows += [
        {**r, "policy": r["policy"].replace("iql_model1", "iql_src")} for r in rows if "iql" in r["policy"]
    ]
    # A variant with two seeds: against bc (three) it has no partner for seed 2, which its row says.
    rows += [
        {**r, "policy": r["policy"].replace("bc", "iql_crop1")}
        for r in rows
        if r["policy"] in ("bc_s0", "bc_s1")
    ]
    _write(tmp_path / "evaluate" / "practised", rows)
    groups = {r["policy"]: r["policy"].rsplit("_s", 1)[0] for r in rows}
    write_report(tmp_path, "t", sizes={}, runs={}, timings={}, notes=[], groups=groups)
    report = (tmp_path / "report.md").read_text()
    section = report.split("## Paired answers")[1].split("\n## ")[0]
    lines = section.splitlines()
    row = next(line for line in lines if line.startswith("| iql_model1 - bc |"))
    assert (
        row
        == "| iql_model1 - bc | by seed (k = 0, 1, 2) | 3 | +0.250 ± 0.124 | above 0 | +0.450 ± 0.124 | above 0 |"
    )
    same = next(line for line in lines if line.startswith("| iql_model1 - iql_src |"))
    assert "| +0.000 ± 0.000 | overlaps 0 |" in same
    crop = next(line for line in lines if line.startswith("| iql_crop1 - bc |"))
    assert "not paired: bc_s2 has no partner in iql_crop1" in crop
    # The per-task tables: dent, cut, Sum, bold where the paired interval excludes 0.
    per_task = [line for line in lines if line.startswith("| iql_model1 - bc |")][1:]
    assert per_task[0] == "| iql_model1 - bc | **+0.100 ± 0.000** | **+0.150 ± 0.124** | **+0.250 ± 0.124** |"
    assert per_task[1] == "| iql_model1 - bc | **+0.200 ± 0.000** | **+0.250 ± 0.124** | **+0.450 ± 0.124** |"
    assert report_comparisons(rows, groups) == [
        ("iql_model1", "iql_src"),
        ("iql_crop1", "iql_src"),
        ("iql_model1", "bc"),
        ("iql_src", "bc"),
        ("iql_crop1", "bc"),
    ]
    # An IQL row with a BC row of its own data (the game-only D_src) is set against it too.
    game = [
        {**r, "policy": r["policy"].replace("iql_src", "iql_game")} for r in rows if "iql_src" in r["policy"]
    ]
    game += [
        {**r, "policy": r["policy"].replace("bc", "bc_game")} for r in rows if r["policy"].startswith("bc_")
    ]
    assert ("iql_game", "bc_game") in report_comparisons(rows + game)
    # A correction round's policy against its round's BC and its more-data control (the same seeds).
    rounds = [
        {**r, "policy": r["policy"].replace("iql_src", name)}
        for name in ("iql_src_r2", "iql_src_ctrl2")
        for r in rows
        if "iql_src" in r["policy"]
    ]
    rounds += [
        {**r, "policy": r["policy"].replace("bc", "bc_r2")} for r in rows if r["policy"].startswith("bc_")
    ]
    found = report_comparisons(rows + rounds)
    assert ("iql_src_r2", "bc_r2") in found and ("iql_src_r2", "iql_src_ctrl2") in found
    assert ("iql_src_ctrl2", "bc_r2") not in found and ("iql_src_ctrl2", "iql_src_ctrl2") not in found
    # A task set without pairs gets no section.
    assert paired_section([r for r in rows if r["policy"].startswith("bc")], groups) == []


def test_held_out_variants_pair_as_the_mean_over_a_tasks_variants(tmp_path: Path) -> None:
    # Each dent attempt on two held-out variants of dent (the same attempt number on two start states);
    # iql_model1 gains 0.1 more on the second variant: its dent difference per seed is 0.05 above the practised one.
    rows = _three_seeds()
    held = []
    for r in (r for r in rows if r["task"] == "dent"):
        extra = 0.1 if r["policy"].startswith("iql") else 0.0
        held.append({**r, "task": "dent@test_left"})
        held.append(
            {
                **r,
                "task": "dent@test_right",
                "last_improvement": f"{float(r['last_improvement']) + extra:.6f}",
                "best_improvement": f"{float(r['best_improvement']) + extra:.6f}",
            }
        )
    held += [{**r, "task": "cut@test_left"} for r in rows if r["task"] == "cut"]
    _write(tmp_path / "evaluate" / "practised", rows)
    _write(tmp_path / "evaluate" / "heldout", held)
    groups = {r["policy"]: r["policy"].rsplit("_s", 1)[0] for r in rows}
    write_report(tmp_path, "t", sizes={}, runs={}, timings={}, notes=[], groups=groups)
    report = (tmp_path / "report.md").read_text()
    section = report.split("## Paired answers: held-out variants")[1].split("\n## ")[0]
    lines = section.splitlines()
    assert (
        next(line for line in lines if line.startswith("| iql_model1 - bc |"))
        == "| iql_model1 - bc | by seed (k = 0, 1, 2) | 3 | +0.300 ± 0.124 | above 0 | +0.500 ± 0.124 | above 0 |"
    )
    per_task = [line for line in lines if line.startswith("| iql_model1 - bc |")][1:]
    assert per_task[0] == "| iql_model1 - bc | **+0.150 ± 0.000** | **+0.150 ± 0.124** | **+0.300 ± 0.124** |"


def _env(cwd: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", OMP_NUM_THREADS="1", HF_LEROBOT_HOME=str(cwd / "home")
    )
    return env


def _dough(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [DOUGH, *args], cwd=cwd, env=_env(cwd), capture_output=True, text=True, timeout=300, check=False
    )


def _documented_compare() -> list[str]:
    """docs/experiment.md's compare command, split as a shell splits it."""
    text = DOCS.read_text()
    section = text[text.index("## Paired answers and `lerobot-dough compare`") :]
    start = section.index("```bash\n") + len("```bash\n")
    (words,) = [
        shlex.split(line)
        for line in section[start : section.index("```", start)].replace("\\\n", " ").splitlines()
        if line.strip()
    ]
    return words


def test_documented_compare_command_pairs_two_evaluations_and_refuses_other_start_states(
    tmp_path: Path,
) -> None:
    before = [{**r, "policy": r["policy"].replace("iql_model1", "iql_src")} for r in _three_seeds()]
    for a in range(2):
        before += [_row("scripted", "dent", a, 0.2), _row("scripted", "cut", a, 0.1)]
    # The change: every attempt of iql_src 0.1 better on dent (the best state unchanged), bc and scripted the same.
    after = [
        {**r, "last_improvement": f"{float(r['last_improvement']) + 0.1:.6f}"}
        if r["policy"].startswith("iql") and r["task"] == "dent"
        else r
        for r in before
    ]
    words = _documented_compare()
    assert words[:2] == ["lerobot-dough", "compare"]
    flags = dict(w.lstrip("-").split("=", 1) for w in words[2:])
    assert flags["groups"] == "[iql_src,bc]"
    _write(tmp_path / flags["a"], before)
    _write(tmp_path / flags["b"], after)
    proc = _dough(words[1:], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = (tmp_path / flags["output"]).read_text()
    assert text in proc.stdout
    lines = text.splitlines()
    assert (
        "| iql_src | by seed (k = 0, 1, 2) | 3 | +0.100 ± 0.000 | above 0 | +0.000 ± 0.000 | overlaps 0 |"
        in lines
    )
    assert (
        "| bc | by seed (k = 0, 1, 2) | 3 | +0.000 ± 0.000 | overlaps 0 | +0.000 ± 0.000 | overlaps 0 |"
        in lines
    )
    assert "| iql_src | s2 | iql_src_s2 | +0.100 | +0.000 |" in lines
    assert "| iql_src | **+0.100 ± 0.000** | +0.000 ± 0.000 | **+0.100 ± 0.000** |" in lines  # dent, cut, Sum
    assert "start states: the same 4 (task, attempt)s, iou_s0 within 0.0001." in text
    assert "scripted" not in text
    # Without --groups: every row in both, scripted (one run) paired by attempt.
    proc = _dough([w for w in words[1:] if not w.startswith("--groups")], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert any(
        line.startswith("| scripted | by attempt (one run each: scripted) | 2 |")
        for line in proc.stdout.splitlines()
    )
    # Other start states (as from another --seed): refused, the first differing one named, no traceback.
    moved = [{**r, "iou_s0": "0.700000"} if (r["task"], r["attempt"]) == ("cut", "1") else r for r in after]
    _write(tmp_path / flags["b"], moved)
    proc = _dough(words[1:], tmp_path)
    assert proc.returncode == 2
    assert (
        "lerobot-dough compare: error: the start states differ at task cut attempt 1: iou_s0 0.410000 in a, "
        "0.700000 in b"
    ) in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr


def test_compare_help_and_bad_folders(tmp_path: Path) -> None:
    proc = _dough(["compare", "--help"], tmp_path)
    assert proc.returncode == 0 and "every difference is b - a" in proc.stdout
    proc = _dough(["compare", "--a=nowhere", "--b=nowhere"], tmp_path)
    assert proc.returncode == 2 and "error: nowhere: not found" in proc.stderr, proc.stderr[-2000:]
    with pytest.raises(ValueError, match="--a and --b are both required"):
        CompareConfig(a="x")
    (tmp_path / "empty").mkdir()
    with pytest.raises(PairingError, match=r"empty/attempts\.csv: no such file"):
        compare(CompareConfig(a=str(tmp_path / "empty"), b=str(tmp_path / "empty")))
    # --groups naming a row one side lacks.
    _write(tmp_path / "a", _three_seeds())
    _write(tmp_path / "b", [r for r in _three_seeds() if r["policy"].startswith("bc")])
    with pytest.raises(PairingError, match=r"--groups: 'iql_model1' is not in b \(its rows: \['bc'\]\)"):
        compare(CompareConfig(a=str(tmp_path / "a"), b=str(tmp_path / "b"), groups=["iql_model1"]))


def test_compare_pairs_each_task_set_of_an_experiments_evaluate_folder(tmp_path: Path, capsys) -> None:
    # An experiment's evaluate/ with one folder per task set: each set is compared with its namesake.
    rows = _three_seeds()
    for side in ("a", "b"):
        _write(tmp_path / side / "practised", rows)
        # two held-out variants of dent; on b, iql_model1 gains 0.2 more on the second one
        held = [
            {**r, "task": f"dent@test_{v}"} for r in rows if r["task"] == "dent" for v in ("left", "right")
        ]
        if side == "b":
            held = [
                {**r, "last_improvement": f"{float(r['last_improvement']) + 0.2:.6f}"}
                if r["task"] == "dent@test_right" and r["policy"].startswith("iql")
                else r
                for r in held
            ]
        _write(tmp_path / side / "heldout", held)
    text = compare(CompareConfig(a=str(tmp_path / "a"), b=str(tmp_path / "b")))
    assert text.index("## Task set heldout") < text.index("## Task set practised")
    heldout = text.split("## Task set practised")[0]
    assert "start states: the same 4 (task, attempt)s" in heldout  # each variant's own starts
    # the columns are the tasks, each the mean over its variants: +0.1 on dent for iql_model1, 0 for bc
    assert "| iql_model1 | by seed (k = 0, 1, 2) | 3 | +0.100 ± 0.000 | above 0 |" in heldout
    assert "| bc | by seed (k = 0, 1, 2) | 3 | +0.000 ± 0.000 | overlaps 0 |" in heldout
    assert "start states: the same 4 (task, attempt)s" in text.split("## Task set practised")[1]
    assert text in capsys.readouterr().out
    # A set that one side lacks, and a differing start state, named with the set.
    (tmp_path / "b" / "heldout" / "attempts.csv").unlink()
    with pytest.raises(PairingError, match=r"a has the task set\(s\) \['heldout'\] that b has not"):
        compare(CompareConfig(a=str(tmp_path / "a"), b=str(tmp_path / "b")))
    moved = [
        {**r, "iou_s0": "0.9", "task": f"dent@test_{v}"}
        for r in rows
        if r["task"] == "dent"
        for v in ("left", "right")
    ]
    _write(tmp_path / "b" / "heldout", moved)
    with pytest.raises(
        PairingError, match="task set heldout: the start states differ at task dent@test_left attempt 0"
    ):
        compare(CompareConfig(a=str(tmp_path / "a"), b=str(tmp_path / "b")))
