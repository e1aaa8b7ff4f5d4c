"""Episode-level, goal-stratified splits and the trainers' one hold-out rule."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_dough.dataset.splits import (
    SPLITS_FILE,
    choose_test_episodes,
    load_splits,
    make_splits,
    num_test_episodes_for,
)
from lerobot_dough.utils.errors import DoughUserError


def test_test_size_is_proportional() -> None:
    assert num_test_episodes_for(116) == 20
    assert num_test_episodes_for(300) == 20
    assert num_test_episodes_for(58) == 10
    assert num_test_episodes_for(3) == 1
    with pytest.raises(ValueError, match="at least 2"):
        num_test_episodes_for(1)


def test_splits_stratified_written_and_loaded(small_dataset: tuple[Path, list[dict]], tmp_path: Path) -> None:
    root, written = small_dataset
    ds = LeRobotDataset("local/dough_test", root=root)
    splits = make_splits(ds, num_test=5, seed=3, write=False)
    assert sorted(splits["train"] + splits["test"]) == list(range(10))
    assert len(splits["test"]) == 5
    tasks = {ep["index"]: ep["task"] for ep in written}
    assert sorted(tasks[e] for e in splits["test"]) == sorted({ep["task"] for ep in written})  # one per goal
    assert make_splits(ds, num_test=5, seed=3, write=False) == splits  # deterministic
    with pytest.raises(ValueError, match="num_test"):
        make_splits(ds, num_test=10, write=False)
    with pytest.raises(FileNotFoundError, match="make_splits"):
        load_splits(tmp_path)


def _write_split_file(root: Path, train: list[int], test: list[int]) -> None:
    (root / "meta").mkdir(parents=True, exist_ok=True)
    (root / SPLITS_FILE).write_text(json.dumps({"train": train, "test": test}))


def test_choose_test_episodes_prefers_the_flag_then_the_split_file(tmp_path: Path) -> None:
    assert choose_test_episodes(range(6), None, tmp_path, 0.17, 0)[2] == "seeded 17% hold-out"
    _write_split_file(tmp_path, [0, 1, 3, 5], [2, 4])
    assert choose_test_episodes(range(6), None, tmp_path, 0.17, 0) == ([0, 1, 3, 5], [2, 4], SPLITS_FILE)
    # The flag wins over the file; repeats collapse; an empty flag holds out nothing (train on all).
    assert choose_test_episodes(range(6), [5, 3, 5], tmp_path, 0.17, 0) == (
        [0, 1, 2, 4],
        [3, 5],
        "--test_episodes",
    )
    assert choose_test_episodes(range(6), [], tmp_path, 0.17, 0) == (list(range(6)), [], "--test_episodes")


def test_choose_test_episodes_fallback_is_a_seeded_random_fraction() -> None:
    # The world models' earlier rule, kept: the last round(fraction * n) of a seeded permutation.
    train, test, source = choose_test_episodes(range(10), fraction=0.2, seed=0)
    assert (train, test, source) == ([0, 2, 3, 4, 5, 6, 7, 9], [1, 8], "seeded 20% hold-out")
    assert choose_test_episodes(range(10), fraction=0.2, seed=0) == (train, test, source)  # deterministic
    assert choose_test_episodes(range(10), fraction=0.1, seed=3)[1] == [8]
    # The thesis's fraction gives its 20 of 116.
    assert len(choose_test_episodes(range(116), fraction=0.17, seed=0)[1]) == 20
    # At least one test episode, and at least one to train on; fraction 0 or a single episode: none.
    assert len(choose_test_episodes(range(3), fraction=0.01)[1]) == 1
    assert len(choose_test_episodes(range(3), fraction=0.9)[0]) == 1
    assert choose_test_episodes(range(5), fraction=0.0) == (list(range(5)), [], "seeded 0% hold-out")
    assert choose_test_episodes([7], fraction=0.5)[:2] == ([7], [])
    # Any episode indices (a trainer's chosen episodes): the test ones are drawn from those.
    train, test, _ = choose_test_episodes([12, 3, 9, 5, 8], fraction=0.4, seed=0)
    assert len(test) == 2 and sorted(train + test) == [3, 5, 8, 9, 12]


def test_choose_test_episodes_refuses_unknown_episodes_and_an_empty_training_set(tmp_path: Path) -> None:
    with pytest.raises(
        DoughUserError, match=r"\[6, 9\] \(from --test_episodes\) out of range.*6 episodes \(0\.\.5\)"
    ):
        choose_test_episodes(range(6), [1, 6, 9])
    _write_split_file(tmp_path, [0, 1], [2, 7])
    with pytest.raises(DoughUserError, match=rf"\[7\] \(from {SPLITS_FILE}\) out of range"):
        choose_test_episodes(range(4), None, tmp_path)
    with pytest.raises(DoughUserError, match=r"\[4\].*3 episodes \(0, 2, 5\)"):
        choose_test_episodes([0, 2, 5], [4])
    with pytest.raises(DoughUserError, match="no training episodes left"):
        choose_test_episodes(range(3), [0, 1, 2])
    with pytest.raises(DoughUserError, match=r"fraction must lie in \[0, 1\)"):
        choose_test_episodes(range(3), fraction=1.0)


def test_both_trainers_hold_out_the_same_episodes_without_a_split_file() -> None:
    """One fallback rule: the thesis's share of the episodes, one fixed seed, whatever each run's --seed."""
    from lerobot_dough.augment.train_models import TrainWorldModelConfig, split_episodes
    from lerobot_dough.dataset.splits import SPLIT_SEED, TEST_FRACTION
    from lerobot_dough.training.fast_train import FastTrainConfig

    assert FastTrainConfig().test_fraction == TrainWorldModelConfig().test_fraction == TEST_FRACTION
    policy_rule = choose_test_episodes(range(116), None, None, FastTrainConfig().test_fraction, SPLIT_SEED)
    for seed in (0, 5):
        assert split_episodes(116, TrainWorldModelConfig(seed=seed)) == policy_rule
    assert len(policy_rule[1]) == 20  # the thesis's 20 of 116
