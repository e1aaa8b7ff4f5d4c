"""Single-task policies (thesis 8.1, "Single-Task offline RL"): per task, one IQL policy per seed trained on that
task's data alone, evaluated on that task only, next to the multi-task policy of the same variant and seed.

A task's data is its practice episodes (``dataset/practice.py``: practice episode p imitates ``practice_task(p)``)
among D_src's training episodes and, for an augmented variant, their augmented copies (``variants.py``). Every
run also holds D_src's test episodes, which the trainer keeps out of training (the held-out action MAE), as the
multi-task runs do. The policies use the variant's encoder.

Each task's evaluation is its own stage, ``evaluate_single_task_<task>``: the task's single-task runs and the
variant's multi-task runs, on the start states the main evaluation gives that task (attempt a: seed
``start_seed(evaluate) + --seed + 1000 a + i``, i the task's place in the main evaluation's tasks), so both sides meet
the same starts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lerobot_dough.experiment.adapters import IQLRun
from lerobot_dough.experiment.report import ci95, fmt_interval
from lerobot_dough.experiment.settings import ExperimentSettings
from lerobot_dough.experiment.stages import Stages
from lerobot_dough.experiment.variants import Dataset, SourceData, variant_datasets


@dataclass(frozen=True)
class SingleTaskRun:
    """A single-task run, ``st_<variant>_<task>_s<k>``, and what it is: its variant, task and seed index."""

    run: IQLRun
    variant: str
    task: str
    seed: int


def tasks_of(settings: ExperimentSettings) -> list[str]:
    """The tasks that get single-task policies, in the order of Table 6.2."""
    from lerobot_dough.envs.tasks import EVAL_TASKS

    return [t for t in EVAL_TASKS if not settings.single_task_tasks or t in settings.single_task_tasks]


def single_task_runs(
    settings: ExperimentSettings,
    src: SourceData,
    augmented: dict[str, Dataset],
    encoders: dict[str, str],
    seed: int,
) -> list[SingleTaskRun]:
    """Every single-task run: variant x task x training seed (the multi-task runs' seeds)."""
    runs = []
    for v in settings.single_task_variants:
        for task in tasks_of(settings):
            train = src.train_episodes_of(task)
            if not train:
                raise ValueError(
                    f"single-task policy for {task!r}: D_src has no training episode of it (collect's "
                    "practice_episodes: 8 per round of the tasks)"
                )
            selections = variant_datasets(
                v, settings.all_factor, src, augmented, train + list(src.test_episodes)
            )
            for k in settings.seeds:
                run = IQLRun(
                    f"st_{v}_{task}_s{k}",
                    f"st_{v}_{task}",
                    tuple(selections),
                    encoders[v],
                    src.test_episodes,
                    seed=seed + 1000 + k,
                )
                runs.append(SingleTaskRun(run, v, task, k))
    return runs


def evaluate_task(
    settings: ExperimentSettings,
    task: str,
    policies: list[str],
    src: SourceData,
    out: Path,
    seed: int,
    workers: int,
) -> str:
    """``policies`` (NAME=PATH) on ``task`` alone, from the main evaluation's start states of that task; the
    folder of its results."""
    from lerobot_dough.experiment.evaluate import evaluate, start_seed

    folder = out / "evaluate_single_task" / task
    evaluate(
        replace(
            settings.evaluate,
            policies=policies,
            tasks=[task],
            random_repo_id=src.repo_id,
            random_root=src.root,
            output_dir=folder,
            workers=workers,
            task_set="practised",
            seed=start_seed(settings.evaluate) + seed + _place(settings, task),
            update_model_cards=False,
            gifs="first_seed",
        )
    )
    return str(folder)


def _place(settings: ExperimentSettings, task: str) -> int:
    """The task's place in the main evaluation's task list (its start-state seed offset there)."""
    from lerobot_dough.envs.tasks import EVAL_TASKS

    tasks = list(settings.evaluate.tasks or EVAL_TASKS)
    return tasks.index(task) if task in tasks else list(EVAL_TASKS).index(task)


def evaluate_single_tasks(
    stages: Stages,
    settings: ExperimentSettings,
    single: list[SingleTaskRun],
    runs: list[IQLRun],
    checkpoints: dict[str, str],
    src: SourceData,
    out: Path,
    seed: int,
    workers: int,
) -> dict[str, str]:
    """Stage ``evaluate_single_task_<task>`` per task: its single-task runs and the multi-task runs of the same
    variants (``runs``' groups ``iql_<variant>``) on that task; task -> the folder of its results."""
    groups = {f"iql_{v}" for v in dict.fromkeys(s.variant for s in single)}
    multi = [r for r in runs if r.group in groups]
    folders = {}
    for task in dict.fromkeys(s.task for s in single):
        mine = [s.run for s in single if s.task == task] + multi
        policies = [f"{r.name}={checkpoints[r.name]}" for r in mine]
        record = stages.run(
            f"evaluate_single_task_{task}",
            lambda task=task, policies=policies: {
                "folder": evaluate_task(settings, task, policies, src, out, seed, workers)
            },
        )
        folders[task] = record["folder"]
    return folders


def _gains(folder: Path) -> dict[str, float]:
    """Policy -> its mean last-state IoU improvement over the attempts in ``folder/results.json``."""
    per: dict[str, list[float]] = {}
    for r in json.loads((folder / "results.json").read_text()):
        per.setdefault(r["policy"], []).append(r["ious"][-1] - r["ious"][0])
    return {p: float(np.mean(v)) for p, v in per.items()}


def report_section(runs: list[SingleTaskRun], folders: dict[str, str], seeds: tuple[int, ...]) -> list[str]:
    """The report's section: per task, single-task vs multi-task for each variant (mean ± 95 % t-interval over
    seeds of the last-state IoU improvement), and each augmentation's effect over src in both settings (per
    seed the difference, same seed and start states; its interval over seeds)."""
    variants = list(dict.fromkeys(r.variant for r in runs))
    tasks = list(dict.fromkeys(r.task for r in runs))
    # value[(variant, "single" | "multi")][task][seed]
    value: dict[tuple[str, str], dict[str, dict[int, float]]] = {}
    for task in tasks:
        gains = _gains(Path(folders[task]))
        for v in variants:
            for k in seeds:
                value.setdefault((v, "single"), {}).setdefault(task, {})[k] = gains[f"st_{v}_{task}_s{k}"]
                value.setdefault((v, "multi"), {}).setdefault(task, {})[k] = gains[f"iql_{v}_s{k}"]
    for by_task in value.values():  # the sum over the tasks, per seed
        by_task["Sum"] = {k: sum(by_task[t][k] for t in tasks) for k in seeds}
    effects = [v for v in variants if v != "src"] if "src" in variants else []
    header = ["task"] + [f"{v} {kind}" for v in variants for kind in ("single-task", "multi-task")]
    header += [f"{v} - src ({kind})" for v in effects for kind in ("single-task", "multi-task")]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def cell(values: list[float]) -> str:
        return fmt_interval(*ci95(values))

    for task in [*tasks, "Sum"]:
        row = [task]
        row += [cell(list(value[(v, kind)][task].values())) for v in variants for kind in ("single", "multi")]
        row += [
            cell([value[(v, kind)][task][k] - value[("src", kind)][task][k] for k in seeds])
            for v in effects
            for kind in ("single", "multi")
        ]
        lines.append("| " + " | ".join(row) + " |")
    return [
        "## Single-task policies (thesis 8.1)",
        "",
        "Last-state IoU improvement of one policy per task trained on that task's practice episodes alone (and, "
        "for an augmented variant, their augmented copies), evaluated on that task only, next to the variant's "
        "multi-task policy on the same task and start states: mean over training seeds ± the 95 % t-interval "
        f"over seeds ({len(seeds)}). The effect columns: per seed the variant's value minus src's (same seed "
        "index, same start states), its mean and interval over seeds. Per-attempt numbers: "
        "`evaluate_single_task/<task>/attempts.csv`.",
        "",
        *lines,
        "",
    ]


def append_report(report: Path, section: list[str]) -> None:
    """``section`` after report.md's tables, before its cost and timing sections."""
    text = report.read_text()
    anchor = "## Critics and held-out action MAE"
    if anchor not in text:
        anchor = "## Cost per decision"
    head, found, tail = text.partition(anchor)
    block = "\n".join(section) + "\n"
    report.write_text(head + block + found + tail if found else text + "\n" + block)
