"""Held-out variants of the 8 evaluation tasks and the evaluation splits (docs/tasks.md, "Held-out variants").

The practice episodes of D_src (``dataset.practice``) shift a task's whole scene sideways by at most
``PRACTICE_MAX_SHIFT`` and jitter the gripper's start height by at most ``PRACTICE_MAX_LIFT``; the dough's size
and the goal's offset from the dough never change. A held-out variant is a task whose start state lies outside
that: the scene shifted further (``left`` / ``right``), the gripper started higher or lower (``high`` /
``low``), the goal placed at another distance from the dough (``goal``: a shorter carry), or the dough wider or
narrower at the same area (``wide`` / ``narrow``). Its reference script is the task's, moved with the scene
(and the carry's target with the goal), so every consumer of an :class:`EvalTask` (``DoughEnv(task=...)``, the
oracle, the ``scripted`` source, renders, GIFs) runs it unchanged.

A variant's id is ``<task_id>@<split>_<kind>``, e.g. ``place_r@test_left``. Two splits: ``dev`` (for choosing
settings) and ``test`` (locked: the final tables only). Each is the 8 practised tasks plus its own 32 held-out
variants (other magnitudes per split), and its own start-state seed base (:data:`SPLIT_SEEDS`). Everything here is
a fixed table: no random draw, so the variants are the same on every machine.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lerobot_dough.constants import ABS_ACTION_HIGH, ABS_ACTION_LOW, TABLE_ROW_FRACTION
from lerobot_dough.envs.tasks import EVAL_TASKS, Action, EvalTask
from lerobot_dough.sim.layout import DoughLayout, DoughPiece

#: The evaluation splits: ``dev`` for tuning, ``test`` locked for the final tables.
SPLITS: tuple[str, ...] = ("dev", "test")
#: The task sets of a split: the 8 practised tasks (exact start states) or the split's held-out variants.
TASK_SETS: tuple[str, ...] = ("practised", "heldout")
#: Start-state seed base of each split (attempt a of the i-th task: base + 1000 a + i; held-out variants from
#: base + HELDOUT_SEED_OFFSET). dev is the base the presets' settings were tuned on; test lies far from every
#: collection, training and development seed.
SPLIT_SEEDS: dict[str, int] = {"dev": 1_000_000, "test": 5_000_000}
#: Offset of the held-out variants' seeds from the split's base, so that no seed is shared with the practised set.
HELDOUT_SEED_OFFSET: int = 100
#: Separates a task id from its variant (``place_r@test_left``).
VARIANT_SEPARATOR = "@"


@dataclass(frozen=True)
class Variant:
    """How a held-out variant changes its task's start state (and the script with it)."""

    kind: str  #: left | right | high | low | goal | wide | narrow, or two joined by ``_`` (``left_high``)
    shift: float = 0.0  #: sideways shift of the whole scene: dough, gripper, goal and script
    lift: float = 0.0  #: change of the gripper's start y (normalised image height; negative = higher)
    goal_delta: float = 0.0  #: goal offset moved against the dough; the script's carry target moves with it
    width_scale: float = (
        1.0  #: each piece's width scaled about its centre, its height by the inverse (same area)
    )


#: Index of the first script action that carries dough to the goal (moved by ``goal_delta``).
_CARRY_FROM: dict[str, int] = {"place_r": 3, "place_l": 3}


def _v(kind: str, **kw: float) -> Variant:
    return Variant(kind, **kw)


#: The held-out variants per split and task: 4 each, every one outside the practice distribution (|shift| >
#: 0.08, |lift| > 0.04, a goal offset relative to the dough, or a dough size the practice never draws). The test
#: split's magnitudes are larger than the development split's where the image allows it.
_VARIANTS: dict[str, dict[str, tuple[Variant, ...]]] = {
    "dev": {
        "place_r": (_v("left", shift=-0.11), _v("goal", goal_delta=-0.08), _v("high", lift=-0.08), _v("low", lift=0.06)),
        "place_l": (_v("right", shift=0.11), _v("goal", goal_delta=0.08), _v("high", lift=-0.08), _v("low", lift=0.06)),
        "dent": (_v("left", shift=-0.11), _v("right", shift=0.11), _v("high", lift=-0.08), _v("narrow", width_scale=0.9)),
        "cut": (_v("left", shift=-0.12), _v("right", shift=0.12), _v("high", lift=-0.08), _v("narrow", width_scale=0.92)),
        "smooth": (_v("left", shift=-0.11), _v("right", shift=0.11), _v("high", lift=-0.08), _v("wide", width_scale=1.1)),
        "push": (_v("left", shift=-0.11), _v("right", shift=0.11), _v("high", lift=-0.08), _v("wide", width_scale=1.06)),
        "merge": (_v("left", shift=-0.11), _v("right", shift=0.11), _v("high", lift=-0.08), _v("left_high", shift=-0.1, lift=-0.07)),
        "snail": (_v("left", shift=-0.11), _v("right", shift=0.11), _v("high", lift=-0.08), _v("narrow", width_scale=0.92)),
    },
    "test": {
        "place_r": (_v("left", shift=-0.14), _v("goal", goal_delta=-0.11), _v("high", lift=-0.11), _v("low", lift=0.07)),
        "place_l": (_v("right", shift=0.14), _v("goal", goal_delta=0.11), _v("high", lift=-0.11), _v("low", lift=0.07)),
        "dent": (_v("left", shift=-0.15), _v("right", shift=0.15), _v("high", lift=-0.11), _v("narrow", width_scale=0.85)),
        "cut": (_v("left", shift=-0.13), _v("right", shift=0.13), _v("high", lift=-0.11), _v("narrow", width_scale=0.88)),
        "smooth": (_v("left", shift=-0.15), _v("right", shift=0.15), _v("high", lift=-0.11), _v("narrow", width_scale=0.9)),
        "push": (_v("left", shift=-0.15), _v("right", shift=0.15), _v("high", lift=-0.11), _v("wide", width_scale=1.1)),
        "merge": (_v("left", shift=-0.13), _v("right", shift=0.13), _v("high", lift=-0.1), _v("right_high", shift=0.12, lift=-0.09)),
        "snail": (_v("left", shift=-0.15), _v("right", shift=0.15), _v("high", lift=-0.11), _v("narrow", width_scale=0.9)),
    },
}  # fmt: skip


def _scaled(piece: DoughPiece, scale: float, shift: float) -> DoughPiece:
    pts = piece.points.copy()
    centre = 0.5 * (pts[:, 0].min() + pts[:, 0].max())
    pts[:, 0] = centre + (pts[:, 0] - centre) * scale + shift
    pts[:, 1] = TABLE_ROW_FRACTION - (TABLE_ROW_FRACTION - pts[:, 1]) / scale
    return DoughPiece.from_points(pts)


def _clip(action: np.ndarray) -> Action:
    a = np.clip(action, ABS_ACTION_LOW.astype(np.float64), ABS_ACTION_HIGH.astype(np.float64))
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def apply_variant(task: EvalTask, split: str, variant: Variant) -> EvalTask:
    """``task`` changed by ``variant``: the held-out task ``<task_id>@<split>_<kind>``."""
    layout = DoughLayout.of(*(_scaled(p, variant.width_scale, variant.shift) for p in task.layout.pieces))
    gripper = np.asarray(task.gripper, dtype=np.float64) + np.array([variant.shift, variant.lift, 0.0, 0.0])
    carry_from = _CARRY_FROM.get(task.task_id, len(task.script))
    script = []
    for k, step in enumerate(task.script):
        action = np.asarray(step, dtype=np.float64).copy()
        action[0] += variant.shift + (variant.goal_delta if k >= carry_from else 0.0)
        # A taller or flatter dough: the script presses to the same fraction of its height.
        action[1] = TABLE_ROW_FRACTION - (TABLE_ROW_FRACTION - action[1]) / variant.width_scale
        script.append(_clip(action))
    return replace(
        task,
        task_id=f"{task.task_id}{VARIANT_SEPARATOR}{split}_{variant.kind}",
        title=f"{task.title} ({split}: {variant.kind})",
        layout=layout,
        gripper=_clip(gripper),
        goal_offset=task.goal_offset + variant.shift + variant.goal_delta,
        description=f"{task.description} Held-out variant ({split} split): {describe(variant)}.",
        script=tuple(script),
    )


def describe(variant: Variant) -> str:
    """What a variant changes, in words (docs/tasks.md's table)."""
    parts = []
    if variant.shift:
        parts.append(f"scene shifted {variant.shift:+.2f}")
    if variant.lift:
        parts.append(f"gripper start {'higher' if variant.lift < 0 else 'lower'} by {abs(variant.lift):.2f}")
    if variant.goal_delta:
        parts.append(f"goal moved {variant.goal_delta:+.2f} against the dough")
    if variant.width_scale != 1.0:
        parts.append(f"dough {variant.width_scale:.2f} x as wide, 1/{variant.width_scale:.2f} as high")
    return ", ".join(parts)


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown evaluation split {split!r}; choose one of {SPLITS}")


_CACHE: dict[str, dict[str, EvalTask]] = {}


def heldout_tasks(split: str) -> dict[str, EvalTask]:
    """The held-out variants of ``split``, keyed by id, in the order of Table 6.2 (built on first use)."""
    _check_split(split)
    if split not in _CACHE:
        _CACHE[split] = {
            v.task_id: v
            for task_id, task in EVAL_TASKS.items()
            for v in (apply_variant(task, split, var) for var in _VARIANTS[split][task_id])
        }
    return dict(_CACHE[split])


def variants_of(split: str) -> dict[str, tuple[Variant, ...]]:
    """The :class:`Variant` table of ``split`` (task id -> its variants)."""
    _check_split(split)
    return dict(_VARIANTS[split])


def split_tasks(split: str, task_set: str) -> dict[str, EvalTask]:
    """The tasks of one task set of a split: the 8 practised tasks, or the split's held-out variants."""
    _check_split(split)
    if task_set not in TASK_SETS:
        raise ValueError(f"unknown task set {task_set!r}; choose one of {TASK_SETS}")
    return dict(EVAL_TASKS) if task_set == "practised" else heldout_tasks(split)


def base_task(task_id: str) -> str:
    """The evaluation task a (variant) id belongs to: ``place_r@test_left`` -> ``place_r``."""
    return task_id.split(VARIANT_SEPARATOR, 1)[0]


def is_variant_id(task_id: str) -> bool:
    """Whether ``task_id`` names a held-out variant of a split."""
    if VARIANT_SEPARATOR not in task_id:
        return False
    split = task_id.split(VARIANT_SEPARATOR, 1)[1].split("_", 1)[0]
    return split in SPLITS and task_id in heldout_tasks(split)


def is_task_id(task_id: str) -> bool:
    """Whether ``task_id`` is an evaluation task or a held-out variant of one."""
    return task_id in EVAL_TASKS or is_variant_id(task_id)


def get_task(task_id: str) -> EvalTask:
    """The :class:`EvalTask` of an evaluation task id or a held-out variant id."""
    if task_id in EVAL_TASKS:
        return EVAL_TASKS[task_id]
    if is_variant_id(task_id):
        return heldout_tasks(task_id.split(VARIANT_SEPARATOR, 1)[1].split("_", 1)[0])[task_id]
    raise ValueError(
        f"unknown evaluation task {task_id!r}; choose one of {tuple(EVAL_TASKS)} or a held-out variant "
        f"<task>{VARIANT_SEPARATOR}<split>_<kind> of the splits {SPLITS} (e.g. {next(iter(heldout_tasks('test')))})"
    )
