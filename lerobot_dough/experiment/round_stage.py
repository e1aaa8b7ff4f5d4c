"""The experiment's correction rounds (issue: DAgger rounds, measured) and their more-data control.

After the main runs, for r = 1..k and every training seed s (each seed is its own DAgger chain: seed s's
round-(r-1) policy proposes; a shared chain would save the rounds' simulation, a few seconds each, but leave
all seeds on one policy's states, so the interval over seeds would no longer cover the chain):

- ``round<r>_s<s>``: ``settings.rounds.episodes`` practice episodes, the policy proposing and the corrector
  deciding (``rounds.play_round``), recorded with ``correction`` and ``intervention``;
- ``control<r>_s<s>`` (``rounds.control``): as many transitions as that round added, as ordinary practice
  episodes of the scripted demonstrator (no policy, no corrections), from start states of their own;
- ``iql_<v>_r<r>_s<s>`` and ``bc_r<r>_s<s>`` on D_src's training episodes plus the chain's rounds 1..r, and
  ``iql_<v>_ctrl<r>_s<s>`` on D_src plus the control's episodes 1..r, with the preset's training settings; the
  new frames' frozen-encoder features are cached first (``features_r<r>``: D_src's are cached already). With
  ``rounds.baselines: last`` the BC and control runs are trained at the last round only (their data is
  gathered every round).

Each round plays its chains side by side on the experiment's workers, then their controls (``Stages.run_parallel``).

The runs train on D_src and the round datasets as parts of one training set (the fast trainer's
``extra_datasets``), which is the joined dataset ``lerobot-dough correct`` writes, without a copy of D_src per
round and chain. Their policies join the evaluation as rows of their own; :func:`round_table` is the report's
round table (Tables 6.3 / 6.4 sums per round, the corrections' share, the added transitions).
"""

from __future__ import annotations

import json
import shutil
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_dough.experiment import adapters
from lerobot_dough.experiment.rounds import (
    ROUND_SESSION,
    ROUND_STRIDE,
    PracticeWorld,
    play_round,
    with_intervention,
)
from lerobot_dough.experiment.settings import ExperimentSettings
from lerobot_dough.experiment.stages import Stages
from lerobot_dough.experiment.variants import Dataset, Selection

#: Control episodes of round r are sessions ROUND_SESSION + r * ROUND_STRIDE + CONTROL_OFFSET + p.
CONTROL_OFFSET: int = ROUND_STRIDE // 2
#: The round table's file in the experiment folder.
ROUNDS_FILE: str = "rounds.json"


def _fidelity(settings: ExperimentSettings) -> str:
    return str(settings.collect.recording_settings()["fidelity"])


def simulated_round(
    settings: ExperimentSettings, checkpoint: str, root: Path, repo_id: str, seed: int, round_index: int
) -> dict[str, Any]:
    """One round of a chain into ``root`` (with the ``intervention`` column); its record."""
    import torch

    from lerobot_dough.dataset.recorder import DoughRecorder
    from lerobot_dough.sources.checkpoint import Checkpoint

    torch.set_num_threads(1)
    raw = root.parent / f".{root.name}.recording"
    for path in (raw, root):  # an interrupted run of this stage: its own output, started over
        if path.exists():
            shutil.rmtree(path)
    proposer = Checkpoint(checkpoint, name="policy")
    with DoughRecorder.create(f"{repo_id}_raw", raw) as rec:
        stats = play_round(
            proposer,
            settings.rounds.corrector,
            rec,
            episodes=settings.rounds.episodes,
            seed=seed,
            round_index=round_index,
            fidelity=_fidelity(settings),
            rule=settings.rounds.acceptance,
        )
    with_intervention(f"{repo_id}_raw", raw, root)
    shutil.rmtree(raw)
    return {"repo_id": repo_id, "root": str(root), "transitions": stats.proposals, **stats.as_dict()}


def control(
    settings: ExperimentSettings, transitions: int, root: Path, repo_id: str, seed: int, round_index: int
) -> dict[str, Any]:
    """``transitions`` transitions of the scripted demonstrator's practice episodes (each to its task's horizon,
    the last one cut to what is left), as a round's more-data control."""
    from lerobot_dough.dataset.practice import practice_start
    from lerobot_dough.dataset.recorder import DoughRecorder
    from lerobot_dough.envs.episode import recording, run_episode
    from lerobot_dough.sources.player import ScriptedPlayer

    if root.exists():
        shutil.rmtree(root)
    world = PracticeWorld(_fidelity(settings))
    left, episodes = int(transitions), 0
    with DoughRecorder.create(repo_id, root) as rec:
        while left > 0:
            session = ROUND_SESSION + round_index * ROUND_STRIDE + CONTROL_OFFSET + episodes
            rng = np.random.default_rng([int(seed), session])
            start = practice_start(episodes, rng)
            first = world.reset(start, seed=int(rng.integers(2**31)))
            steps = min(start.task.horizon, left)
            player = ScriptedPlayer(rng, steps)
            rec.start_episode(
                start.task.goal_name,
                first.goal,
                "scripted",
                player_id=f"control-r{round_index}-{episodes:03d}",
                session=session,
                initial_iou=first.iou,
                meta={"round": round_index, "control": True, "practice": start.task.task_id},
            )
            ep = run_episode(world, player, first, max_steps=steps, on_step=recording(rec))
            rec.end_episode(ep.last.image, ep.last.state, ep.last.iou)
            left -= ep.steps
            episodes += 1
    return {"repo_id": repo_id, "root": str(root), "transitions": int(transitions), "episodes": episodes}


def _train(runs: list[adapters.IQLRun], settings, out: Path, device: str, force: bool, workers: int):
    jobs = [(r, settings, out, device, force) for r in runs]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            return list(pool.map(adapters.train_iql, jobs))
    return [adapters.train_iql(j) for j in jobs]


def run_rounds(
    stages: Stages,
    settings: ExperimentSettings,
    runs: list[adapters.IQLRun],
    checkpoints: dict[str, str],
    out: Path,
    device: str,
    workers: int,
    force: bool = False,
) -> tuple[list[adapters.IQLRun], list[dict[str, Any]]]:
    """The rounds (module docstring): the runs they trained (their checkpoints added to ``checkpoints``) and
    the round records (chain, round, corrections, transitions), also written to ``<out>/rounds.json``."""
    rs = settings.rounds
    variant = rs.variant
    base = {r.name: r for r in runs}
    seeds = [k for k in settings.seeds if f"iql_{variant}_s{k}" in base]
    if not seeds:
        raise ValueError(f"rounds.variant {variant!r} has no IQL runs (is it among the variants?)")
    added: dict[int, list[Selection]] = {k: [] for k in seeds}
    controls: dict[int, list[Selection]] = {k: [] for k in seeds}
    proposer = {k: checkpoints[f"iql_{variant}_s{k}"] for k in seeds}
    trained: list[adapters.IQLRun] = []
    records: list[dict[str, Any]] = []
    for r in range(1, rs.k + 1):
        new: list[adapters.IQLRun] = []
        rounds_dir = out / "data" / "rounds"
        # The chains' plays do not depend on each other: on the workers side by side (then their controls,
        # each as long as its round)
        played = stages.run_parallel(
            {
                f"round{r}_s{k}": (
                    simulated_round,
                    (
                        settings,
                        proposer[k],
                        rounds_dir / f"round{r}_s{k}",
                        f"local/dough_round{r}_s{k}",
                        base[f"iql_{variant}_s{k}"].seed,
                        r,
                    ),
                )
                for k in seeds
            },
            workers,
        )
        if rs.control:
            gathered = stages.run_parallel(
                {
                    f"control{r}_s{k}": (
                        control,
                        (
                            settings,
                            played[f"round{r}_s{k}"]["transitions"],
                            rounds_dir / f"control{r}_s{k}",
                            f"local/dough_control{r}_s{k}",
                            base[f"iql_{variant}_s{k}"].seed,
                            r,
                        ),
                    )
                    for k in seeds
                },
                workers,
            )
        for k in seeds:
            iql = base[f"iql_{variant}_s{k}"]
            rec = played[f"round{r}_s{k}"]
            added[k].append(Selection(Dataset(rec["repo_id"], rec["root"]), None))
            records.append(
                {"chain": k, "round": r, **{x: rec[x] for x in ("proposals", "corrections", "share")}}
            )
            records[-1]["transitions"] = rec["transitions"]
            new.append(
                adapters.IQLRun(
                    f"iql_{variant}_r{r}_s{k}",
                    f"iql_{variant}_r{r}",
                    (*iql.selections, *added[k]),
                    iql.encoder,
                    iql.test_episodes,
                    seed=iql.seed,
                )
            )
            baselines = rs.baselines_in(r)
            if f"bc_s{k}" in base and baselines:
                bc = base[f"bc_s{k}"]
                new.append(
                    adapters.IQLRun(
                        f"bc_r{r}_s{k}",
                        f"bc_r{r}",
                        (*bc.selections, *added[k]),
                        bc.encoder,
                        bc.test_episodes,
                        seed=bc.seed,
                        bc=True,
                    )
                )
            if rs.control:
                crec = gathered[f"control{r}_s{k}"]
                controls[k].append(Selection(Dataset(crec["repo_id"], crec["root"]), None))
            if rs.control and baselines:
                new.append(
                    adapters.IQLRun(
                        f"iql_{variant}_ctrl{r}_s{k}",
                        f"iql_{variant}_ctrl{r}",
                        (*iql.selections, *controls[k]),
                        iql.encoder,
                        iql.test_episodes,
                        seed=iql.seed,
                    )
                )
        if settings.train.policy.freeze_encoder:
            stages.run(
                f"features_r{r}",
                lambda new=new: {"cache_dir": adapters.cache_features(new, settings, out, device)},
            )
        for run, done in zip(new, _train(new, settings, out, device, force, workers), strict=True):
            checkpoints[run.name] = done["checkpoint"]
            stages.timings[run.name] = done.get("_seconds", 0.0)
        proposer = {k: checkpoints[f"iql_{variant}_r{r}_s{k}"] for k in seeds}
        trained += new
    (out / ROUNDS_FILE).write_text(json.dumps(records, indent=2))
    return trained, records


def round_table(out: Path, settings: ExperimentSettings, groups: dict[str, str]) -> list[str]:
    """The report's round table: per round, the last-state and best-state sums (Tables 6.3 / 6.4) with 95 %
    intervals over seeds for the corrected chain, its BC and the control, the corrections' share of the
    proposals and the added transitions (over the chains)."""
    from lerobot_dough.experiment.report import fmt_interval, seed_table
    from lerobot_dough.experiment.summary import _read_attempts

    # The practised tasks (Tables 6.3 / 6.4); the held-out variants have a table of their own in the report.
    path, attempts = out / ROUNDS_FILE, out / "evaluate" / "practised" / "attempts.csv"
    if not path.is_file() or not attempts.is_file():
        return []
    records = json.loads(path.read_text())
    rows = _read_attempts(attempts)
    sums = {m: seed_table(rows, m, groups)[1] for m in ("last_improvement", "best_improvement")}
    v = settings.rounds.variant

    def cell(metric: str, group: str) -> str:
        got = sums[metric].get(group, {}).get("Sum")
        return "-" if got is None else fmt_interval(*got)

    lines = [
        "## Correction rounds",
        "",
        f"Corrector: {settings.rounds.corrector}"
        + (" (the simulator oracle: it peeks, a ceiling)" if settings.rounds.corrector == "oracle" else "")
        + f"; {settings.rounds.episodes} practice episodes per round and chain, one chain per training seed. "
        "Sums over the tasks, mean ± 95 % interval over seeds. Control: D_src plus as many transitions of "
        "the demonstrator's practice episodes.",
        "",
        "| round | policy | last-state sum (6.3) | best-state sum (6.4) | corrections / proposals | added "
        "transitions (all rounds) |",
        "|---|---|---|---|---|---|",
    ]
    lines.append(
        f"| 0 | iql_{v} | {cell('last_improvement', f'iql_{v}')} | {cell('best_improvement', f'iql_{v}')} | - | 0 |"
    )
    total = 0
    for r in range(1, settings.rounds.k + 1):
        mine = [x for x in records if x["round"] == r]
        proposals = sum(x["proposals"] for x in mine)
        corrections = sum(x["corrections"] for x in mine)
        total += sum(x["transitions"] for x in mine) // max(len(mine), 1)
        share = f"{corrections}/{proposals} ({100 * corrections / max(proposals, 1):.1f} %)"
        for group in (f"iql_{v}_r{r}", f"bc_r{r}", f"iql_{v}_ctrl{r}"):
            if any(g == group for g in groups.values()):
                lines.append(
                    f"| {r} | {group} | {cell('last_improvement', group)} | {cell('best_improvement', group)} | "
                    f"{share if group.startswith('iql') and 'ctrl' not in group else '-'} | {total} |"
                )
    return [*lines, "", "Added transitions: per chain (the mean over chains).", ""]
