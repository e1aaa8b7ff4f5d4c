"""The dataset variants of Table 5.1 as selections of episodes from the generated datasets.

f_crop and f_model each run once per experiment, at the largest factor any variant needs: an augmented dataset
holds the source's episodes first (same indices), then copy 1 of every training episode, copy 2, ...; copy c
is the same random draw at any factor, so the dataset of factor F is a prefix of it, and D_all is
D_crop_F + D_model_F.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: Table 5.1: variant -> (augmentation method, factor); "src" is the unaugmented source.
VARIANTS: dict[str, tuple[str | None, int]] = {
    "src": (None, 0),
    "crop1": ("crop", 1),
    "crop3": ("crop", 3),
    "crop9": ("crop", 9),
    "model1": ("model", 1),
    "model3": ("model", 3),
    "model9": ("model", 9),
    "all": ("all", 9),
}


@dataclass(frozen=True)
class Dataset:
    """A LeRobot dataset on disk, by repo id and folder."""

    repo_id: str
    root: str

    def record(self) -> dict[str, Any]:
        return {"repo_id": self.repo_id, "root": self.root}


@dataclass(frozen=True)
class SourceData(Dataset):
    """D_src as the collect stage recorded it, with the test episodes of its split file."""

    episodes: int = 0
    frames: int = 0
    test_episodes: tuple[int, ...] = ()
    #: Per episode, the task a practice episode imitates (its ``practice`` in ``meta/dough_episodes.jsonl``),
    #: ``""`` for an episode of a game session.
    practice: tuple[str, ...] = ()

    @property
    def train_episodes(self) -> list[int]:
        test = set(self.test_episodes)
        return [e for e in range(self.episodes) if e not in test]

    def train_episodes_of(self, task: str | None) -> list[int]:
        """The training episodes of the game sessions (``task=None``) or of one task's practice episodes."""
        if len(self.practice) != self.episodes:
            raise ValueError(
                f"{self.root}: {len(self.practice)} of {self.episodes} episodes say whether they are a game "
                "session's or a practice episode's (meta/dough_episodes.jsonl)"
            )
        want = "" if task is None else task
        return [e for e in self.train_episodes if self.practice[e] == want]

    def record(self) -> dict[str, Any]:
        return {**super().record(), "episodes": self.episodes, "frames": self.frames,
                "test_episodes": list(self.test_episodes), "practice": list(self.practice)}  # fmt: skip

    @classmethod
    def from_record(cls, data: dict[str, Any]) -> SourceData:
        return cls(data["repo_id"], data["root"], int(data["episodes"]), int(data["frames"]),
                   tuple(int(e) for e in data["test_episodes"]),
                   tuple(str(t) for t in data.get("practice", ())))  # fmt: skip


@dataclass(frozen=True)
class Selection:
    """Some episodes of one dataset (``episodes=None``: all of them): what a training run reads."""

    dataset: Dataset
    episodes: tuple[int, ...] | None = None


def augment_factors(variants: tuple[str, ...], all_factor: int) -> dict[str, int]:
    """Method -> the largest factor a variant needs: the one dataset generated per method."""
    factors: dict[str, int] = {}
    for v in variants:
        method, factor = VARIANTS[v]
        methods = ("crop", "model") if method == "all" else (method,) if method else ()
        for m in methods:
            f = all_factor if method == "all" else factor
            factors[m] = max(factors.get(m, 0), f)
    return factors


def variant_datasets(
    variant: str,
    all_factor: int,
    src: SourceData,
    augmented: dict[str, Dataset],
    episodes: list[int] | None = None,
) -> list[Selection]:
    """The episode selections a variant trains on (see the module docstring); with ``episodes``, only these
    source episodes and the augmented copies of the training episodes among them (a single-task policy's data)."""
    method, factor = VARIANTS[variant]
    if episodes is not None:
        return _restricted(method, all_factor if method == "all" else factor, src, augmented, episodes)
    if method is None:
        return [Selection(src)]
    n_src, n_train = src.episodes, src.episodes - len(src.test_episodes)
    if method == "all":
        f = all_factor
        return [
            Selection(augmented["crop"], tuple(range(n_src + f * n_train))),
            Selection(augmented["model"], tuple(range(n_src, n_src + f * n_train))),  # no second source
        ]
    return [Selection(augmented[method], tuple(range(n_src + factor * n_train)))]


def _restricted(
    method: str | None, factor: int, src: SourceData, augmented: dict[str, Dataset], episodes: list[int]
) -> list[Selection]:
    """``episodes`` of the source and, in the augmented datasets, copies 1..factor of its training episodes:
    copy c of the i-th training episode is episode ``n_src + (c - 1) * n_train + i`` (the module docstring)."""
    chosen = tuple(sorted(set(episodes)))
    if method is None:
        return [Selection(src, chosen)]
    position = {e: i for i, e in enumerate(src.train_episodes)}
    n_src, n_train = src.episodes, len(position)
    copies = tuple(
        n_src + (c - 1) * n_train + position[e] for c in range(1, factor + 1) for e in chosen if e in position
    )
    if method == "all":
        return [Selection(augmented["crop"], chosen + copies), Selection(augmented["model"], copies)]
    return [Selection(augmented[method], chosen + copies)]
