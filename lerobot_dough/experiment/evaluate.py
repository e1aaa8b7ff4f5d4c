"""``lerobot-dough evaluate``: the 8-task policy evaluation of thesis 6.3 on the simulated cell.

Each policy attempts every task of one task set of one split N times (default 3): ``--task_set=practised`` the 8
tasks' exact start states, ``--task_set=heldout`` the split's held-out variants (``envs.task_variants``), with the
split's start-state seeds (``--split=dev`` for tuning, ``--split=test`` for the final tables). Per attempt the IoU
of every state is kept; the report has the mean last-state and best-state IoU improvement over s_0 (Tables 6.3 /
6.4), Fig. 6.8 and GIFs (``gifs``).
"""

from __future__ import annotations

import json
import logging
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from lerobot.robots.config import RobotConfig
from tqdm import tqdm

from lerobot_dough.envs.episode import ActionSource
from lerobot_dough.experiment.report import group_of, write_report_files
from lerobot_dough.planning.spec import ORACLE, PlannerSpec
from lerobot_dough.reward.metrics import AttemptResult
from lerobot_dough.sources.factory import RANDOM, SourceSpec, make_source, random_seed
from lerobot_dough.utils.errors import DoughUserError

log = logging.getLogger(__name__)


@dataclass
class EvaluateConfig:
    #: Policies as NAME=PATH, PATH a LeRobot ``pretrained_model`` folder, ``random`` (pi_random), ``scripted``
    #: (the tasks' reference scripts), ``oracle`` (the simulator planner) or ``wm_mpc:MODELS_DIR`` (the
    #: world-model planner); planners take ``:budget=CxHxI`` (docs/planning.md).
    policies: list[str] = field(default_factory=lambda: ["random=random"])
    #: Evaluation split: dev (for choosing settings; seeds from 1000000, the base the presets were tuned on) or
    #: test (locked, for the final tables; seeds from 5000000). Each has its own held-out variants (docs/tasks.md).
    split: str = "dev"
    #: Task set of the split: practised (the 8 tasks of Table 6.2 at their exact start states, the practice
    #: episodes' kind) or heldout (the split's 32 held-out variants, start states outside the practice range).
    task_set: str = "practised"
    #: Only these tasks of the task set: task ids (``dent``; in the heldout set all of its variants) or variant
    #: ids (``dent@test_left``) (default: the whole task set).
    tasks: list[str] = field(default_factory=list)
    #: Attempts per task and policy (the thesis used 3).
    n_attempts: int = 3
    #: Dataset pi_random samples its actions from (a ``random`` policy needs it and --random_root).
    random_repo_id: str | None = None
    #: Local folder of the --random_repo_id dataset.
    random_root: str | None = None
    #: Folder for the tables (Tables 6.3 / 6.4 as .md and .csv), attempts.csv, results.json and the GIFs.
    output_dir: Path = Path("outputs/evaluate")
    #: Save GIFs of the attempts (display-size frames, halved; which attempts: ``gifs``).
    save_gifs: bool = True
    #: Processes running attempts side by side in the simulator (1 = this process; a robot: one at a time).
    workers: int = 2
    #: Base seed of the attempts' start states (attempt a of task i uses seed + 1000 a + i; held-out variants
    #: seed + 100 + 1000 a + i). Default: the split's base (dev 1000000, test 5000000).
    seed: int | None = None
    #: Simulator fidelity preset: fast | default | high (see docs/simulator.md).
    fidelity: str = "default"
    #: Evaluate on a LeRobot robot instead (``--robot.type=ur5_robotiq`` or ``dough_sim``): attempts run one
    #: after another, with the start-state reference overlay and the Fig. 6.7 pixel-difference report.
    robot: RobotConfig | None = None
    #: On a robot: wait for the operator (Enter) after writing each attempt's overlay.
    confirm_start: bool = True
    #: Store each evaluated IQL checkpoint's results in its folder (dough_evaluation.json, for its weights) and
    #: rewrite its model card (README.md) with the evaluation table; the experiment does this.
    update_model_cards: bool = False
    #: Which attempts get a GIF (with save_gifs): ``all``; ``first_seed``: only the first policy of each report
    #: group (``iql_src_s0`` of ``iql_src_s0..s4``; a policy without a ``_s<k>`` suffix is its own group), every
    #: task and attempt; ``none``. A GIF renders nothing extra (its frames are the observations' display frames)
    #: but encoding it costs about as much as simulating the attempt; the experiment uses first_seed.
    gifs: str = "all"

    def __post_init__(self) -> None:
        # Here as well as in evaluate(): a preset or flag with a bad split fails when it is read, in one line.
        from lerobot_dough.envs.task_variants import SPLITS, TASK_SETS

        if self.split not in SPLITS:
            raise ValueError(f"--split must be one of {list(SPLITS)}, got {self.split!r}")
        if self.task_set not in TASK_SETS:
            raise ValueError(f"--task_set must be one of {list(TASK_SETS)}, got {self.task_set!r}")


@dataclass(frozen=True)
class _Job:
    spec: SourceSpec
    task: str
    attempt: int
    seed: int
    gif_path: str | None
    random_source: tuple[str, str] | None
    fidelity: str = "default"


GIF_CHOICES = ("all", "first_seed", "none")

_SOURCE_CACHE: dict[tuple[str, str, int], ActionSource] = {}
#: pi_random's action pool per (repo id, root), loaded once per worker process (not once per attempt).
_RANDOM_POOLS: dict[tuple[str, str], np.ndarray] = {}


def _source(job: _Job) -> ActionSource:
    """The job's action source, cached per worker process (pi_random per seed: its stream is the attempt's)."""
    key = (job.spec.name, job.spec.path, job.seed if job.spec.path == RANDOM else 0)
    source = _SOURCE_CACHE.get(key)
    if source is None:
        if job.spec.path == RANDOM and job.random_source is not None:
            from lerobot_dough.sources.random import DatasetRandom, dataset_relative_actions

            pool = _RANDOM_POOLS.get(job.random_source)
            if pool is None:
                pool = _RANDOM_POOLS[job.random_source] = dataset_relative_actions(*job.random_source)
            source = DatasetRandom(pool, seed=random_seed(job.spec.name, job.seed), name=job.spec.name)
        else:
            source = make_source(job.spec, job.random_source, seed=job.seed)
        _SOURCE_CACHE[key] = source
    return source


def _gif_policies(cfg: EvaluateConfig, specs: list[SourceSpec]) -> set[str]:
    """The policies whose attempts get a GIF under ``cfg.save_gifs`` / ``cfg.gifs``."""
    if cfg.gifs not in GIF_CHOICES:
        raise DoughUserError(f"gifs must be one of {list(GIF_CHOICES)}, got {cfg.gifs!r}")
    if not cfg.save_gifs or cfg.gifs == "none":
        return set()
    if cfg.gifs == "all":
        return {s.name for s in specs}
    first: dict[str, str] = {}
    for s in specs:
        first.setdefault(group_of(s.name), s.name)
    return set(first.values())


def _gif_path(out: Path, spec: SourceSpec, task: str, attempt: int, gif_policies: set[str]) -> str | None:
    """Where the attempt's GIF goes, None for an attempt without one."""
    if spec.name not in gif_policies:
        return None
    return str(out / "gifs" / f"{spec.name}__{task}__{attempt}.gif")


def _run_attempt(job: _Job) -> AttemptResult:
    """One attempt in a fresh env, run by the one episode loop."""
    import torch

    from lerobot_dough.envs.dough_env import DoughEnv
    from lerobot_dough.envs.episode import EnvWorld, run_episode

    torch.set_num_threads(1)
    source = _source(job)
    env = DoughEnv(
        task=job.task,
        action_mode="absolute",
        render_mode="rgb_array" if job.gif_path else None,
        fidelity=job.fidelity,
    )
    try:
        world = EnvWorld(env)
        start = world.reset(seed=job.seed)
        frames = [env.render()] if job.gif_path else []
        episode = run_episode(
            world,
            source,
            start,
            max_steps=env.episode_length,
            on_step=(lambda _t: frames.append(env.render())) if job.gif_path else None,
        )
    finally:
        env.close()
    if job.gif_path:
        _save_gif(frames, Path(job.gif_path))
    return AttemptResult(
        policy=job.spec.name,
        task=job.task,
        attempt=job.attempt,
        ious=tuple(episode.ious),
        decision_seconds=tuple(episode.decision_seconds),
    )


def _cost(job: _Job) -> tuple[int, int]:
    """A job's expected cost for the schedule: planners (seconds a decision) before policies (milliseconds),
    then the task's horizon."""
    from lerobot_dough.envs.tasks import EVAL_TASKS

    task = EVAL_TASKS.get(job.task)
    return int(PlannerSpec.is_planner(job.spec.path)), task.horizon if task is not None else 0


def _run_jobs(jobs: list[_Job], workers: int) -> list[AttemptResult]:
    """Every job's result, in the jobs' order. With several workers the longest jobs start first, so that the
    pool does not end on one worker still busy with a planner's 50-step attempt; every attempt is seeded on its
    own, so the order changes no result."""
    if workers <= 1:
        return [_run_attempt(job) for job in tqdm(jobs, desc="evaluate")]
    order = sorted(range(len(jobs)), key=lambda k: _cost(jobs[k]), reverse=True)
    results: list[AttemptResult | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        done = pool.map(_run_attempt, [jobs[k] for k in order])
        for k, res in zip(order, tqdm(done, total=len(jobs), desc="evaluate"), strict=True):
            results[k] = res
    return results  # type: ignore[return-value]


def _save_gif(frames: list[np.ndarray], path: Path) -> None:
    import cv2
    from PIL import Image

    small = [cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_AREA) for f in frames]
    # Octree quantisation per frame: a fraction of the median cut's cost (Pillow's default for RGB frames),
    # which took more time than simulating the attempt; the scene has few colours, so it looks the same.
    images = [Image.fromarray(f).quantize(256, method=Image.Quantize.FASTOCTREE) for f in small]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=300, loop=0)


def _evaluate_on_robot(cfg: EvaluateConfig, jobs: list[_Job]) -> list[AttemptResult]:
    from lerobot.robots.utils import make_robot_from_config
    from lerobot.utils.import_utils import register_third_party_plugins

    from lerobot_dough.experiment.robot_eval import RobotEvaluation

    register_third_party_plugins()
    robot = make_robot_from_config(cfg.robot)
    robot.connect()
    try:
        runner = RobotEvaluation(
            robot,
            Path(cfg.output_dir),
            confirm=(lambda msg: input(msg + " [Enter]")) if cfg.confirm_start else None,
        )
        sources: dict[str, ActionSource] = {}
        results = []
        for job in tqdm(jobs, desc="evaluate (robot)"):
            source = sources.get(job.spec.name)
            if source is None:
                source = sources[job.spec.name] = make_source(job.spec, job.random_source, seed=job.seed)
            results.append(runner.run(source, job.task, job.attempt, job.seed))
        runner.write_start_state_report()
        return results
    finally:
        robot.disconnect()


def selected_tasks(cfg: EvaluateConfig) -> list[str]:
    """The task ids ``cfg`` evaluates: its split's task set, narrowed to ``cfg.tasks``; unknown values named.

    ``cfg.tasks`` names tasks (``dent``) and variants (``dent@test_left``) of the split. In the practised set
    either selects the task; in the held-out set a variant id selects itself and a task id all of its variants
    (unless one of them is named), so ``[dent@test_left]`` gives one task in each set.
    """
    from lerobot_dough.envs.task_variants import SPLITS, TASK_SETS, base_task, heldout_tasks, split_tasks
    from lerobot_dough.envs.tasks import EVAL_TASKS

    if cfg.split not in SPLITS:
        raise DoughUserError(f"--split must be one of {list(SPLITS)}, got {cfg.split!r}")
    if cfg.task_set not in TASK_SETS:
        raise DoughUserError(f"--task_set must be one of {list(TASK_SETS)}, got {cfg.task_set!r}")
    known = list(split_tasks(cfg.split, cfg.task_set))
    if not cfg.tasks:
        return known
    valid = [*EVAL_TASKS, *heldout_tasks(cfg.split)]
    unknown = [t for t in cfg.tasks if t not in valid]
    if unknown:
        raise DoughUserError(
            f"unknown evaluation task(s) {unknown} for split {cfg.split!r}; known: {valid} (docs/tasks.md)"
        )
    if cfg.task_set == "practised":
        return [k for k in known if k in cfg.tasks or k in {base_task(t) for t in cfg.tasks}]
    named = {base_task(t) for t in cfg.tasks if t not in EVAL_TASKS}
    return [k for k in known if k in cfg.tasks or (base_task(k) in cfg.tasks and base_task(k) not in named)]


def start_seed(cfg: EvaluateConfig) -> int:
    """The base seed of ``cfg``'s start states: ``cfg.seed``, or the split's (``task_variants.SPLIT_SEEDS``)."""
    from lerobot_dough.envs.task_variants import SPLIT_SEEDS

    return SPLIT_SEEDS[cfg.split] if cfg.seed is None else cfg.seed


def _jobs(
    cfg: EvaluateConfig, specs: list[SourceSpec], tasks: list[str], random_source: tuple[str, str] | None
) -> list[_Job]:
    """Every (policy, task, attempt) as a job: attempt a of the i-th task from seed base + 1000 a + i (held-out
    variants from base + HELDOUT_SEED_OFFSET, so that the two task sets share no seed)."""
    from lerobot_dough.envs.task_variants import HELDOUT_SEED_OFFSET

    base = start_seed(cfg) + (HELDOUT_SEED_OFFSET if cfg.task_set == "heldout" else 0)
    out = Path(cfg.output_dir)
    gif_policies = _gif_policies(cfg, specs)
    return [
        _Job(
            spec=s,
            task=t,
            attempt=a,
            seed=base + 1000 * a + i,
            gif_path=_gif_path(out, s, t, a, gif_policies),
            random_source=random_source,
            fidelity=cfg.fidelity,
        )
        for s in specs
        for i, t in enumerate(tasks)
        for a in range(cfg.n_attempts)
    ]


def evaluate(cfg: EvaluateConfig) -> list[AttemptResult]:
    """Run every (policy, task, attempt) and write the report files into ``cfg.output_dir``."""
    if cfg.n_attempts < 1:
        raise DoughUserError(f"n_attempts must be >= 1, got {cfg.n_attempts}")
    specs = [SourceSpec.parse(p) for p in cfg.policies]
    if len({s.name for s in specs}) != len(specs):
        raise DoughUserError(f"policy names must be unique: {[s.name for s in specs]}")
    planners = {s.name: PlannerSpec.parse(s.path) for s in specs if PlannerSpec.is_planner(s.path)}
    if cfg.robot is not None and any(p.kind == ORACLE for p in planners.values()):
        raise DoughUserError("the oracle plans on the simulator's state: evaluate it without --robot")
    tasks = selected_tasks(cfg)
    random_source = (cfg.random_repo_id, cfg.random_root) if cfg.random_repo_id and cfg.random_root else None
    out = Path(cfg.output_dir)
    jobs = _jobs(cfg, specs, tasks, random_source)
    results: list[AttemptResult] = []
    if cfg.robot is not None:
        results = _evaluate_on_robot(cfg, jobs)
    else:
        results = _run_jobs(jobs, cfg.workers)
    paths = write_report_files(results, out)
    (out / "results.json").write_text(json.dumps([asdict(r) for r in results], indent=1))
    log.info("Wrote %s", ", ".join(str(p) for p in paths.values()))
    if cfg.update_model_cards:
        _update_model_cards(cfg, specs, results)
    return results


def _update_model_cards(cfg: EvaluateConfig, specs: list[SourceSpec], results: list[AttemptResult]) -> None:
    """Each IQL checkpoint's evaluation into its folder and model card (others are left as they are)."""
    from lerobot_dough.policies.iql.model_card import evaluation_record, record_evaluation

    randoms = [s.name for s in specs if s.path == RANDOM]
    settings = {
        "n_attempts": cfg.n_attempts,
        "fidelity": cfg.fidelity,
        "seed": start_seed(cfg),
        "split": cfg.split,
        "task_set": cfg.task_set,
        "where": "the simulated cell" if cfg.robot is None else f"the robot {cfg.robot.type}",
    }
    for spec in specs:
        config = Path(spec.path) / "config.json"
        if not config.is_file() or json.loads(config.read_text()).get("type") != "iql":
            continue
        card = record_evaluation(spec.path, evaluation_record(results, spec.name, randoms, settings))
        if card is not None:
            log.info("Model card with the evaluation: %s", card)
