"""``lerobot-dough collect``: scripted demonstrations in the simulated cell, recorded like game sessions.

A session plays the five goals in order on one piece of dough (a fresh block per session); each goal is an
episode whose goal sits at a random x offset; the player presses "Next goal" when satisfied or at the step limit
(see :mod:`lerobot_dough.dataset.demonstrator`). A goal the player ends is a true end; one cut at the step limit,
and every practice episode (an evaluation task runs to its horizon), ends by a time limit (``next.truncated``,
docs/dataset.md). Sessions run in parallel worker processes; each worker records
its own crash-safe shard with :class:`DoughRecorder` (``<root>.shards/worker-k``), so a killed collection resumes
where it stopped (a half-played session continues with its next goal on a fresh block). The shards are then
merged into ``root`` with LeRobot's ``aggregate_datasets``, a goal-stratified split is written, and a summary to
compare with the human data (share of rewards near 0, final-IoU histogram; :func:`collection_summary`) is
printed and written to ``meta/dough_collect_summary.json``.

    lerobot-dough collect --repo_id=user/dough_scripted --preset=thesis --workers=2
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing as mp
import shutil
from collections.abc import Callable
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from lerobot_dough.constants import DONE, GOAL_NAMES, REWARD, TRUNCATED
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR, DoughRecorder
from lerobot_dough.dataset.schema import DEFAULT_USE_VIDEOS
from lerobot_dough.utils.configs import config_names, load_presets
from lerobot_dough.utils.errors import CollectSettingsError, DoughUserError
from lerobot_dough.utils.files import write_json_atomic
from lerobot_dough.utils.resume import check_same_settings, read_settings

if TYPE_CHECKING:
    from lerobot_dough.envs.sim_cell import SimulatedCell

logger = logging.getLogger(__name__)

#: Simulator fidelities: the presets of ``CellConfig.preset``, configs/sim/*.yaml.
FIDELITIES: tuple[str, ...] = tuple(config_names("sim"))


@dataclass(frozen=True)
class CollectPreset:
    """A collection size: the fields of ``configs/collect/<preset>.yaml``."""

    #: Sessions played (5 goals each, one episode per goal).
    sessions: int
    #: Step limit per goal.
    max_steps: int
    #: Simulator fidelity: fast | default | high.
    fidelity: str

    def __post_init__(self) -> None:
        if self.sessions < 1 or self.max_steps < 1:
            raise ValueError(f"sessions and max_steps must be >= 1, got {self.sessions} and {self.max_steps}")
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")


#: The collect presets, by name: configs/collect/*.yaml (lerobot_dough.utils.configs).
PRESETS: dict[str, CollectPreset] = load_presets("collect", CollectPreset)


@dataclass
class CollectConfig:
    #: Repo id of the dataset written (``user/name``); an unfinished collection at --root resumes.
    repo_id: str = "local/dough_scripted"
    #: Dataset folder; None = $HF_LEROBOT_HOME/<repo_id>.
    root: str | None = None
    #: Collection size: quick | thesis (quick: 1 session of the 5 goals, 4 steps each; thesis: 24 sessions,
    #: 100 steps each).
    preset: str = "quick"
    #: Override the preset's number of sessions (5 goals each) ...
    num_sessions: int | None = None
    #: ... or cap the total number of episodes.
    num_episodes: int | None = None
    #: Override the preset's step limit per goal.
    max_steps: int | None = None
    #: Goals played per session, in order: some of block | dent | split | smooth | snail.
    goals: tuple[str, ...] = GOAL_NAMES
    #: Players first hover over a new goal the dough does not touch (thesis Fig. 5.2; at most a fifth of the step
    #: limit); false: they go straight to work (short episodes teach a policy to hover otherwise).
    warmup: bool = True
    #: Practice episodes recorded after the sessions: the evaluation tasks' start states (a fresh piece next to
    #: the gripper), shifted sideways at random, the 8 tasks in turn (lerobot_dough.dataset.practice).
    practice_episodes: int = 0
    #: Step limit of a practice episode (default: its task's horizon, 10 or 50).
    practice_max_steps: int | None = None
    #: Worker processes playing sessions side by side, each into its own shard (merged at the end).
    workers: int = 2
    #: Seed of the sessions' goals and doughs (session s draws from (seed, s)) and of the train/test split.
    seed: int = 0
    #: Store the camera frames as videos (false: lossless PNG images in the data files).
    use_videos: bool = DEFAULT_USE_VIDEOS
    #: Simulator fidelity: fast | default | high; default: the preset's.
    fidelity: str | None = None
    #: Push the merged dataset to the Hugging Face Hub (repo id, offline mode and token are checked first,
    #: before any episode is played).
    push_to_hub: bool = False
    #: Make the pushed Hub dataset private.
    private: bool = False

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {self.preset!r}")
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {self.workers}")
        for name in self.goals:
            if name not in GOAL_NAMES:
                raise ValueError(f"unknown goal {name!r}; expected some of {GOAL_NAMES}")
        if self.practice_episodes < 0:
            raise ValueError(f"--practice_episodes must be >= 0, got {self.practice_episodes}")
        for key in ("num_sessions", "num_episodes", "max_steps", "practice_max_steps"):
            value = getattr(self, key)
            if value is not None and value < 1:
                raise ValueError(f"--{key} must be >= 1, got {value}")
        if not 0 <= self.seed < 2**32:  # numpy's seed range; a negative seed fails deep inside the workers
            raise ValueError(f"--seed must be in [0, 2**32), got {self.seed}")
        if self.fidelity is not None and self.fidelity not in FIDELITIES:
            raise ValueError(f"--fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")

    @property
    def sessions(self) -> int:
        if self.num_sessions is not None:
            return self.num_sessions
        if self.num_episodes is not None:
            return -(-self.num_episodes // len(self.goals))
        return PRESETS[self.preset].sessions

    @property
    def step_limit(self) -> int:
        return self.max_steps if self.max_steps is not None else PRESETS[self.preset].max_steps

    def recording_settings(self) -> dict[str, Any]:
        """What decides the recorded episodes, so a resume must match it (the number of sessions may grow)."""
        return {
            "seed": self.seed,
            "workers": self.workers,  # session s is played by worker s % workers, into that worker's shard
            "goals": list(self.goals),
            "max_steps": self.step_limit,
            "warmup": None if self.warmup else False,  # None: as recorded before the flag existed
            "practice_max_steps": self.practice_max_steps,
            "fidelity": self.fidelity or PRESETS[self.preset].fidelity,
            "use_videos": self.use_videos,
        }

    def dataset_root(self) -> Path:
        if self.root is not None:
            return Path(self.root)
        from lerobot.utils.constants import HF_LEROBOT_HOME

        return Path(HF_LEROBOT_HOME) / self.repo_id


#: Practice episode p is recorded as session PRACTICE_SESSION + p (game sessions stay below it, however many).
PRACTICE_SESSION: int = 1_000_000
#: A practice episode ends with this many actions that hold the gripper still: a task runs to its horizon, so
#: a policy must learn to stop once the shape is there, not only how to get there.
PRACTICE_HOLD_STEPS: int = 2


def _episodes_to_play(cfg: CollectConfig) -> list[tuple[int, str]]:
    """(session, goal) pairs in order: the sessions' goals, capped by ``num_episodes``, then the practice
    episodes (one each, as session PRACTICE_SESSION + p)."""
    from lerobot_dough.dataset.practice import practice_task

    pairs = [(s, name) for s in range(cfg.sessions) for name in cfg.goals]
    if cfg.num_episodes is not None:
        pairs = pairs[: cfg.num_episodes]
    practice = [(PRACTICE_SESSION + p, practice_task(p).goal_name) for p in range(cfg.practice_episodes)]
    return pairs + practice


def _count_recorded(cfg: CollectConfig, shards: list[Path]) -> int:
    """Episodes of this collection's plan that the shards hold."""
    planned = set(_episodes_to_play(cfg))
    count = 0
    for shard in shards:
        with contextlib.suppress(
            ValueError
        ):  # a worker is appending a line right now: the next poll counts it
            count += len(_recorded(shard) & planned)
    return count


def _recorded(shard: Path) -> set[tuple[int, str]]:
    path = shard / EPISODES_SIDECAR
    if not path.exists():
        return set()
    return {(r["session"], r["task"]) for r in map(json.loads, path.read_text().splitlines())}


def play_sessions(
    cfg: CollectConfig,
    worker: int,
    sessions: list[int],
    shard: Path,
    on_episode: Callable[[], object] | None = None,
) -> int:
    """Play ``sessions`` (game sessions and practice episodes) in one process into ``shard``; returns the number
    of episodes recorded now.

    ``on_episode`` is called after each recorded episode (the progress bar of a one-worker collection).
    """
    from lerobot_dough.dataset.demonstrator import PlayerProfile, ScriptedDemonstrator
    from lerobot_dough.dataset.practice import practice_start
    from lerobot_dough.envs.sim_cell import SimulatedCell
    from lerobot_dough.sim import DoughCell
    from lerobot_dough.sim.config import CellConfig

    fidelity = cfg.recording_settings()["fidelity"]
    wanted = set(_episodes_to_play(cfg))
    done = _recorded(shard)
    recorded = 0
    with DoughRecorder.create(f"{cfg.repo_id}_shard{worker}", shard, use_videos=cfg.use_videos) as rec:
        for session in sessions:
            rng = np.random.default_rng([cfg.seed, session])
            practice = session >= PRACTICE_SESSION
            start = practice_start(session - PRACTICE_SESSION, rng) if practice else None
            step_limit = cfg.step_limit
            if start is not None:
                step_limit = cfg.practice_max_steps or start.task.horizon
            profile = PlayerProfile.sample(rng, step_limit)
            if practice or not cfg.warmup:  # practice: the gripper starts next to the dough
                profile = replace(profile, warmup_moves=0)
            if start is not None:
                profile = replace(profile, shortcuts=start.shortcuts, carry_hops=start.carry_hops)
            player = f"scripted-{session:03d}"
            sim = SimulatedCell(
                DoughCell(CellConfig.preset(fidelity).validate(), seed=int(rng.integers(2**31)))
            )
            demo = ScriptedDemonstrator(profile, rng)
            hold = PRACTICE_HOLD_STEPS if practice else 0
            episode = _Episode(
                rec, sim, demo, session, player, step_limit, fidelity, profile.__dict__, hold, practice
            )
            # Each episode renders its own first image (play), so a reset does not render.
            if start is not None:
                sim.reset(start.layout, start.gripper, seed=int(rng.integers(2**31)), observe=False)
                name = start.task.goal_name
                if (session, name) in wanted and (session, name) not in done:
                    meta = {
                        "goal_x_offset": start.goal_offset,
                        "practice": start.task.task_id,
                        "shift": start.shift,
                    }
                    episode.play(name, start.goal(), meta)
                    recorded += 1
                    if on_episode is not None:
                        on_episode()
                continue
            sim.reset(seed=int(rng.integers(2**31)), observe=False)
            for name in cfg.goals:
                goal, offset = collection_goal(name, rng)
                if (session, name) not in wanted or (session, name) in done:
                    continue
                episode.play(name, goal, {"goal_x_offset": offset})
                recorded += 1
                if on_episode is not None:
                    on_episode()
    return recorded


@dataclass
class _Episode:
    """Plays one goal of a session on ``sim`` (a ``SimulatedCell``) with ``demo`` into ``rec``."""

    rec: DoughRecorder
    sim: SimulatedCell
    demo: Any
    session: int
    player: str
    step_limit: int
    fidelity: str
    profile: dict[str, Any]
    #: Actions that hold the gripper still after the player is satisfied (practice: the task's time is not up).
    hold_steps: int = 0
    #: Every episode ends by a time limit (practice: an evaluation task's horizon); otherwise the player ending
    #: a goal is a true end and only the step limit is a time limit (``next.truncated``).
    ends_at_horizon: bool = False

    def play(self, name: str, goal: np.ndarray, meta: dict[str, Any]) -> None:
        sim, demo, rec = self.sim, self.demo, self.rec
        demo.reset()
        sim.set_goal(goal)
        seen = sim.observe()
        rec.start_episode(
            name,
            goal,
            "scripted",
            player_id=self.player,
            session=self.session,
            initial_iou=seen.iou,
            meta={**meta, "profile": self.profile, "fidelity": self.fidelity},
        )
        satisfied = False
        for _ in range(self.step_limit):
            planned = demo.next_action(seen.image, goal, seen.state)
            after = sim.step(planned.action)
            rec.add_transition(
                seen.image,
                seen.state,
                planned.action,
                reward=after.iou,
                iou_before=seen.iou,
                keyframe=planned.keyframe,
            )
            seen = after
            if demo.wants_next_goal(seen.iou):  # the player sees the running score and presses "Next goal"
                satisfied = True
                break
        # A satisfied player keeps the gripper still (its state as the action): the shape stays.
        for _ in range(self.hold_steps if satisfied else 0):
            after = sim.step(seen.state)
            rec.add_transition(seen.image, seen.state, seen.state, reward=after.iou, iou_before=seen.iou)
            seen = after
        rec.end_episode(seen.image, seen.state, seen.iou, truncated=self.ends_at_horizon or not satisfied)


#: Shape of the collection's goal-offset distribution, Beta(a, a) over ``offset_bounds``: a < 1 favours the ends
#: of the range, so that consecutive goals often sit far apart and the dough starts without overlap, as after
#: most switches in the human game (a uniform draw leaves only 15-20 % of switches without overlap: the
#: workspace is narrow compared with the goals).
GOAL_OFFSET_BETA: float = 0.4


def collection_goal(name: str, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Goal ``name`` at an x offset drawn for collection (see :data:`GOAL_OFFSET_BETA`): ``(goal, x_offset)``."""
    from lerobot_dough.reward import make_goal, offset_bounds

    low, high = offset_bounds(name)
    x_offset = float(low + (high - low) * rng.beta(GOAL_OFFSET_BETA, GOAL_OFFSET_BETA))
    return make_goal(name, x_offset=x_offset), x_offset


def _shards_base(root: Path) -> Path:
    return root.parent / f"{root.name}.shards"


def _shard_dirs(root: Path, workers: int) -> list[Path]:
    return [_shards_base(root) / f"worker-{k}" for k in range(workers)]


#: The settings a collection was recorded with, next to its shards; a copy in the merged dataset marks it as
#: rebuilt from those shards (so that a rerun may replace it, and only then).
SETTINGS_FILE: str = "collect_settings.json"
MERGED_MARKER: str = "meta/dough_collect_settings.json"


def _flags(settings: dict[str, Any]) -> str:
    def flag(key: str, value: Any) -> str:
        if isinstance(value, list):
            value = "[" + ",".join(map(str, value)) + "]"
        return f"--{key}={str(value).lower() if isinstance(value, bool) else value}"

    return " ".join(flag(k, v) for k, v in settings.items() if v is not None)  # None: the flag's default


def check_resume(cfg: CollectConfig, root: Path) -> None:
    """Refuse to replace a dataset that this collection did not write, or to resume with other settings.

    The merged dataset at ``root`` is rebuilt from the shards at every run, so it may only be replaced when it
    was built from these shards; a dataset recorded otherwise (the game, ``record``, a merge, a collection
    whose shards are gone) is never touched. Resuming into shards recorded with another seed, worker count,
    step limit, goal list, fidelity or video setting would mix two collections (or repeat sessions), so the
    difference is named with the flags that resume.
    """
    base = _shards_base(root)
    settings = cfg.recording_settings()
    held = root.exists() and any(root.iterdir())
    if held and not ((root / MERGED_MARKER).is_file() or (root / SUMMARY_FILE).is_file()):
        raise CollectSettingsError(
            f"{root} already holds a dataset that collect did not write ({_describe(root)}); collect never "
            f"replaces a dataset. Choose another --root, or move {root} away first."
        )
    if held and not base.is_dir():
        raise CollectSettingsError(
            f"{root} holds a collection ({_describe(root)}) whose shards ({base}) are gone, so it can be neither "
            "resumed nor rebuilt; collect never replaces a dataset. Choose another --root."
        )
    recorded = _read_settings(base / SETTINGS_FILE) or _read_settings(root / MERGED_MARKER)
    if recorded is not None:
        check_same_settings(
            {k: recorded.get(k) for k in settings},  # what this version records
            settings,
            f"{base} holds a collection recorded",
            f"to resume it, rerun with {_flags(recorded)}; for a new collection, choose another --root.",
            error=CollectSettingsError,
            shown=len(settings),
        )
    elif base.is_dir() and any(_recorded(s) for s in base.glob("worker-*")):
        logger.warning(
            "%s was recorded before collect kept its settings: resuming it with %s, unchecked",
            base,
            _flags(settings),
        )


def _read_settings(path: Path) -> dict[str, Any] | None:
    try:
        return read_settings(path, "restore it, or collect into another --root")
    except DoughUserError as err:
        raise CollectSettingsError(str(err)) from None


def _describe(root: Path) -> str:
    info = root / "meta" / "info.json"
    try:
        return f"{json.loads(info.read_text())['total_episodes']} episodes"
    except (OSError, ValueError, KeyError, TypeError):
        return f"{sum(1 for _ in root.rglob('*'))} files"


def _write_settings(cfg: CollectConfig, root: Path) -> None:
    base = _shards_base(root)
    base.mkdir(parents=True, exist_ok=True)
    if not (base / SETTINGS_FILE).is_file():
        write_json_atomic(base / SETTINGS_FILE, cfg.recording_settings())


def merge_shards(cfg: CollectConfig, shards: list[Path], root: Path) -> None:
    """Merge the worker shards into ``root`` with LeRobot's aggregate (and the per-episode sidecars)."""
    from lerobot_dough.dataset.aggregate import aggregate_dough_datasets

    nonempty = [s for s in shards if (s / "meta" / "info.json").exists() and _recorded(s)]
    if not nonempty:
        raise RuntimeError("no episodes were recorded")
    # The shards are the source of truth; the merged folder is rebuilt from them next to ``root`` and then
    # swapped in, so a kill leaves either the old or the new merge (check_resume guards what ``root`` held).
    building = root.parent / f".{root.name}.merging"
    if building.exists():
        shutil.rmtree(building)
    aggregate_dough_datasets(
        repo_ids=[f"{cfg.repo_id}_shard{s.name.split('-')[-1]}" for s in nonempty],
        aggr_repo_id=cfg.repo_id,
        roots=nonempty,
        aggr_root=building,
        concatenate=False,  # keep the recorder's one file per episode: packing is quadratic in the size
    )
    write_json_atomic(building / MERGED_MARKER, cfg.recording_settings())
    lines, offset = [], 0
    for shard in nonempty:
        records = [json.loads(line) for line in (shard / EPISODES_SIDECAR).read_text().splitlines()]
        for r in records:
            r["episode_index"] += offset
            lines.append(json.dumps(r))
        offset += len(records)
    (building / EPISODES_SIDECAR).write_text("\n".join(lines) + "\n")
    old = root.parent / f".{root.name}.replaced"
    if root.exists():
        if old.exists():
            shutil.rmtree(old)
        root.rename(old)
    building.rename(root)
    if old.exists():
        shutil.rmtree(old)


#: Rewards below this count as "near 0" (thesis Fig. 5.2: about 10 % of the human rewards).
NEAR_ZERO_REWARD: float = 0.05
#: Where the collection summary is written inside the dataset folder.
SUMMARY_FILE: str = "meta/dough_collect_summary.json"


def collection_summary(ds) -> dict[str, Any]:
    """What to compare with the human data (thesis 5.1.2): reward and final-IoU distributions.

    ``final_iou_mean_by_goal`` maps each goal (task) to its episodes' mean final IoU.
    ``near_zero_after_switch_share`` is the share of transitions whose reward is near 0 while the dough has not
    yet reached the episode's goal (no earlier reward of the episode at or above ``NEAR_ZERO_REWARD``): the
    reset after a goal switch. ``final_iou_hist`` counts episodes per 0.1-wide bin of their final IoU.
    ``episodes_time_limit`` counts the episodes cut by a time limit (``next.truncated``), the others truly ended.
    """
    from lerobot_dough.dataset.splits import _episode_tasks

    cols = ds.hf_dataset.select_columns([REWARD, DONE, "episode_index"]).with_format("numpy")[:]
    reward = np.asarray(cols[REWARD], dtype=np.float64).reshape(-1)
    done = np.asarray(cols[DONE]).reshape(-1).astype(bool)
    episode = np.asarray(cols["episode_index"]).reshape(-1)
    near = reward < NEAR_ZERO_REWARD
    after_switch = np.zeros_like(near)
    for e in np.unique(episode):
        idx = np.flatnonzero((episode == e) & ~done)
        reached = np.maximum.accumulate(~near[idx])  # True from the first reward >= NEAR_ZERO_REWARD on
        after_switch[idx] = near[idx] & ~reached
    transitions = ~done  # the terminal frames repeat the last reward: not a transition
    final = reward[done]
    task_of = _episode_tasks(ds)
    final_tasks = np.array([task_of[int(e)] for e in episode[done]])
    truncated = 0
    if TRUNCATED in ds.features:
        flags = ds.hf_dataset.select_columns([TRUNCATED]).with_format("numpy")[:][TRUNCATED]
        truncated = int((np.asarray(flags).reshape(-1).astype(bool) & done).sum())
    by_goal = {t: float(final[final_tasks == t].mean()) for t in dict.fromkeys(task_of.values())}
    counts, edges = np.histogram(final, bins=10, range=(0.0, 1.0))
    n = max(int(transitions.sum()), 1)
    return {
        "episodes": int(done.sum()),
        "episodes_time_limit": truncated,
        "transitions": int(transitions.sum()),
        "reward_mean": float(reward[transitions].mean()) if transitions.any() else 0.0,
        "reward_near_zero_share": float((near & transitions).sum() / n),
        "near_zero_after_switch_share": float((after_switch & transitions).sum() / n),
        "final_iou_mean": float(final.mean()) if len(final) else 0.0,
        "final_iou_share_0.6_0.85": float(np.mean((final >= 0.6) & (final <= 0.85))) if len(final) else 0.0,
        "final_iou_share_below_0.5": float(np.mean(final < 0.5)) if len(final) else 0.0,
        "final_iou_mean_by_goal": by_goal,
        "final_iou_hist": {"edges": edges.round(2).tolist(), "counts": counts.tolist()},
        "reward_hist": {
            "edges": np.linspace(0, 1, 21).round(2).tolist(),
            "counts": np.histogram(reward[transitions], bins=20, range=(0.0, 1.0))[0].tolist(),
        },
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as a few lines of text (what ``collect`` prints)."""
    hist = summary["final_iou_hist"]
    bars = "\n".join(
        f"  [{lo:.1f}, {hi:.1f}) {count:4d} {'#' * count}"
        for lo, hi, count in zip(hist["edges"][:-1], hist["edges"][1:], hist["counts"], strict=True)
    )
    return (
        f"{summary['episodes']} episodes ({summary.get('episodes_time_limit', 0)} cut by a time limit, the "
        f"others ended by the player), {summary['transitions']} transitions, mean reward "
        f"{summary['reward_mean']:.3f}\n"
        f"rewards < {NEAR_ZERO_REWARD}: {100 * summary['reward_near_zero_share']:.1f} % of transitions "
        f"({100 * summary['near_zero_after_switch_share']:.1f} % right after a goal switch, before the dough "
        f"reaches the goal; human data: about 10 %)\n"
        f"final IoU: mean {summary['final_iou_mean']:.3f}, in [0.6, 0.85]: "
        f"{100 * summary['final_iou_share_0.6_0.85']:.1f} %, below 0.5: "
        f"{100 * summary['final_iou_share_below_0.5']:.1f} %\n"
        f"final IoU mean per goal: "
        f"{', '.join(f'{t} {v:.3f}' for t, v in summary['final_iou_mean_by_goal'].items())}\n"
        f"final IoU histogram (episodes):\n{bars}"
    )


def collect(cfg: CollectConfig) -> Path:
    """Run the collection; returns the merged dataset folder."""
    from lerobot.datasets import LeRobotDataset

    from lerobot_dough.dataset.hub import (
        check_hub_push,
        push_dough_dataset,
        reward_histogram,
        write_dataset_card,
    )
    from lerobot_dough.dataset.splits import make_splits

    if cfg.push_to_hub:
        check_hub_push(cfg.repo_id)  # before any episode is played, not after the collection
    root = cfg.dataset_root()
    check_resume(cfg, root)
    _write_settings(cfg, root)
    shards = _shard_dirs(root, cfg.workers)
    sessions = sorted({s for s, _ in _episodes_to_play(cfg)})
    # Session s is worker s % workers's, however many sessions and practice episodes a resume adds.
    assignment = [[s for s in sessions if s % cfg.workers == k] for k in range(cfg.workers)]
    total = 0
    wanted = set(_episodes_to_play(cfg))
    # One bar over the episodes (the ones recorded by an earlier run count as done).
    bar = tqdm(total=len(wanted), initial=_count_recorded(cfg, shards), desc="collect", unit="episode")
    with bar:
        if cfg.workers == 1:
            total = play_sessions(cfg, 0, assignment[0], shards[0], on_episode=lambda: bar.update(1))
        else:
            ctx = mp.get_context("spawn")  # fresh interpreters: no forked simulator / torch state
            with ProcessPoolExecutor(cfg.workers, mp_context=ctx) as pool:
                futures = [
                    pool.submit(play_sessions, cfg, k, assignment[k], shards[k])
                    for k in range(cfg.workers)
                    if assignment[k]
                ]
                pending = set(futures)
                while pending:  # the workers' shards show how far they are
                    _, pending = wait(pending, timeout=2.0, return_when=FIRST_EXCEPTION)
                    if (done := _count_recorded(cfg, shards)) != bar.n:
                        bar.update(done - bar.n)
                total = sum(fut.result() for fut in futures)
    logger.info("recorded %d new episodes", total)
    merge_shards(cfg, shards, root)
    ds = LeRobotDataset(cfg.repo_id, root=root)
    if ds.num_episodes >= 2:
        make_splits(ds, seed=cfg.seed)
    counts, path = reward_histogram(ds)
    summary = collection_summary(ds)
    (root / SUMMARY_FILE).write_text(json.dumps(summary, indent=1) + "\n")
    logger.info("collection summary (%s):\n%s", root / SUMMARY_FILE, format_summary(summary))
    logger.info("reward histogram (20 bins over [0, 1]): %s -> %s", counts.tolist(), path)
    if cfg.push_to_hub:
        push_dough_dataset(ds, cfg.repo_id, private=cfg.private)  # writes the card too
    else:
        write_dataset_card(ds)
    return root
