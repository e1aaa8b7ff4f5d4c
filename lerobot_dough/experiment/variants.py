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

    @property
    def train_episodes(self) -> list[int]:
        test = set(self.test_episodes)
        return [e for e in range(self.episodes) if e not in test]

    def record(self) -> dict[str, Any]:
        return {**super().record(), "episodes": self.episodes, "frames": self.frames,
                "test_episodes": list(self.test_episodes)}  # fmt: skip

    @classmethod
    def from_record(cls, data: dict[str, Any]) -> SourceData:
        return cls(data["repo_id"], data["root"], int(data["episodes"]), int(data["frames"]),
                   tuple(int(e) for e in data["test_episodes"]))  # fmt: skip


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
    variant: str, all_factor: int, src: SourceData, augmented: dict[str, Dataset]
) -> list[Selection]:
    """The episode selections a variant trains on (see the module docstring)."""
    method, factor = VARIANTS[variant]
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
