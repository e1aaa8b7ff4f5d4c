"""``next.truncated``: how each producer records an episode's end (a time limit or a true end), and datasets
recorded before the column existed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from conftest import synthetic_frame, synthetic_goal
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import DONE, TRUNCATED
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR, DoughRecorder
from lerobot_dough.dataset.schema import dough_features

STATE = np.array([0.5, 0.3, 0.0, 1.0], dtype=np.float32)


def _ends(root: Path, repo_id: str) -> dict[int, tuple[list[bool], list[bool]]]:
    """episode -> (next.done per frame, next.truncated per frame)."""
    ds = LeRobotDataset(repo_id, root=root)
    cols = ds.hf_dataset.select_columns([DONE, TRUNCATED, "episode_index"]).with_format("numpy")[:]
    episode = np.asarray(cols["episode_index"]).reshape(-1)
    done, cut = (np.asarray(cols[k]).reshape(-1).astype(bool) for k in (DONE, TRUNCATED))
    return {int(e): (done[episode == e].tolist(), cut[episode == e].tolist()) for e in np.unique(episode)}


def _sidecar(root: Path) -> list[dict]:
    return [json.loads(line) for line in (root / EPISODES_SIDECAR).read_text().splitlines()]


def test_the_recorder_marks_a_time_limit_on_the_terminal_frame_only(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    root = tmp_path / "ds"
    with DoughRecorder.create("local/ends", root) as rec:
        for truncated in (True, False):
            rec.start_episode("block", synthetic_goal(0), "scripted", initial_iou=0.1)
            for _ in range(2):
                rec.add_transition(synthetic_frame(rng), STATE, STATE, reward=0.2)
            rec.end_episode(synthetic_frame(rng), STATE, 0.2, truncated=truncated)
    assert _ends(root, "local/ends") == {
        0: ([False, False, True], [False, False, True]),  # cut by a time limit
        1: ([False, False, True], [False, False, False]),  # a true end
    }
    assert [r["truncated"] for r in _sidecar(root)] == [True, False]
    load_dough_dataset("local/ends", root=root)  # the schema check accepts the column


def test_a_dataset_recorded_without_the_column_loads_and_resumes_without_it(tmp_path: Path) -> None:
    """Older datasets: no schema error, and appending keeps their schema (nothing rewritten)."""
    root = tmp_path / "old"
    features = {k: v for k, v in dough_features().items() if k != TRUNCATED}
    LeRobotDataset.create("local/old", fps=5, root=root, features=features, use_videos=False).finalize()
    rng = np.random.default_rng(0)
    with DoughRecorder.create("local/old", root, resume=True) as rec:
        rec.start_episode("block", synthetic_goal(0), "scripted", initial_iou=0.1)
        rec.add_transition(synthetic_frame(rng), STATE, STATE, reward=0.2)
        rec.end_episode(synthetic_frame(rng), STATE, 0.2)
    ds = load_dough_dataset("local/old", root=root)
    assert TRUNCATED not in ds.features and ds.meta.total_episodes == 1


def test_collect_marks_horizon_cuts_truncated_and_a_goal_the_player_ends_terminal(tmp_path: Path) -> None:
    """A game-mode goal the scripted player accepts ("Next goal") is a true end; the same goal cut at a
    one-step limit, and a practice episode (an evaluation task runs to its horizon), are time limits."""
    from lerobot_dough.dataset.collect import SUMMARY_FILE, CollectConfig, collect

    # Seed 17's first block goal is one the player accepts (test_demonstrator's human-like collection).
    common = {"goals": ("block",), "num_sessions": 1, "workers": 1, "seed": 17}
    ended = tmp_path / "ended"
    collect(
        CollectConfig(
            repo_id="local/ended",
            root=str(ended),
            max_steps=60,
            practice_episodes=1,
            practice_max_steps=2,
            **common,
        )
    )
    records = _sidecar(ended)
    game = next(r for r in records if "practice" not in r["meta"])
    practice = next(r for r in records if "practice" in r["meta"])
    ends = _ends(ended, "local/ended")
    assert game["length"] - 1 < 60, "the player should accept the block before the step limit"
    assert ends[game["episode_index"]] == ([False] * (game["length"] - 1) + [True], [False] * game["length"])
    assert ends[practice["episode_index"]][1] == [False] * (practice["length"] - 1) + [True]
    assert (game["truncated"], practice["truncated"]) == (False, True)
    assert json.loads((ended / SUMMARY_FILE).read_text())["episodes_time_limit"] == 1

    cut = tmp_path / "cut"
    collect(CollectConfig(repo_id="local/cut", root=str(cut), max_steps=1, **common))
    assert _ends(cut, "local/cut") == {0: ([False, True], [False, True])}
