"""``lerobot-dough experiment``: the thesis's whole protocol (5.3, 6.3) as one resumable command.

Stages, each skipped when its record in ``<output_dir>/stages/`` exists (delete the record, or pass
``--force=true``, to redo it):

1. ``collect``         D_src: scripted demonstrations in the simulated cell, with the train/test split
2. ``world_models``    U_theta (dynamics) and U_psi (re-projection) on D_src's training episodes
3. ``augment_<m>``     f_crop / f_model at the largest factor any variant needs; the variants of Table 5.1 are
                       episode selections of these (``variants.py``)
4. ``pretrain[_<v>]``  contrastive encoder pre-training: once on D_src's training episodes (``pretrain_on="src"``)
                       or per variant; ``pretrain_game``: on the game sessions' episodes alone (``game_only``)
5. ``features``        with a frozen encoder: its features of every frame and view, cached once for all runs
6. ``iql_<v>_s<k>``    one IQL policy per variant and training seed (fast trainer, LeRobot checkpoint format)
7. ``bc_s<k>``         the goal-conditioned behaviour-cloning baseline: IQL's actor with beta = 0 (plain
                       likelihood) on the same encoder and data as iql_src; ``act``: stock ACT via lerobot-train;
                       ``iql_game_s<k>`` / ``bc_game_s<k>``: on D_src's game sessions alone (``game_only``);
                       ``st_<v>_<task>_s<k>``: single-task policies (``single_task_variants``, ``single_task.py``)
8. ``evaluate``        every policy, pi_random, the tasks' reference scripts and the preset's planners (the
                       simulator oracle, the world-model planner) on both task sets of the preset's split (the 8
                       practised tasks and the held-out variants: ``evaluate/practised``, ``evaluate/heldout``),
                       from start-state seeds no training run used; Tables 6.3 / 6.4, Fig. 6.8, GIFs;
                       ``evaluate_single_task_<task>``: that task's single-task runs and the multi-task runs
                       of their variants, on it alone
9. ``report``          ``<output_dir>/report.md`` with mean and 95 % confidence intervals over seeds

The settings are the tree of ``settings.py`` (each stage's own config), the stages ``adapters.py``, the resume
engine ``stages.py``.
"""

from __future__ import annotations

import logging
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path

from lerobot_dough.experiment import adapters
from lerobot_dough.experiment.evaluate import start_seed
from lerobot_dough.experiment.settings import PRESETS, ExperimentSettings, resume_settings
from lerobot_dough.experiment.single_task import (
    append_report,
    evaluate_single_tasks,
    report_section,
    single_task_runs,
)
from lerobot_dough.experiment.stages import Stages
from lerobot_dough.experiment.variants import (
    Dataset,
    Selection,
    SourceData,
    augment_factors,
    variant_datasets,
)

log = logging.getLogger(__name__)


@dataclass
class ExperimentConfig:
    #: Experiment preset: quick | single_task | study | thesis (quick: every stage at demo size, minutes on a
    #: CPU; single_task: the single-task policies of thesis 8.1, about 50 min on 2 cores, estimated; study: the
    #: CPU study with the held-out variants and three correction rounds, 1 h 56 min measured on 2 cores;
    #: thesis: the thesis's sizes, for a GPU); its settings are read from configs/experiment/<preset>.yaml.
    #: With --config_path, only the name the records and the report give.
    preset: str = "quick"
    #: The experiment's settings (default: those of --preset), each stage's own config; one of them is changed
    #: with its path, e.g. --settings.train.steps=500 or --settings.train.policy.discount=0.95.
    settings: ExperimentSettings | None = None
    #: Where datasets, models, checkpoints, the evaluation and report.md go.
    output_dir: Path = Path("outputs/experiment")
    #: Redo every stage even if its record exists.
    force: bool = False
    #: Override the preset's device (settings.train.policy.device: "cpu" / "cuda").
    device: str | None = None
    #: Processes for collection, augmentation, IQL training runs and evaluation.
    workers: int = 2
    #: Seed of the collection, the split and the augmentations.
    seed: int = 0
    #: Skip the baselines (goal-conditioned behaviour cloning and ACT).
    skip_bc: bool = False
    #: Train only these of the preset's dataset variants, e.g. [src] (default: all of them).
    variants: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # Here rather than only in run_experiment: a bad flag then ends in one line (see run_command).
        if self.settings is None:
            if self.preset not in PRESETS:
                raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {self.preset!r}")
            self.settings = PRESETS[self.preset]
        offered = self.settings.variants
        if unknown := [v for v in self.variants if v not in offered]:
            raise ValueError(f"--variants: {unknown} not among preset {self.preset!r}'s {list(offered)}")


def run_experiment(cfg: ExperimentConfig) -> Path:
    settings = cfg.settings or PRESETS[cfg.preset]  # set by ExperimentConfig from --preset unless given
    if cfg.variants:
        chosen = tuple(cfg.variants)
        single = tuple(v for v in settings.single_task_variants if v in chosen)
        settings = replace(settings, variants=chosen, single_task_variants=single)
    device = cfg.device or settings.device
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise RuntimeError(
                f"preset {cfg.preset!r} runs on {device!r} but no CUDA device is available; pass --device=cpu"
            )
    out = Path(cfg.output_dir)
    stages = Stages(out, cfg.force)
    stages.check_settings(resume_settings(cfg.preset, cfg.seed, settings))
    log.info("experiment preset %s (%s) -> %s", cfg.preset, settings.expected_time, out)

    src = SourceData.from_record(
        stages.run("collect", lambda: adapters.collect_src(settings, out, cfg.seed, cfg.workers).record())
    )
    factors = augment_factors(settings.variants, settings.all_factor)
    models_dir = ""
    planners = {p.split(":")[0]: p.partition(":")[2] for p in settings.planners}
    if "model" in factors or "wm_mpc" in planners:
        models_dir = stages.run(
            "world_models",
            lambda: {"models_dir": adapters.train_world_models(settings, src, out, device, cfg.seed)},
        )["models_dir"]
    augmented: dict[str, Dataset] = {}
    for m, f in factors.items():
        record = stages.run(
            f"augment_{m}{f}",
            lambda m=m, f=f: adapters.augment(
                settings, m, f, src, models_dir, out, device, cfg.seed, cfg.workers
            ).record(),
        )
        augmented[m] = Dataset(record["repo_id"], record["root"])
    selections = {v: variant_datasets(v, settings.all_factor, src, augmented) for v in settings.variants}
    src_train = [Selection(src, tuple(src.train_episodes))]
    encoders: dict[str, str] = {}
    if settings.pretrain_on == "src":
        enc = stages.run(
            "pretrain",
            lambda: {"encoder": adapters.pretrain(settings, "src", src_train, out, device, cfg.seed)},
        )
        encoders = {v: enc["encoder"] for v in settings.variants}
    else:
        for v in settings.variants:
            enc = stages.run(
                f"pretrain_{v}",
                lambda v=v: {"encoder": adapters.pretrain(settings, v, selections[v], out, device, cfg.seed)},
            )
            encoders[v] = enc["encoder"]

    if settings.game_only:  # the thesis's own data: its encoder sees the game sessions' episodes alone
        if not src.train_episodes_of(None):
            raise ValueError("game_only: D_src's training split holds no episode of a game session")
        game_train = [Selection(src, tuple(src.train_episodes_of(None)))]
        enc = stages.run(
            "pretrain_game",
            lambda: {"encoder": adapters.pretrain(settings, "game", game_train, out, device, cfg.seed)},
        )
        encoders["game"] = enc["encoder"]
        selections["game"] = variant_datasets(
            "src", settings.all_factor, src, augmented, src.train_episodes_of(None) + list(src.test_episodes)
        )

    runs = _runs(cfg, settings, src, selections, src_train, encoders)
    single = single_task_runs(settings, src, augmented, encoders, cfg.seed)
    trained = runs + [s.run for s in single]
    if settings.train.policy.freeze_encoder:
        stages.run("features", lambda: {"cache_dir": adapters.cache_features(trained, settings, out, device)})
    jobs = [(r, settings, out, device, cfg.force) for r in trained]
    if cfg.workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=get_context("spawn")) as pool:
            done = list(pool.map(adapters.train_iql, jobs))
    else:
        done = [adapters.train_iql(j) for j in jobs]
    checkpoints = {}
    for run, rec in zip(trained, done, strict=True):
        checkpoints[run.name] = rec["checkpoint"]
        stages.timings[run.name] = rec.get("_seconds", 0.0)
    practised_only: frozenset[str] = frozenset()
    if settings.rounds.k > 0:  # correction rounds and their control (round_stage.py)
        from lerobot_dough.experiment.round_stage import run_rounds

        in_rounds = run_rounds(stages, settings, runs, checkpoints, out, device, cfg.workers, cfg.force)[0]
        runs = runs + in_rounds
        if not settings.rounds.heldout:
            practised_only = frozenset(r.name for r in in_rounds)
    # The report's rows: each group's seeds, as data rather than parsed back out of the names.
    groups = {r.name: r.group for r in runs}
    policies = [f"{r.name}={checkpoints[r.name]}" for r in runs]
    if settings.act_steps > 0 and not cfg.skip_bc:
        act = stages.run(
            "act", lambda: {"checkpoint": adapters.train_act(settings, src, out, device, cfg.seed)}
        )
        policies.append(f"act={act['checkpoint']}")
    policies += [f"random_s{k}=random" for k in settings.seeds] + ["scripted=scripted"]
    groups |= {f"random_s{k}": "random" for k in settings.seeds}
    for kind, options in planners.items():
        spec = "oracle" if kind == "oracle" else f"wm_mpc:{models_dir}"
        policies.append(f"{kind}={spec}" + (f":{options}" if options else ""))

    stages.run(
        "evaluate",
        lambda: adapters.evaluate(settings, policies, src, out, cfg.seed, cfg.workers, practised_only),
    )
    folders = evaluate_single_tasks(
        stages, settings, single, runs, checkpoints, src, out, cfg.seed, cfg.workers
    )
    from lerobot_dough.experiment.summary import write_report

    sizes = {v: adapters.size(selections[v]) for v in settings.variants}
    if settings.game_only:
        sizes["game"] = adapters.size([Selection(src, tuple(src.train_episodes_of(None)))])
    report = write_report(
        out,
        title=f"lerobot-dough experiment ({cfg.preset} preset)",
        sizes=sizes,
        runs={r.name: str(out / "train" / r.name) for r in runs},
        timings=stages.timings,
        notes=preset_notes(settings),
        groups=groups,
        split=settings.evaluate.split,
    )
    if single:
        append_report(report, report_section(single, folders, settings.seeds))
    if settings.rounds.k > 0:
        from lerobot_dough.experiment.round_stage import round_table

        with report.open("a") as f:
            f.write("\n".join(["", *round_table(out, settings, groups)]))
    print(f"Report: {report.resolve()}")
    return report


def _runs(
    cfg: ExperimentConfig,
    settings: ExperimentSettings,
    src: SourceData,
    selections: dict[str, list[Selection]],
    src_train: list[Selection],
    encoders: dict[str, str],
) -> list[adapters.IQLRun]:
    """The IQL runs (every variant and seed), the BC baseline's (on iql_src's data and encoder) and, with
    ``selections["game"]`` (``game_only``), IQL and BC on the game sessions alone with their own encoder."""
    test = src.test_episodes
    runs = [
        adapters.IQLRun(
            f"iql_{v}_s{k}", f"iql_{v}", tuple(selections[v]), encoders[v], test, seed=cfg.seed + 1000 + k
        )
        for v in settings.variants
        for k in settings.seeds
    ]
    if settings.bc_steps > 0 and not cfg.skip_bc:
        bc_data = tuple(selections.get("src", src_train))
        bc_encoder = encoders.get("src", next(iter(encoders.values())))
        runs += [
            adapters.IQLRun(f"bc_s{k}", "bc", bc_data, bc_encoder, test, seed=cfg.seed + 1000 + k, bc=True)
            for k in settings.seeds
        ]
    if "game" in selections:  # the game sessions alone (settings.game_only): IQL, and BC unless it is skipped
        kinds = [("iql", False)] + ([("bc", True)] if settings.bc_steps > 0 and not cfg.skip_bc else [])
        runs += [
            adapters.IQLRun(
                f"{kind}_game_s{k}",
                f"{kind}_game",
                tuple(selections["game"]),
                encoders["game"],
                test,
                seed=cfg.seed + 1000 + k,
                bc=bc,
            )
            for kind, bc in kinds
            for k in settings.seeds
        ]
    return runs


def preset_notes(settings: ExperimentSettings) -> list[str]:
    """The report's lines on how the policies were trained and evaluated."""
    train, policy, evaluate = settings.train, settings.train.policy, settings.evaluate
    route = (
        f"frozen contrastive encoder (pre-trained on {'D_src' if settings.pretrain_on == 'src' else 'each variant'}, "
        f"{settings.pretrain.epochs} epochs, images read at 1/{policy.encoder_downsample} side), IQL heads on "
        f"its cached features ({train.feature_views} views)"
        if policy.freeze_encoder
        else "end-to-end image IQL"
    )
    extra = []
    if settings.game_only:
        extra.append(
            "- iql_game / bc_game: the thesis's own data, D_src's game sessions alone (its training episodes "
            "without the practice episodes), on an encoder pre-trained on those episodes only."
        )
    if settings.single_task_variants:
        extra.append(
            f"- Single-task policies (st_<variant>_<task>) for {list(settings.single_task_variants)}, on each "
            "variant's encoder: see their section."
        )
    return [
        f"- Policy route: {route}; {train.steps} IQL steps at batch {train.batch_size}, seeds "
        f"{list(settings.seeds)}; IQL settings {_policy_options(settings) or 'defaults'}.",
        f"- BC: IQL's actor with beta = 0 on the same encoder and D_src, {settings.bc_steps} steps.",
        f"- f_model: K = {settings.augment.k}, re-projection {settings.augment.reproject!r}.",
        *extra,
        f"- Evaluation: the {evaluate.split!r} split ({_split_words(evaluate.split)}), {evaluate.n_attempts} "
        f"attempt(s) per task, fidelity {evaluate.fidelity!r}, start-state seeds from {start_seed(evaluate)}; the "
        "practised tasks (the 8 exact start states) and the held-out variants (start states outside the practice "
        "range, docs/tasks.md). `scripted` plays each task's reference script (a ceiling, not learned).",
    ]


def _split_words(split: str) -> str:
    return (
        "locked: for the final tables only"
        if split == "test"
        else "the split the presets' settings were tuned on"
    )


#: Policy settings the report's route sentence names itself (or that follow the device).
_ROUTE_KEYS = ("device", "freeze_encoder", "encoder_downsample")
#: The order in which the report lists the CPU presets' policy settings (the rest follow in IQLConfig's order),
#: so that a report's text stays the same from run to run.
_NOTE_ORDER = (
    "relative_rewards",
    "reward_scale",
    "discount",
    "encoder_feature_dim",
    "relief_input",
    "optimizer_lr",
    "optimizer_lr_schedule",
    "deadband",
)


def _policy_options(settings: ExperimentSettings) -> dict[str, object]:
    """The policy settings that differ from IQLConfig's defaults."""
    from dataclasses import fields

    from lerobot_dough.policies.iql.configuration_iql import IQLConfig

    policy, default = settings.train.policy, IQLConfig(device=settings.device)
    names = [*_NOTE_ORDER, *(f.name for f in fields(policy) if f.name not in _NOTE_ORDER)]
    return {
        name: getattr(policy, name)
        for name in names
        if name not in _ROUTE_KEYS and getattr(policy, name) != getattr(default, name)
    }


def preset_file_args(argv: list[str]) -> tuple[list[str], None]:
    """``--preset=NAME`` reads configs/experiment/NAME.yaml as ``--config_path`` would, so that
    ``--settings.<path>=`` changes one of its settings; an explicit ``--config_path`` is read instead."""
    from lerobot.configs.parser import parse_arg

    from lerobot_dough.utils.configs import config_file

    if parse_arg("config_path", argv) is not None:
        return argv, None
    path = config_file("experiment", parse_arg("preset", argv) or ExperimentConfig.preset)
    if not path.is_file():  # an unknown preset: ExperimentConfig names the choices
        return argv, None
    return [f"--config_path={path}", *argv], None
