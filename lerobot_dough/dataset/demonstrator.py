"""A scripted demonstrator that plays the dough game like a (fallible) person.

It sees only what a player sees: the image-derived dough mask (``lerobot_dough.reward.dough_mask``), the goal
relief and where its own gripper is. Each decision compares the dough's relief with the goal's, column by column,
and picks one manipulation, executed as a few absolute actions (move above, descend, act, lift):

- dough outside the goal's footprint beside it: push it toward the goal with the closed gripper;
- dough in a gap of the goal (``split``): cut it with the gripper turned edge-on (keyframe "cut");
- dough higher than the goal: press it down to the goal height (keyframe "dent");
- dough lower/narrower than the goal: squeeze it from the sides with the open gripper (keyframe "grip").

A per-session :class:`PlayerProfile` sets the noise on clicks, how often a random action is tried, the IoU that
satisfies the player and how long they keep trying without progress: this is what makes the data look human
(mixed quality, most episodes ending around IoU 0.6-0.85, a reset to low reward after every goal switch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_dough.constants import ABS_ACTION_HIGH, ABS_ACTION_LOW, TABLE_ROW_FRACTION
from lerobot_dough.reward import dough_mask, relief_from_mask

#: Height (image y) at which the gripper travels above the dough.
SAFE_Y: float = 0.3
#: How far below the table line a press/cut may reach (the table stops the fingers anyway).
TABLE_Y: float = TABLE_ROW_FRACTION - 0.01


@dataclass(frozen=True)
class PlayerProfile:
    """How one simulated player plays: noise, curiosity, satisfaction and patience."""

    click_noise: float  # std of the x/y click error (normalised image units)
    random_action_prob: float  # chance of an exploratory random action instead of the plan
    satisfied_iou: float  # "Next goal" once the running score reaches this
    patience: int  # ... or after this many steps without a new best score

    @classmethod
    def sample(cls, rng: np.random.Generator) -> PlayerProfile:
        return cls(
            click_noise=float(rng.uniform(0.005, 0.035)),
            random_action_prob=float(rng.uniform(0.03, 0.2)),
            satisfied_iou=float(rng.uniform(0.62, 0.88)),
            patience=int(rng.integers(8, 22)),
        )


@dataclass
class PlannedAction:
    action: np.ndarray
    keyframe: bool = False


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index runs where ``mask`` is True."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


class ScriptedDemonstrator:
    """Chooses the next manipulation from the current image and goal; yields absolute actions."""

    def __init__(self, profile: PlayerProfile, rng: np.random.Generator):
        self.profile = profile
        self.rng = rng
        self._queue: list[PlannedAction] = []

    def reset(self) -> None:
        """Forget the current plan (new goal)."""
        self._queue.clear()

    def next_action(self, image: np.ndarray, goal: np.ndarray, gripper: np.ndarray) -> PlannedAction:
        if not self._queue:
            self._queue = self._plan(image, goal, gripper)
        planned = self._queue.pop(0)
        planned.action = self._noisy(planned.action)
        return planned

    # -- planning --------------------------------------------------------------------------------------------

    def _plan(self, image: np.ndarray, goal: np.ndarray, gripper: np.ndarray) -> list[PlannedAction]:
        rng = self.rng
        if rng.random() < self.profile.random_action_prob:
            return [PlannedAction(self._random_action())]
        width = image.shape[1]
        relief = relief_from_mask(dough_mask(image))
        if len(goal) != width:
            goal = np.interp(np.linspace(0, len(goal) - 1, width), np.arange(len(goal)), goal).astype(
                np.float32
            )
        col = (np.arange(width) + 0.5) / width
        inside = goal > 0.01
        has_dough = relief > 0.01
        gx0, gx1 = np.flatnonzero(inside)[[0, -1]] if inside.any() else (0, width - 1)

        # Dough in a gap between goal parts (e.g. "split"): cut it.
        gaps = [(a, b) for a, b in _runs(~inside) if a > gx0 and b <= gx1 and has_dough[a:b].mean() > 0.5]
        if gaps:
            a, b = max(gaps, key=lambda r: r[1] - r[0])
            x = float(col[(a + b) // 2])
            return self._press(x, TABLE_Y, gamma=float(rng.choice([-1.0, 1.0])), gripper=gripper)
        # Dough beside the goal's footprint: push it toward the goal.
        outside = has_dough & ~inside
        if outside.sum() > 0.04 * width:
            left, right = outside[:gx0].sum(), outside[gx1 + 1 :].sum()
            if left >= right:
                start = float(col[np.flatnonzero(outside[:gx0])[0]]) - 0.04
                return self._push(start, float(col[gx0]) + 0.02, gripper)
            start = float(col[gx1 + 1 + np.flatnonzero(outside[gx1 + 1 :])[-1]]) + 0.04
            return self._push(start, float(col[gx1]) - 0.02, gripper)
        excess = np.where(inside, relief - goal, 0.0)
        deficit = np.where(inside, goal - relief, 0.0)
        if excess.max() >= deficit.max() and excess.max() > 0.015:
            c = int(np.argmax(excess))
            y = TABLE_ROW_FRACTION - float(goal[c]) + 0.01
            return self._press(float(col[c]), y, gamma=0.0, gripper=gripper)
        if has_dough.any():
            dough_cols = np.flatnonzero(has_dough)
            centre = float(col[dough_cols].mean())
            return self._squeeze(centre, gripper)
        return [PlannedAction(self._random_action())]

    def _press(self, x: float, y: float, gamma: float, gripper: np.ndarray) -> list[PlannedAction]:
        """Move above ``x``, press down to ``y`` (a dent, or a cut when edge-on), lift."""
        return [
            PlannedAction(np.array([x, SAFE_Y, gamma, 0.0])),
            PlannedAction(np.array([x, y, gamma, 0.0]), keyframe=True),
            PlannedAction(np.array([x, SAFE_Y, gamma, 0.0])),
        ]

    def _push(self, x_from: float, x_to: float, gripper: np.ndarray) -> list[PlannedAction]:
        y = TABLE_Y - 0.03
        return [
            PlannedAction(np.array([x_from, SAFE_Y, 0.0, 0.0])),
            PlannedAction(np.array([x_from, y, 0.0, 0.0])),
            PlannedAction(np.array([x_to, y, 0.0, 0.0])),
            PlannedAction(np.array([x_to, SAFE_Y, 0.0, 0.0])),
        ]

    def _squeeze(self, x: float, gripper: np.ndarray) -> list[PlannedAction]:
        """Open around the dough, close on it (a grip that pushes it up and narrower), open and lift."""
        y = TABLE_Y - 0.04
        closed = float(self.rng.uniform(0.15, 0.45))
        return [
            PlannedAction(np.array([x, SAFE_Y, 0.0, 1.0])),
            PlannedAction(np.array([x, y, 0.0, 1.0])),
            PlannedAction(np.array([x, y, 0.0, closed]), keyframe=True),
            PlannedAction(np.array([x, SAFE_Y, 0.0, 1.0])),
        ]

    def _random_action(self) -> np.ndarray:
        rng = self.rng
        return np.array(
            [rng.uniform(0.1, 0.9), rng.uniform(SAFE_Y, TABLE_Y), rng.choice([-1.0, 0.0, 1.0]), rng.uniform()]
        )

    def _noisy(self, action: np.ndarray) -> np.ndarray:
        out = np.asarray(action, dtype=np.float64).copy()
        out[:2] += self.rng.normal(0.0, self.profile.click_noise, size=2)
        return np.clip(out, ABS_ACTION_LOW, ABS_ACTION_HIGH).astype(np.float32)
