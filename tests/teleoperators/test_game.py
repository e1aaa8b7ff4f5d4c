"""The game's rules on the real simulated cell: recording into the dough schema, free and correction modes."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.constants import (
    ACTION,
    CORRECTION,
    DONE,
    FREE_MODE_TASK,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    REWARD,
    SOURCE,
    SOURCE_CODES,
    TRUNCATED,
)
from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend, to_display
from lerobot_dough.teleoperators.dough_game.game import GameError
from lerobot_dough.teleoperators.dough_game.play import build_game


def _game(play_config, proposer=None, backend=None):
    game, recorder = build_game(play_config, backend=backend or SimCellBackend(seed=3), proposer=proposer)
    game.connect()
    return game, recorder


def test_each_click_is_a_transition_and_next_commits_the_episode(play_config) -> None:
    game, recorder = _game(play_config)
    with pytest.raises(GameError, match="no game in progress"):
        game.click([0.5, 0.5, 0, 0.5])
    game.start("Ann", "game")
    state0 = game.obs.state.copy()
    game.click([0.45, 0.6, 0, 0.0])
    game.click([0.55, 0.6, 1, 0.4])
    assert game.session.turn == 2
    score = game.session.running_score
    game.next_goal()
    assert game.session.goal_index == 1 and game.session.turn == 0
    assert game.session.total_score == pytest.approx(score)
    recorder.close()
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(play_config.repo_id, root=play_config.root)
    assert ds.num_episodes == 1 and ds.num_frames == 3
    frames = [ds[i] for i in range(3)]
    assert frames[0]["task"] == "block"
    assert tuple(frames[0][OBS_IMAGE].shape) == (3, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)
    assert frames[0][OBS_STATE].numpy() == pytest.approx(state0, abs=1e-5)
    assert frames[0][ACTION].numpy() == pytest.approx([0.45, 0.6, 0, 0.0])
    assert frames[1][ACTION].numpy() == pytest.approx([0.55, 0.6, 1, 0.4])
    # s_{t+1} of the first transition is the state of the second frame.
    assert frames[1][OBS_STATE].numpy()[:2] == pytest.approx([0.45, 0.6], abs=0.02)
    assert frames[2][DONE].item() and not frames[0][DONE].item()
    assert frames[2][REWARD].item() == pytest.approx(score, abs=1e-4)
    assert tuple(frames[0][OBS_GOAL].shape) == (GOAL_WIDTH,)
    assert frames[0][OBS_GOAL].max() > 0  # the block goal, not the empty free-mode goal
    assert all(int(f[SOURCE].item()) == SOURCE_CODES["human"] for f in frames)


def test_next_goal_is_a_true_end_and_a_stopped_session_a_time_limit(play_config) -> None:
    """The player ending a goal is a terminal (``next.truncated`` False); stopping mid-goal cuts the episode."""
    from lerobot.datasets import LeRobotDataset

    game, recorder = _game(play_config)
    game.start("Ann", "game")
    game.click([0.45, 0.6, 0, 0.0])
    game.next_goal()
    game.click([0.55, 0.6, 1, 0.4])
    game.stop()
    recorder.close()
    ds = LeRobotDataset(play_config.repo_id, root=play_config.root)
    cols = ds.hf_dataset.select_columns([DONE, TRUNCATED]).with_format("numpy")[:]
    assert np.asarray(cols[DONE]).reshape(-1).tolist() == [False, True, False, True]
    assert np.asarray(cols[TRUNCATED]).reshape(-1).tolist() == [False, False, False, True]


def test_free_practice_records_without_score(play_config) -> None:
    play_config.root = play_config.root.parent / "free"
    game, recorder = _game(play_config)
    game.start("Ann", "free")
    assert game.snapshot()["session"]["goal_line"] is None
    game.click([0.5, 0.6, -1, 1.0])
    game.next_goal()  # a new free episode, no leaderboard entry
    assert game.session.goal_name == FREE_MODE_TASK and game.session.total_score == 0
    game.stop()
    assert recorder.num_episodes == 1
    assert game.store.leaderboard() == []


class _Proposer:
    """A hand-written action source as correction mode's proposer; counts its resets."""

    name = "expert"

    def __init__(self, fn) -> None:
        self.fn = fn
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, observation):
        return self.fn(observation)

    def close(self) -> None:
        pass


def test_correction_mode_records_accepted_and_corrected_actions(play_config) -> None:
    seen: list = []

    def expert(observation) -> np.ndarray:
        seen.append(observation)
        return np.array([0.4, 0.62, 0.2, 0.3])  # gamma 0.2 rounds to 0

    proposer = _Proposer(expert)
    game, recorder = _game(play_config, proposer=proposer)
    game.start("Ann", "correction")
    assert game.proposal == pytest.approx([0.4, 0.62, 0, 0.3])
    assert seen[0].inputs()[OBS_IMAGE].shape == (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)
    assert seen[0].inputs()[OBS_GOAL].shape == (GOAL_WIDTH,)
    assert seen[0].task == "" and 0.0 <= seen[0].iou <= 1.0  # what a player sees: no task, the score
    game.accept()  # the policy's action, unchanged
    game.click([0.6, 0.6, 1, 0.9])  # the player's correction
    assert game.snapshot()["proposal"] == pytest.approx([0.4, 0.62, 0, 0.3])
    assert proposer.resets == len(seen) == 3  # a fresh decision for every state
    game.next_goal()
    recorder.close()
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(play_config.repo_id, root=play_config.root)
    assert [bool(ds[i][CORRECTION].item()) for i in range(2)] == [False, True]
    assert ds[0][ACTION].numpy() == pytest.approx([0.4, 0.62, 0, 0.3])
    assert int(ds[0][SOURCE].item()) == SOURCE_CODES["correction"]


def test_correction_mode_needs_a_policy(play_config) -> None:
    game, _ = _game(play_config)
    with pytest.raises(GameError, match="policy"):
        game.start("Ann", "correction")
    game.start("Ann", "game")
    with pytest.raises(GameError, match="no policy proposal"):
        game.accept()


def test_invalid_and_out_of_range_actions_are_refused_before_anything_moves(play_config) -> None:
    game, recorder = _game(play_config)
    game.start("Ann", "game")
    state0 = game.obs.state.copy()
    refused = {
        "gamma=1.6 does not round": [0.5, 0.5, 1.6, 0.5],
        "outside the absolute range": [1.2, 0.5, 0, 0.5],
        r"\['d'\] NaN or infinite": [0.5, 0.5, 0, float("nan")],
        "expected 4 values": [0.5, 0.5, 0],
        r"missing key\(s\) \['d'\]": {"x": 0.5, "y": 0.5, "gamma": 0},
    }
    for message, action in refused.items():
        with pytest.raises(GameError, match=message):
            game.click(action)
    assert game.session.turn == 0 and game.obs.state == pytest.approx(state0)
    # The one action rule: a near-integer gamma is rounded, float32 round-off past the range clipped.
    game.click({"x": 0.5, "y": 0.6, "gamma": 0.9999, "d": 1.0 + 5e-7})
    assert game.last_action.tolist() == [0.5, pytest.approx(0.6), 1.0, 1.0]
    assert game.session.turn == 1
    recorder.close()


def test_to_display_crops_wide_camera_images_to_4_3() -> None:
    wide = np.zeros((720, 1280, 3), np.uint8)
    wide[:, :160] = 255  # outside the centred 960x720 crop
    out = to_display(wide)
    assert out.shape == (480, 640, 3) and out.max() == 0
    square = np.full((128, 128, 3), 7, np.uint8)
    assert to_display(square).shape == (480, 640, 3)
    with pytest.raises(ValueError, match="RGB"):
        to_display(np.zeros((10, 10), np.uint8))


def test_correction_proposals_are_clamped_to_the_workspace(play_config) -> None:
    """A policy's raw output may leave the workspace: the game clamps it before proposing it."""
    game, _ = _game(play_config, proposer=_Proposer(lambda observation: np.array([1.3, -0.2, 0.9, 1.5])))
    game.start("Ann", "correction")
    assert game.proposal == pytest.approx([1.0, 0.0, 1.0, 1.0])
    assert game.proposal.dtype == np.float32
