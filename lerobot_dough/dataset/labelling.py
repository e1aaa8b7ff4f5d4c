"""``lerobot-dough label``: any LeRobot dataset of the cell plus a goal per episode -> a new dough dataset.

LeRobot's own tools (``lerobot-record``, ``lerobot-rollout``, ``lerobot-edit-dataset``) store what the robot
shows: the display-size camera video (``observation.images.front``), the state and the action, and a task
string. Offline RL needs more: the goal, ``next.reward`` = IoU(s_{t+1}) with it, ``next.done`` and the square
policy image. This module reads such a dataset and writes those columns into a NEW dough dataset through
:class:`~lerobot_dough.dataset.recorder.DoughRecorder` (the one writer), never touching the source.

Frames: stock frame t holds s_t (image, state) and the action a_t sent in s_t. So frames 0..n-2 become the
transitions (s_t, a_t, IoU(s_{t+1})) and the last frame becomes the terminal frame (s_T, hold action, IoU(s_T),
done): the last action is dropped, its outcome was never observed. The IoU is computed from the decoded camera
image exactly as the recorders compute it (``reward.compute_reward`` of the policy-size image); the recorder's
resize to the policy image is the one ``robots.features.policy_image`` does (same field of view, area
interpolation), so a labelled frame shows what a policy in the cell sees.

Goals (``--goal`` for all episodes, ``--episode_goals`` per episode, else each episode's own task string) are
named as everywhere else: a goal shape (``block``, ``dent``, ``split``, ``smooth``, ``snail``, or ``goal_<name>``,
centred), an evaluation task id (``place_r``, ``cut``, ...: that task's goal, offset included) or a held-out
variant id (``place_r@test_goal``, ...: ``envs.task_variants``), ``free`` (no goal,
reward 0), and any shape at an x offset as ``<shape>@<offset>`` (``block@0.2``: the goal's centre 0.2 image widths
right of the middle, the offset the game and ``collect`` store as ``goal_x_offset``).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_dough.actions import InvalidActionError, as_action
from lerobot_dough.constants import (
    ACTION,
    ACTION_NAMES,
    FREE_MODE_TASK,
    GOAL_NAMES,
    GOAL_WIDTH,
    OBS_IMAGE,
    OBS_STATE,
    ROBOT_POSITION_SUFFIX,
    SOURCE_CODES,
    STATE_NAMES,
)
from lerobot_dough.dataset.integrity import check_dataset_folder
from lerobot_dough.dataset.recorder import DoughRecorder
from lerobot_dough.dataset.schema import DEFAULT_USE_VIDEOS
from lerobot_dough.envs.task_variants import get_task, is_task_id
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward import compute_reward, make_goal
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

#: Prefix of a goal shape named as a task (``goal_block``), as ``--env.task`` names it.
GOAL_TASK_PREFIX: str = "goal_"
#: Separator of a goal shape and its x offset (``block@0.2``).
OFFSET_SEP: str = "@"
#: The camera key LeRobot's record loop writes for our robots' ``front`` camera.
STOCK_IMAGE_KEY: str = "observation.images.front"
#: The video decoder: pyav works everywhere LeRobot does (torchcodec needs FFmpeg's shared libraries).
VIDEO_BACKEND: str = "pyav"


@dataclass
class LabelConfig:
    """Input (``--repo_id``, ``--root``), output (``--new_repo_id``, ``--new_root``), goals, storage."""

    #: Repo id of the LeRobot dataset to label (user/name), e.g. what lerobot-record wrote.
    repo_id: str = ""
    #: Folder of that dataset; default: $HF_LEROBOT_HOME/<repo_id>. It is only read.
    root: str | None = None
    #: Repo id of the new dough dataset; default: <repo_id>_labelled.
    new_repo_id: str = ""
    #: Folder of the new dough dataset; it must not exist yet (an existing dataset is never overwritten).
    new_root: str = ""
    #: The goal of every episode: a goal shape (block, dent, split, smooth, snail; goal_<shape> too), an
    #: evaluation task id (place_r, place_l, dent, cut, smooth, push, merge, snail) or a held-out variant id
    #: (place_r@test_goal, ...), free, or <shape>@<x offset> (block@0.2); default: each episode's task string,
    #: when it names a goal.
    goal: str = ""
    #: Per-episode goals, overriding --goal, as JSON: '{"0": "block", "1": "place_r"}'.
    episode_goals: dict[str, str] = field(default_factory=dict)
    #: Camera column to read; default: observation.images.front, or the dataset's only image column.
    image_key: str = ""
    #: Who produced the episodes (the source column): human (a teleoperator), scripted or policy (a rollout).
    source: str = "human"
    #: Store observation.image as video (smaller) instead of lossless PNG images (the dough default).
    use_videos: bool = DEFAULT_USE_VIDEOS

    def __post_init__(self) -> None:
        if self.source not in SOURCE_CODES:
            raise ValueError(f"--source={self.source!r}: choose one of {', '.join(SOURCE_CODES)}")
        if self.goal:
            resolve_goal(self.goal, "--goal")
        for key, spec in self.episode_goals.items():
            if not str(key).strip().isdigit():
                raise ValueError(f'--episode_goals: {key!r} is no episode index (use \'{{"0": "block"}}\')')
            resolve_goal(spec, f"--episode_goals[{key}]")


@dataclass(frozen=True)
class Goal:
    """A resolved goal: the spec as given, its shape name (the episode's task string), x offset and relief."""

    spec: str
    name: str
    x_offset: float
    relief: np.ndarray


def goal_choices() -> str:
    """What a goal may be called, for error messages."""
    tasks = ", ".join(EVAL_TASKS)
    return (
        f"a goal shape ({', '.join(GOAL_NAMES)}), an evaluation task id ({tasks}) or a held-out variant id "
        f"(place_r{OFFSET_SEP}test_goal, ...: docs/tasks.md), {FREE_MODE_TASK}, "
        f"or <shape>{OFFSET_SEP}<x offset> (block{OFFSET_SEP}0.2)"
    )


def resolve_goal(spec: str, where: str = "goal") -> Goal:
    """The goal ``spec`` names (see the module docstring); a :class:`DoughUserError` naming ``where`` if none."""
    text = str(spec).strip()
    name, offset = text, 0.0
    if is_task_id(text):  # an evaluation task or a held-out variant (place_r@test_goal): its goal and offset
        task = get_task(text)
        name, offset = task.goal_name, task.goal_offset
    elif OFFSET_SEP in text:
        name, _, number = text.partition(OFFSET_SEP)
        try:
            offset = float(number)
        except ValueError:
            raise DoughUserError(
                f"{where}={spec!r}: {number!r} is no x offset (a number, e.g. block@0.2)"
            ) from None
        if not math.isfinite(offset):
            raise DoughUserError(f"{where}={spec!r}: the x offset must be finite")
    name = name.removeprefix(GOAL_TASK_PREFIX)
    if name not in (*GOAL_NAMES, FREE_MODE_TASK) or (name == FREE_MODE_TASK and offset):
        raise DoughUserError(f"{where}={spec!r} names no goal: use {goal_choices()}")
    try:
        relief = make_goal(name, GOAL_WIDTH, offset)
    except ValueError as err:  # an offset that puts the shape outside the workspace
        raise DoughUserError(f"{where}={spec!r}: {err}") from None
    return Goal(text, name, offset, relief)


def vector_columns(names: list[str] | None, column: str, wanted: tuple[str, ...]) -> list[int]:
    """Indices of ``wanted`` (``x, y, gamma, d``) in a vector's names, each written plain or as ``<name>.pos``."""
    names = [str(n) for n in (names or [])]
    index = []
    for key in wanted:
        hits = [i for i, n in enumerate(names) if n in (key, key + ROBOT_POSITION_SUFFIX)]
        if len(hits) != 1:
            raise DoughUserError(
                f"{column} names {names}: expected each of {list(wanted)} (or {key}{ROBOT_POSITION_SUFFIX}) once, as the "
                "dough robots record them"
            )
        index.append(hits[0])
    return index


def _image_key(features: Mapping[str, dict], asked: str) -> str:
    images = [k for k, ft in features.items() if ft.get("dtype") in ("image", "video")]
    if asked:
        if asked not in images:
            raise DoughUserError(f"--image_key={asked!r}: the dataset's image columns are {images}")
        return asked
    for key in (STOCK_IMAGE_KEY, OBS_IMAGE):
        if key in images:
            return key
    if len(images) == 1:
        return images[0]
    raise DoughUserError(
        f"the dataset has {'no image column' if not images else f'the image columns {images}'}: "
        + ("labelling needs the cell's camera" if not images else "pick one with --image_key")
    )


def _uint8_image(value: object) -> np.ndarray:
    """A LeRobotDataset image ((3, H, W) float in [0, 1]) back as the (H, W, 3) uint8 frame it was stored as."""
    arr = np.asarray(value, dtype=np.float32)
    if arr.ndim == 3 and arr.shape[0] == 3:
        arr = np.transpose(arr, (1, 2, 0))
    return np.ascontiguousarray(np.clip(np.round(arr * 255.0), 0, 255).astype(np.uint8))


def _source_root(cfg: LabelConfig) -> Path:
    if cfg.root:
        return Path(cfg.root)
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(HF_LEROBOT_HOME) / cfg.repo_id


def _episode_goals(cfg: LabelConfig, tasks: dict[int, str]) -> dict[int, Goal]:
    """The goal of every episode (``tasks``: episode -> its task string), or one error naming what is missing."""
    given = {int(str(k).strip()): v for k, v in cfg.episode_goals.items()}
    unknown = sorted(set(given) - set(tasks))
    if unknown:
        raise DoughUserError(
            f"--episode_goals names episodes {unknown} that the dataset lacks (it has {len(tasks)}: "
            f"0..{len(tasks) - 1})"
        )
    goals, unnamed = {}, []
    for episode, task in tasks.items():
        if episode in given:
            goals[episode] = resolve_goal(given[episode], f"--episode_goals[{episode}]")
        elif cfg.goal:
            goals[episode] = resolve_goal(cfg.goal, "--goal")
        else:
            try:
                goals[episode] = resolve_goal(task, f"episode {episode}'s task")
            except DoughUserError:
                unnamed.append(episode)
    if unnamed:
        shown = ", ".join(f"{e} ({tasks[e]!r})" for e in unnamed[:5]) + (" ..." if len(unnamed) > 5 else "")
        raise DoughUserError(
            f"no goal for episodes {shown}: their task strings name none; pass --goal=<goal> for all episodes "
            f'or --episode_goals=\'{{"{unnamed[0]}": "block"}}\', where a goal is {goal_choices()}'
        )
    return goals


@dataclass
class LabelSummary:
    """What :func:`label_dataset` wrote: episodes, transitions, IoU of the first and last state per episode."""

    root: Path
    repo_id: str
    episodes: int = 0
    transitions: int = 0
    first_iou: list[float] = field(default_factory=list)
    last_iou: list[float] = field(default_factory=list)
    goals: dict[str, int] = field(default_factory=dict)

    def lines(self) -> list[str]:
        goals = ", ".join(f"{name} x{count}" for name, count in sorted(self.goals.items()))
        mean = lambda xs: float(np.mean(xs)) if xs else float("nan")  # noqa: E731
        return [
            f"{self.root}: {self.episodes} episodes, {self.transitions} transitions ({self.repo_id}); goals: {goals}",
            f"IoU with the goal: first state {mean(self.first_iou):.3f}, last state {mean(self.last_iou):.3f} "
            "(means over episodes)",
            f"train on it: lerobot-dough train --dataset.repo_id={self.repo_id} --dataset.root={self.root}",
        ]


def label_dataset(cfg: LabelConfig, progress: bool = True) -> LabelSummary:
    """Write ``cfg.new_root``: the dough dataset of ``cfg.root``'s episodes with their goals (module docstring)."""
    from lerobot.datasets import LeRobotDataset

    if not cfg.repo_id or not cfg.new_root:
        raise DoughUserError(
            "label needs --repo_id=<dataset> (and --root=<its folder>), --new_root=<new folder> and a goal "
            "(--goal, --episode_goals or the episodes' task strings)"
        )
    root, new_root = _source_root(cfg), Path(cfg.new_root)
    if new_root.exists() or new_root.is_symlink():
        raise DoughUserError(
            f"--new_root={new_root} already exists: choose a new folder (an existing dataset is never overwritten)"
        )
    if os.path.abspath(new_root).startswith(os.path.abspath(root) + os.sep):
        raise DoughUserError(
            f"--new_root={new_root} lies inside the source dataset {root}: choose a folder outside"
        )
    info = check_dataset_folder(root)
    features = info["features"]
    for column in (OBS_STATE, ACTION):
        if column not in features:
            raise DoughUserError(
                f"{root} has no {column!r} column: labelling needs the robot's state and action"
            )
    state_idx = vector_columns(features[OBS_STATE].get("names"), OBS_STATE, STATE_NAMES)
    action_idx = vector_columns(features[ACTION].get("names"), ACTION, ACTION_NAMES)
    image_key = _image_key(features, cfg.image_key)
    new_repo_id = cfg.new_repo_id or f"{cfg.repo_id}_labelled"

    source = LeRobotDataset(cfg.repo_id, root=root, video_backend=VIDEO_BACKEND)
    bounds = {
        int(ep["episode_index"]): (int(ep["dataset_from_index"]), int(ep["dataset_to_index"]))
        for ep in source.meta.episodes
    }
    tasks = {int(ep["episode_index"]): " | ".join(map(str, ep["tasks"])) for ep in source.meta.episodes}
    goals = _episode_goals(cfg, tasks)

    try:
        return _write(cfg, source, bounds, goals, image_key, state_idx, action_idx, new_repo_id, progress)
    except BaseException:
        # The folder did not exist before this run: a half-labelled copy goes, so that the same command can
        # run again (the source is untouched either way).
        shutil.rmtree(new_root, ignore_errors=True)
        raise


def _write(
    cfg: LabelConfig,
    source,
    bounds: dict[int, tuple[int, int]],
    goals: dict[int, Goal],
    image_key: str,
    state_idx: list[int],
    action_idx: list[int],
    new_repo_id: str,
    progress: bool,
) -> LabelSummary:
    from tqdm import tqdm

    new_root = Path(cfg.new_root)
    summary = LabelSummary(root=new_root, repo_id=new_repo_id)
    total = sum(b - a for a, b in bounds.values())
    with (
        DoughRecorder.create(
            new_repo_id,
            new_root,
            fps=int(source.fps),
            use_videos=cfg.use_videos,
            resume=False,
            robot_type=source.meta.robot_type,
        ) as rec,
        tqdm(total=total, desc="label", unit="frame", disable=not progress) as bar,
    ):
        for episode, (start, stop) in sorted(bounds.items()):
            if stop <= start:
                logger.warning("episode %d holds no frame: skipped", episode)
                continue
            goal = goals[episode]
            meta = {"labelled_from": cfg.repo_id, "source_episode": episode, "goal": goal.spec}
            previous = None  # (image, state, action) of s_t, written once s_{t+1} gives its reward
            for index in range(start, stop):
                image, state, action = _frame(source, index, image_key, state_idx, action_idx)
                iou = float(compute_reward(image, goal.relief).iou)
                if previous is None:
                    meta["goal_x_offset"] = goal.x_offset
                    rec.start_episode(goal.name, goal.relief, cfg.source, meta=meta, initial_iou=iou)
                    summary.first_iou.append(iou)
                else:
                    prev_image, prev_state, prev_action = previous
                    rec.add_transition(prev_image, prev_state, prev_action, reward=iou)
                    summary.transitions += 1
                previous = (image, state, action)
                bar.update(1)
            rec.end_episode(image, state, iou)  # the last frame is s_T; its action's outcome is unknown
            summary.episodes += 1
            summary.last_iou.append(iou)
            summary.goals[goal.name] = summary.goals.get(goal.name, 0) + 1
    return summary


def _frame(
    source, index: int, image_key: str, state_idx: list[int], action_idx: list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image, state, action) of one source frame, checked: a bad value names its episode and frame."""
    item = source[index]
    try:
        state = as_action(np.asarray(item[OBS_STATE])[state_idx], name=OBS_STATE, in_range=True)
        action = as_action(np.asarray(item[ACTION])[action_idx], name=ACTION, in_range=True)
    except InvalidActionError as err:
        where = f"episode {int(item['episode_index'])}, frame {int(item['frame_index'])}"
        raise DoughUserError(f"{where}: {err}") from None
    return _uint8_image(item[image_key]), state.astype(np.float32), action.astype(np.float32)


def label(cfg: LabelConfig) -> None:
    """The ``lerobot-dough label`` command: label, then print the summary."""
    summary = label_dataset(cfg)
    for line in summary.lines():
        print(line)
