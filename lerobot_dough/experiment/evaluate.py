"""``lerobot-dough evaluate``: the 8-task policy evaluation of thesis 6.3 on the simulated cell.

Each policy attempts every task N times (default 3). Per attempt the IoU of every state is kept; the report has
the mean last-state and best-state IoU improvement over s_0 (Tables 6.3 / 6.4), Fig. 6.8 and one GIF per attempt.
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
from lerobot_dough.experiment.report import write_report_files
from lerobot_dough.planning.spec import ORACLE, PlannerSpec
from lerobot_dough.reward.metrics import AttemptResult
from lerobot_dough.sources.factory import RANDOM, SourceSpec, make_source
from lerobot_dough.utils.errors import DoughUserError

log = logging.getLogger(__name__)


@dataclass
class EvaluateConfig:
    #: Policies as NAME=PATH, PATH a LeRobot ``pretrained_model`` folder, ``random`` (pi_random), ``scripted``
    #: (the tasks' reference scripts), ``oracle`` (the simulator planner) or ``wm_mpc:MODELS_DIR`` (the
    #: world-model planner); planners take ``:budget=CxHxI`` (docs/planning.md).
    policies: list[str] = field(default_factory=lambda: ["random=random"])
    #: Evaluation task ids (default: all 8 of Table 6.2).
    tasks: list[str] = field(default_factory=list)
    #: Attempts per task and policy (the thesis used 3).
    n_attempts: int = 3
    #: Dataset pi_random samples its actions from (a ``random`` policy needs it and --random_root).
    random_repo_id: str | None = None
    #: Local folder of the --random_repo_id dataset.
    random_root: str | None = None
    #: Folder for the tables (Tables 6.3 / 6.4 as .md and .csv), attempts.csv, results.json and the GIFs.
    output_dir: Path = Path("outputs/evaluate")
    #: Save one GIF per attempt (display-size frames, halved).
    save_gifs: bool = True
    #: Processes running attempts side by side in the simulator (1 = this process; a robot: one at a time).
    workers: int = 2
    #: Base seed of the attempts' start states (attempt a of task i uses seed + 1000 a + i).
    seed: int = 0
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


@dataclass(frozen=True)
class _Job:
    spec: SourceSpec
    task: str
    attempt: int
    seed: int
    gif_path: str | None
    random_source: tuple[str, str] | None
    fidelity: str = "default"


_SOURCE_CACHE: dict[tuple[str, str, int], ActionSource] = {}


def _source(job: _Job) -> ActionSource:
    """The job's action source, cached per worker process (pi_random per seed: its stream is the attempt's)."""
    key = (job.spec.name, job.spec.path, job.seed if job.spec.path == RANDOM else 0)
    source = _SOURCE_CACHE.get(key)
    if source is None:
        source = _SOURCE_CACHE[key] = make_source(job.spec, job.random_source, seed=job.seed)
    return source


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


def _save_gif(frames: list[np.ndarray], path: Path) -> None:
    import cv2
    import imageio.v3 as iio

    small = [cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_AREA) for f in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(small), duration=300, loop=0)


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


def evaluate(cfg: EvaluateConfig) -> list[AttemptResult]:
    """Run every (policy, task, attempt) and write the report files into ``cfg.output_dir``."""
    from lerobot_dough.envs.tasks import EVAL_TASKS

    if cfg.n_attempts < 1:
        raise DoughUserError(f"n_attempts must be >= 1, got {cfg.n_attempts}")
    specs = [SourceSpec.parse(p) for p in cfg.policies]
    if len({s.name for s in specs}) != len(specs):
        raise DoughUserError(f"policy names must be unique: {[s.name for s in specs]}")
    planners = {s.name: PlannerSpec.parse(s.path) for s in specs if PlannerSpec.is_planner(s.path)}
    if cfg.robot is not None and any(p.kind == ORACLE for p in planners.values()):
        raise DoughUserError("the oracle plans on the simulator's state: evaluate it without --robot")
    tasks = cfg.tasks or list(EVAL_TASKS)
    unknown = [t for t in tasks if t not in EVAL_TASKS]
    if unknown:
        raise DoughUserError(f"unknown evaluation task(s) {unknown}; known: {sorted(EVAL_TASKS)}")
    random_source = (cfg.random_repo_id, cfg.random_root) if cfg.random_repo_id and cfg.random_root else None
    out = Path(cfg.output_dir)
    jobs = [
        _Job(
            spec=s,
            task=t,
            attempt=a,
            seed=cfg.seed + 1000 * a + i,
            gif_path=str(out / "gifs" / f"{s.name}__{t}__{a}.gif") if cfg.save_gifs else None,
            random_source=random_source,
            fidelity=cfg.fidelity,
        )
        for s in specs
        for i, t in enumerate(tasks)
        for a in range(cfg.n_attempts)
    ]
    results: list[AttemptResult] = []
    if cfg.robot is not None:
        results = _evaluate_on_robot(cfg, jobs)
    elif cfg.workers <= 1:
        for job in tqdm(jobs, desc="evaluate"):
            results.append(_run_attempt(job))
    else:
        with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=get_context("spawn")) as pool:
            for res in tqdm(pool.map(_run_attempt, jobs), total=len(jobs), desc="evaluate"):
                results.append(res)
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
        "seed": cfg.seed,
        "where": "the simulated cell" if cfg.robot is None else f"the robot {cfg.robot.type}",
    }
    for spec in specs:
        config = Path(spec.path) / "config.json"
        if not config.is_file() or json.loads(config.read_text()).get("type") != "iql":
            continue
        card = record_evaluation(spec.path, evaluation_record(results, spec.name, randoms, settings))
        if card is not None:
            log.info("Model card with the evaluation: %s", card)
