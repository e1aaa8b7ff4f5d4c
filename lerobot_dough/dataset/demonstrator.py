"""A scripted demonstrator that plays the dough game like a (fallible) person.

It sees only what a player sees: the image-derived dough mask (``lerobot_dough.reward.dough_mask``), the goal
outline, its own gripper and the running score (the IoU the game shows, itself computed from the image and the
goal). Each decision compares the dough's relief with the goal's, column by column, and picks the first
manipulation of a fixed priority list that applies, executed as a few absolute actions (move above, descend,
act, lift):

1. ``carry``: a dough part sits far off its goal part and fits between the open fingers: grip it, lift it, carry
   it over and put it down (the score stays near 0 while it is in the air);
2. ``align``: a dough part sits off its goal part (every new goal appears at a random x offset): push it sideways
   from behind with the closed fingertips (the whole dough while the numbers of parts differ);
3. ``cut``: dough bridges a gap of the goal (``split``): press the closed fingertips through it to the table;
4. ``trim``: dough sticks out beyond the goal's footprint: push that side in;
5. ``press``: dough is higher than the goal (a block's top for ``dent``, the slab for ``smooth``): press it down
   to the goal height (keyframe "dent"), with the turned gripper (one wide, flat tool) where the goal is flat;
6. ``squeeze``: dough is lower than the goal over a part: squeeze that part from both sides with the open
   gripper, which pushes it up and narrower (keyframe "grip"); where the part is already as narrow as its goal
   part or too wide to grip (``snail``'s slab), squeeze the dough around the goal's mound there (the shell) to
   the mound's width instead.

People are not perfect or patient: a per-session :class:`PlayerProfile` sets the click noise, how often a random
action is tried, how far one push dares to go (far goals take several pushes, so the score stays near 0 for a
while after a goal switch, as in thesis Fig. 5.2), a few exploratory moves over a new goal the dough does not
touch yet, the smallest error worth fixing, the score that satisfies the player (a bar that drops as the effort
on one goal grows, down to ``MIN_BAR``) and how many actions without a new best score they tolerate before
pressing "Next goal" anyway.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from lerobot_dough.constants import ABS_ACTION_HIGH, ABS_ACTION_LOW, TABLE_ROW_FRACTION
from lerobot_dough.reward import dough_mask, relief_from_mask, resample_goal
from lerobot_dough.sim.config import CellConfig

#: The gripper geometry as the camera shows it comes from the simulated cell's one definition.
_CELL = CellConfig()

#: Height (image y) at which the gripper travels above the dough.
SAFE_Y: float = 0.3
#: How far below the table line a press/cut may reach (the table stops the fingers anyway).
TABLE_Y: float = TABLE_ROW_FRACTION - 0.01
#: Fingertip height of a sideways push: on the table (the fingertips are taller than the dough), so that the
#: whole side moves instead of the dough tilting over a film left under the tips.
PUSH_Y: float = TABLE_Y
#: Half the image width of the closed fingertips (the blade a player sees; the cell's default geometry): a
#: push's leading face and a cut's edges are this far from the commanded x.
BLADE_HALF_WIDTH: float = _CELL.blade_width / 2.0 / _CELL.fov_width
#: Half the image width of the turned gripper (gamma = +-1: both finger groups as one wide, flat tool).
WIDE_HALF_WIDTH: float = _CELL.finger_depth / 2.0 / _CELL.fov_width
#: A goal whose height varies by less than this under the wide tool is flat there: press it with the wide tool.
FLAT: float = 0.01
#: Opening ``d = 1`` spreads the fingertips' inner faces this far apart (fraction of the image width).
OPENING_WIDTH: float = _CELL.max_opening / _CELL.fov_width
#: Parts at least this far off their goal part are carried (gripped, lifted, put down) rather than pushed.
CARRY_FROM: float = 0.08
#: How much narrower than the part the gripper closes to hold it (enough to lift, little squeezing).
GRIP_BITE: float = 0.05
#: How far beyond a goal mound's half-height width the fingers come down to squeeze dough up into it.
RAISE_GATHER: float = 0.08
#: Height the gripper lifts a carried part to.
LIFT_Y: float = 0.55
#: Clearance between the dough and a fingertip that comes down beside it.
CLEARANCE: float = 0.02
#: Relief below this (fraction of the image height) counts as "no dough / no goal" in a column.
EMPTY: float = 0.01
#: Dough lower than this is a film or crumb, not a part worth pushing.
SOLID: float = 0.03
#: Scores below this mean the dough has not reached the (new) goal yet: no reason to give up.
NEAR_ZERO: float = 0.05
#: Warm-up moves take at most 1 / WARMUP_SHARE of a goal's step limit (6-21 moves suit the thesis game's 100).
WARMUP_SHARE: int = 5
#: However long a goal takes, the player's bar does not drop below this score.
MIN_BAR: float = 0.6
#: A stuck player settles for a score this close to the best one seen for the goal.
SETTLE_MARGIN: float = 0.02
#: ... if that best is at most this far below the score the player hoped for.
SETTLE_BELOW_SATISFIED: float = 0.15
#: The gripper hangs "over the spot" when it is at most this far from it sideways (a click's error) ...
SHORTCUT_X: float = 0.02
#: ... and at least this far above the dough's top there (room for the fingertips to come down).
SHORTCUT_ABOVE: float = 0.05
#: Where a two-move carry (``PlayerProfile.carry_hops``) stops on the way, as a share of the distance.
HOP_SHARE: tuple[float, float] = (0.3, 0.7)


@dataclass(frozen=True)
class PlayerProfile:
    """How one simulated player plays: noise, curiosity, caution, standards and patience."""

    click_noise: float  # std of the x/y click error (normalised image units)
    random_action_prob: float  # chance of an exploratory random action instead of the plan
    push_reach: float  # the longest sideways push dared in one go (normalised image widths)
    tolerance: float  # the smallest offset / height error the player bothers to fix
    press_depth: float  # how far below the goal's top the player presses (negative: stops above it)
    satisfied_iou: float  # "Next goal" once the running score reaches this (at first; see ``bar_decay``)
    patience: int  # ... or after this many actions without a new best score
    #: How fast the hoped-for score drops per action spent on a goal (people lower their bar as the effort grows;
    #: never below ``MIN_BAR``).
    bar_decay: float = 0.0
    #: Exploratory moves right after a goal switch while the dough does not overlap the new goal: the player
    #: first moves the gripper over the goal and tries orientation and opening, touching nothing (near-0 scores).
    warmup_moves: int = 0
    #: Whether the player comes straight down when the gripper already hangs over the spot a manipulation starts
    #: at, instead of first lifting it to the travel height (``SAFE_Y``). Half of the practice episodes
    #: (``lerobot_dough.dataset.practice``); the game's players lift first.
    shortcuts: bool = False
    #: Moves the player carries lifted dough over in: 1 = straight to the goal; 2 = it stops once on the way, at
    #: a random share (``HOP_SHARE``) of the distance, and goes on from there. Half of the practice
    #: episodes: a policy that stops short then meets states the data holds, with the move that goes on.
    carry_hops: int = 1

    @classmethod
    def sample(cls, rng: np.random.Generator, step_limit: int | None = None) -> PlayerProfile:
        """A random player. ``step_limit`` (actions per goal) caps the warm-up moves: people explore a new goal
        for a share of the time they have, and 6-21 moves would fill a short episode with hovering."""
        profile = cls._sample(rng)
        if step_limit is not None:
            profile = replace(profile, warmup_moves=min(profile.warmup_moves, step_limit // WARMUP_SHARE))
        return profile

    @classmethod
    def _sample(cls, rng: np.random.Generator) -> PlayerProfile:
        return cls(
            click_noise=float(rng.uniform(0.003, 0.015)),
            random_action_prob=float(rng.uniform(0.0, 0.06)),
            push_reach=float(rng.uniform(0.025, 0.07)),
            tolerance=float(rng.uniform(0.005, 0.015)),
            press_depth=float(rng.uniform(-0.01, 0.005)),
            satisfied_iou=float(rng.uniform(0.62, 0.9)),
            patience=int(rng.integers(30, 70)),
            warmup_moves=int(rng.integers(6, 21)),
            bar_decay=float(rng.uniform(0.001, 0.005)),
        )


@dataclass
class PlannedAction:
    action: np.ndarray
    keyframe: bool = False


def _runs(mask: np.ndarray, min_gap: int = 0) -> list[tuple[int, int]]:
    """Half-open index runs where ``mask`` is True; runs separated by <= ``min_gap`` False entries merge."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    runs = list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
    merged: list[tuple[int, int]] = []
    for a, b in runs:
        if merged and a - merged[-1][1] <= min_gap:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


@dataclass
class Scene:
    """What the player compares: the dough's and the goal's relief per image column."""

    relief: np.ndarray  # dough height above the table per column (fraction of the image height)
    goal: np.ndarray  # goal height per column, resampled to the image width

    @property
    def width(self) -> int:
        return len(self.relief)

    def x(self, column: float) -> float:
        """Normalised image x of a (fractional) column index's centre."""
        return (column + 0.5) / self.width

    def dough_parts(self) -> list[tuple[int, int]]:
        # Crumbs and flat films are ignored: they hardly change the score, and pushing them does not move the
        # dough. A part must hold a tenth of the dough.
        runs = _runs(self.relief > SOLID, min_gap=1)
        areas = [float(self.relief[a:b].sum()) for a, b in runs]
        return [
            r for r, area in zip(runs, areas, strict=True) if area >= 0.1 * sum(areas) and r[1] - r[0] > 2
        ]

    def goal_parts(self) -> list[tuple[int, int]]:
        return _runs(self.goal > EMPTY)

    def part_pairs(self) -> list[tuple[tuple[int, int], tuple[int, int]]]:
        """(dough part, goal part) pairs from left to right; the whole dough and goal while their numbers differ."""
        dough, goal = self.dough_parts(), self.goal_parts()
        if len(dough) == len(goal):
            return list(zip(dough, goal, strict=True))
        return [((dough[0][0], dough[-1][1]), (goal[0][0], goal[-1][1]))]

    def centroid(self, relief: np.ndarray, part: tuple[int, int]) -> float:
        """Area-weighted centre column of ``relief`` over ``part``."""
        a, b = part
        weights = relief[a:b]
        return float(a + np.average(np.arange(b - a), weights=weights)) if weights.sum() > 0 else (a + b) / 2

    def shift(self, dough_part: tuple[int, int], goal_part: tuple[int, int]) -> float:
        """How far the goal part's centre lies right of the dough part's (normalised image widths)."""
        return (self.centroid(self.goal, goal_part) - self.centroid(self.relief, dough_part)) / self.width


class ScriptedDemonstrator:
    """Chooses the next manipulation from the current image and goal; yields absolute actions.

    Call :meth:`reset` at every goal switch, :meth:`next_action` for every action and :meth:`wants_next_goal`
    with the running score after it.
    """

    def __init__(self, profile: PlayerProfile, rng: np.random.Generator):
        self.profile = profile
        self.rng = rng
        self._queue: list[PlannedAction] = []
        self._best = -1.0
        self._since_best = 0
        self._score = 0.0
        self._actions = 0
        # Like a person, the player stops repeating a manipulation that did not raise the best score and tries
        # the next one on the list, until some manipulation helps again.
        self._current: str | None = None
        self._improved = False
        self._stale: set[str] = set()
        self._warmup_left = profile.warmup_moves
        #: The heuristics in priority order: the first that returns a plan is executed.
        self.heuristics: tuple[Callable[[Scene], list[PlannedAction] | None], ...] = (
            self._carry,
            self._align,
            self._cut,
            self._trim,
            self._press,
            self._squeeze,
        )

    def reset(self) -> None:
        """Forget the current plan and score history (new goal)."""
        self._queue.clear()
        self._best, self._since_best, self._score = -1.0, 0, 0.0
        self._actions = 0
        self._current, self._improved = None, False
        self._stale.clear()
        self._warmup_left = self.profile.warmup_moves

    @property
    def bar(self) -> float:
        """The score the player would be content with now: ``satisfied_iou``, lowered with the effort spent."""
        lowered = self.profile.satisfied_iou - self.profile.bar_decay * self._actions
        return max(min(MIN_BAR, self.profile.satisfied_iou), lowered)

    def wants_next_goal(self, score: float) -> bool:
        """Whether the player presses "Next goal" now: satisfied, or no new best score for too long."""
        self._score = score
        if score > self._best + 1e-3:
            self._best, self._since_best = score, 0
            self._improved = True
            self._stale.clear()
        elif score >= NEAR_ZERO:  # while the dough is still on its way to the goal, pushing on is progress
            self._since_best += 1
        self._actions += 1
        if score >= self.bar:
            return True
        # Stuck for a while with a fair best score: settle for the score once it is back near that best one.
        # Give up after ``patience`` actions without a new best anyway.
        fair = self._best >= self.bar - SETTLE_BELOW_SATISFIED
        settle = (
            fair and self._since_best >= self.profile.patience // 2 and score >= self._best - SETTLE_MARGIN
        )
        return settle or self._since_best >= self.profile.patience

    def next_action(self, image: np.ndarray, goal: np.ndarray, gripper: np.ndarray) -> PlannedAction:
        if not self._queue:
            self._queue = self._plan(image, goal)
            if self.profile.shortcuts and self._over_the_spot(image, gripper):
                self._queue.pop(0)
        planned = self._queue.pop(0)
        planned.action = self._noisy(planned.action)
        return planned

    def _over_the_spot(self, image: np.ndarray, gripper: np.ndarray) -> bool:
        """Whether the plan's first action only lifts the gripper to the travel height above where it already
        hangs, clear of the dough: then the next action (the descent) can follow at once."""
        if len(self._queue) < 2:
            return False
        first, then = self._queue[0].action, self._queue[1].action
        gripper = np.asarray(gripper, dtype=np.float64)
        if first[1] != SAFE_Y or then[0] != first[0] or then[1] <= SAFE_Y or gripper[1] <= SAFE_Y:
            return False
        if abs(float(gripper[0]) - float(first[0])) > SHORTCUT_X:
            return False
        relief = relief_from_mask(dough_mask(image))
        column = int(np.clip(round(float(gripper[0]) * len(relief) - 0.5), 0, len(relief) - 1))
        top = TABLE_ROW_FRACTION - float(relief[column])  # image y of the dough's top below the gripper
        return float(gripper[1]) <= top - SHORTCUT_ABOVE

    # -- planning --------------------------------------------------------------------------------------------

    def _plan(self, image: np.ndarray, goal: np.ndarray) -> list[PlannedAction]:
        if self.rng.random() < self.profile.random_action_prob:
            return [PlannedAction(self._random_action())]
        relief = relief_from_mask(dough_mask(image))
        scene = Scene(relief, resample_goal(np.asarray(goal, dtype=np.float32), len(relief)))
        if not scene.dough_parts() or not scene.goal_parts():
            return [PlannedAction(self._random_action())]
        if self._warmup_left > 0:
            self._warmup_left -= 1
            if not np.any((scene.relief > EMPTY) & (scene.goal > EMPTY)):
                return [PlannedAction(self._warmup_move(scene))]
            self._warmup_left = 0  # the dough already overlaps the goal: straight to work
        if self._current is not None and not self._improved and self._score >= NEAR_ZERO:
            self._stale.add(self._current)
        self._improved = False
        for _ in range(2):  # a second round once every applicable manipulation has gone stale
            for heuristic in self.heuristics:
                name = heuristic.__name__
                plan = None if name in self._stale else heuristic(scene)
                if plan:
                    self._current = name
                    return plan
            self._stale.clear()
        # Nothing worth fixing (within the player's tolerance): a small touch-up press at the worst column.
        self._current = None
        return self._press(scene, force=True) or [PlannedAction(self._random_action())]

    def _cut(self, scene: Scene) -> list[PlannedAction] | None:
        """Dough bridging a gap between goal parts: cut through it at the gap's centre."""
        goal_parts = scene.goal_parts()
        gaps = [(goal_parts[i][1], goal_parts[i + 1][0]) for i in range(len(goal_parts) - 1)]
        bridged = [(a, b) for a, b in gaps if (scene.relief[a:b] > EMPTY).mean() > 0.5]
        if not bridged:
            return None
        a, b = max(bridged, key=lambda g: g[1] - g[0])
        return self._press_at(scene.x((a + b - 1) / 2), TABLE_Y)

    def _align(self, scene: Scene) -> list[PlannedAction] | None:
        """Push the dough part that sits furthest off its goal part toward it (the whole dough if the numbers of
        parts differ), at most ``push_reach`` per push."""
        pairs = scene.part_pairs()
        shifts = [scene.shift(d, g) for d, g in pairs]
        for k in np.argsort(-np.abs(shifts)):
            if abs(shifts[k]) <= max(self.profile.tolerance, 1.5 / scene.width):
                return None
            a, b = pairs[k][0]
            plan = self._push_part(scene.x(a - 0.5), scene.x(b - 0.5), shifts[k])
            if plan:
                return plan
        return None

    def _carry(self, scene: Scene) -> list[PlannedAction] | None:
        """A dough part far (``CARRY_FROM``) from its goal part and narrower than the open gripper: grip it, lift
        it, carry it over and put it down (pushing that far piles the dough up against the fingertips). The
        score stays near 0 on the way: the lifted dough is above the goal."""
        candidates = []
        for d, g in scene.part_pairs():
            shift = scene.shift(d, g)
            width = (d[1] - d[0]) / scene.width
            if abs(shift) >= CARRY_FROM and width < OPENING_WIDTH:
                candidates.append((abs(shift), shift, width, d))
        if not candidates:
            return None
        _, shift, width, (a, b) = max(candidates)
        x = scene.x((a + b - 1) / 2)
        open_d = min(1.0, (width + 2 * CLEARANCE) / OPENING_WIDTH)
        closed_d = max(0.0, (width - GRIP_BITE) / OPENING_WIDTH)
        y, to = TABLE_Y, x + shift
        hops = [x + shift * float(self.rng.uniform(*HOP_SHARE))] if self.profile.carry_hops == 2 else []
        return [
            *_close_on(x, y, open_d, closed_d),
            PlannedAction(np.array([x, LIFT_Y, 0.0, closed_d])),
            *(PlannedAction(np.array([hop, LIFT_Y, 0.0, closed_d])) for hop in hops),
            PlannedAction(np.array([to, LIFT_Y, 0.0, closed_d])),
            PlannedAction(np.array([to, y, 0.0, closed_d])),
            PlannedAction(np.array([to, y, 0.0, open_d])),
            PlannedAction(np.array([to, SAFE_Y, 0.0, open_d])),
        ]

    def _trim(self, scene: Scene) -> list[PlannedAction] | None:
        """Dough beyond the outer ends of the goal: push the worse side in to the goal's edge."""
        dough, goal = scene.dough_parts(), scene.goal_parts()
        left_over = goal[0][0] - dough[0][0]  # columns of dough left of the goal
        right_over = dough[-1][1] - goal[-1][1]
        over = max(left_over, right_over)
        if over / scene.width <= max(self.profile.tolerance, 2.5 / scene.width):
            return None
        # No room beside the dough at the image border: the blade would come down on the dough and plough it.
        room = 2 * BLADE_HALF_WIDTH + CLEARANCE
        if left_over >= right_over:
            edge = scene.x(dough[0][0] - 0.5)
            if edge < room:
                return None
            return self._push_part(edge, edge, scene.x(goal[0][0] - 0.5) - edge)
        edge = scene.x(dough[-1][1] - 0.5)
        if edge > 1.0 - room:
            return None
        return self._push_part(edge, edge, scene.x(goal[-1][1] - 0.5) - edge)

    def _press(self, scene: Scene, force: bool = False) -> list[PlannedAction] | None:
        """Dough higher than the goal: press the blade down to the goal's height where the excess is largest."""
        blade = max(1, round(2 * BLADE_HALF_WIDTH * scene.width))
        # Beyond the goal's footprint trimming (a push) is the right move, so only excess over the goal counts.
        excess = np.where(scene.goal > EMPTY, np.clip(scene.relief - scene.goal, 0.0, None), 0.0)
        excess = np.convolve(excess, np.ones(blade) / blade, mode="same")
        c = int(np.argmax(excess))
        if excess[c] <= (0.0 if force else self.profile.tolerance):
            return None
        # Where the goal is flat under it, the turned (wide) tool levels the top instead of denting it.
        wide = max(1, round(2 * WIDE_HALF_WIDTH * scene.width))
        wlo, whi = max(0, c - wide // 2), min(scene.width, c + wide // 2 + 1)
        under = scene.goal[wlo:whi]
        if under.min() > EMPTY and float(under.max() - under.min()) < FLAT:
            return self._press_at(
                scene.x(c), TABLE_ROW_FRACTION - float(under.max()) + self.profile.press_depth, gamma=1.0
            )
        lo, hi = max(0, c - blade // 2), min(scene.width, c + blade // 2 + 1)
        target = float(scene.goal[lo:hi].max())  # do not dig below the goal anywhere under the blade
        return self._press_at(scene.x(c), TABLE_ROW_FRACTION - target + self.profile.press_depth)

    def _squeeze(self, scene: Scene) -> list[PlannedAction] | None:
        """Dough lower than the goal: squeeze the part around the deficit to the goal part's width."""
        deficit = np.clip(scene.goal - scene.relief, 0.0, None)
        c = int(np.argmax(deficit))
        if deficit[c] <= self.profile.tolerance:
            return None
        part = next(((a, b) for a, b in scene.dough_parts() if a <= c < b), None)
        goal_part = next(((a, b) for a, b in scene.goal_parts() if a <= c < b), None)
        if part is None or goal_part is None:
            return None
        outer = (part[1] - part[0]) / scene.width + 2 * CLEARANCE
        inner = (goal_part[1] - goal_part[0]) / scene.width
        if inner >= outer - 2 * CLEARANCE or outer > OPENING_WIDTH:
            # The part is already as narrow as the goal part, or too wide to grip: raise the goal's mound
            # there instead (snail's shell on its wide, low foot).
            return self._raise(scene, c)
        centre = scene.x((part[0] + part[1] - 1) / 2)
        return self._grip_at(centre, open_d=outer / OPENING_WIDTH, closed_d=inner / OPENING_WIDTH)

    def _raise(self, scene: Scene, c: int) -> list[PlannedAction] | None:
        """The goal rises into a mound over part of a wider dough: squeeze the dough around column ``c`` from
        both sides, ``RAISE_GATHER`` beyond the mound's width at half its height, to that width: the fingers
        press the dough beside the mound down and push it up into the mound."""
        level = 0.5 * float(scene.goal[c])
        a, b = next(r for r in _runs(scene.goal >= level) if r[0] <= c < r[1])
        width = (b - a) / scene.width
        outer = min(OPENING_WIDTH, width + 2 * RAISE_GATHER)
        if outer - width < 2 * CLEARANCE:
            return None  # the mound is nearly as wide as the open gripper: nothing to gather
        centre = scene.x((a + b - 1) / 2)
        return self._grip_at(centre, open_d=outer / OPENING_WIDTH, closed_d=width / OPENING_WIDTH)

    # -- manipulations ---------------------------------------------------------------------------------------

    def _push_part(self, left: float, right: float, shift: float) -> list[PlannedAction] | None:
        """Push the dough spanning ``[left, right]`` by ``shift`` (capped by the player's reach) from behind."""
        shift = float(np.clip(shift, -self.profile.push_reach, self.profile.push_reach))
        if shift > 0:
            start = left - BLADE_HALF_WIDTH - CLEARANCE
            end = left - BLADE_HALF_WIDTH + shift
        else:
            start = right + BLADE_HALF_WIDTH + CLEARANCE
            end = right + BLADE_HALF_WIDTH + shift
        # Against the image border there is no room behind the dough: come down on its edge and push as far.
        travel = end - start
        start = float(np.clip(start, BLADE_HALF_WIDTH, 1.0 - BLADE_HALF_WIDTH))
        end = start + travel
        return [
            PlannedAction(np.array([start, SAFE_Y, 0.0, 0.0])),
            PlannedAction(np.array([start, PUSH_Y, 0.0, 0.0])),
            PlannedAction(np.array([end, PUSH_Y, 0.0, 0.0])),
            PlannedAction(np.array([end, SAFE_Y, 0.0, 0.0])),
        ]

    def _press_at(self, x: float, y: float, gamma: float = 0.0) -> list[PlannedAction]:
        """Move above ``x``, press the closed fingertips down to ``y`` (a dent, or a cut at the table), lift."""
        return [
            PlannedAction(np.array([x, SAFE_Y, gamma, 0.0])),
            PlannedAction(np.array([x, min(y, TABLE_Y), gamma, 0.0]), keyframe=True),
            PlannedAction(np.array([x, SAFE_Y, gamma, 0.0])),
        ]

    def _grip_at(self, x: float, open_d: float, closed_d: float) -> list[PlannedAction]:
        """Open around the dough, close on it (a grip that pushes it up and narrower), open and lift."""
        y = TABLE_Y - 0.04
        return [
            *_close_on(x, y, open_d, closed_d),
            PlannedAction(np.array([x, y, 0.0, open_d])),
            PlannedAction(np.array([x, SAFE_Y, 0.0, open_d])),
        ]

    def _warmup_move(self, scene: Scene) -> np.ndarray:
        """Hover somewhere over the new goal (where there is no dough) with a tried-out orientation and opening."""
        rng = self.rng
        a, b = rng.choice(scene.goal_parts())
        return np.array(
            [
                scene.x(rng.uniform(a, b - 1)),
                rng.uniform(SAFE_Y, SAFE_Y + 0.15),
                rng.choice([-1.0, 0.0, 1.0]),
                rng.uniform(),
            ]
        )

    def _random_action(self) -> np.ndarray:
        rng = self.rng
        return np.array(
            [rng.uniform(0.1, 0.9), rng.uniform(SAFE_Y, TABLE_Y), rng.choice([-1.0, 0.0, 1.0]), rng.uniform()]
        )

    def _noisy(self, action: np.ndarray) -> np.ndarray:
        out = np.asarray(action, dtype=np.float64).copy()
        out[:2] += self.rng.normal(0.0, self.profile.click_noise, size=2)
        return np.clip(out, ABS_ACTION_LOW, ABS_ACTION_HIGH).astype(np.float32)


def _close_on(x: float, y: float, open_d: float, closed_d: float) -> list[PlannedAction]:
    """Come down open beside the dough at (x, y) and close on it (the grip keyframe)."""
    return [
        PlannedAction(np.array([x, SAFE_Y, 0.0, open_d])),
        PlannedAction(np.array([x, y, 0.0, open_d])),
        PlannedAction(np.array([x, y, 0.0, closed_d]), keyframe=True),
    ]
