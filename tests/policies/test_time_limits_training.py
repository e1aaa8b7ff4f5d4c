"""Time limits against terminals (``next.truncated``) in both IQL trainers: the replay buffer's transitions and
done mask, what the critic learns on a chain cut by its horizon, and lerobot-train's batches."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.constants import PRETRAINED_MODEL_DIR

from lerobot_dough.constants import ACTION, DONE, OBS_STATE, REWARD, TRUNCATED
from lerobot_dough.dataset.arrays import dataset_from_arrays
from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.data import FastDatasetConfig
from lerobot_dough.training.fast_train import FastTrainConfig, train
from lerobot_dough.training.replay_buffer import ReplayBuffer

#: A ring of RING states, one step around it per action, reward 1 per step: it never ends, so the value of every
#: state is 1 / (1 - DISCOUNT). Each recorded episode is cut after EPISODE_LEN steps (a time limit).
RING, EPISODE_LEN, EPISODES, DISCOUNT = 6, 3, 48, 0.7


def _ring(s: np.ndarray) -> np.ndarray:
    angle = 2 * np.pi * s / RING
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1).astype(np.float32)


def _ring_arrays(timeouts: bool) -> dict[str, np.ndarray]:
    """Episodes starting at every state in turn; the last row of each is a timeout (or a terminal)."""
    states = np.concatenate([(e + np.arange(EPISODE_LEN)) % RING for e in range(EPISODES)])
    n = states.size
    ends = np.zeros(n, bool)
    ends[EPISODE_LEN - 1 :: EPISODE_LEN] = True
    return {
        "observations": _ring(states),
        "actions": np.zeros((n, 1), np.float32),
        "rewards": np.ones(n, np.float32),
        "terminals": np.zeros(n, bool) if timeouts else ends,
        "timeouts": ends if timeouts else np.zeros(n, bool),
    }


@pytest.fixture(scope="module")
def ring_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ring") / "ds"
    dataset_from_arrays("test/ring", root, **_ring_arrays(timeouts=True), progress=False)
    return root


def _buffer(root: Path, repo_id: str = "test/ring", **policy) -> tuple[ReplayBuffer, IQLPolicy]:
    ds = LeRobotDataset(repo_id, root=root)
    cfg = IQLConfig(device="cpu", **policy)
    policy_ = make_policy(cfg, ds_meta=ds.meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    return ReplayBuffer.from_dataset(ds, policy_._input_keys(), pre, "cpu"), policy_


def test_the_buffer_leaves_out_a_cut_episodes_last_row_and_keeps_a_terminal(tmp_path: Path) -> None:
    """One terminal episode (rows 0-2), one cut by a timeout (rows 3-5): the timeout's last row has no next
    observation and is no transition; the terminal's last row is one, done; the rows before bootstrap."""
    a = _ring_arrays(timeouts=True)
    a = {k: v[:6] for k, v in a.items()}
    a["terminals"], a["timeouts"] = np.array([0, 0, 1, 0, 0, 0], bool), np.array([0, 0, 0, 0, 0, 1], bool)
    dataset_from_arrays("test/two", tmp_path / "ds", **a, progress=False)
    buffer, _ = _buffer(tmp_path / "ds", "test/two")
    everything = torch.arange(6)
    assert buffer.time_limit.tolist() == [False] * 5 + [True]
    assert buffer.transitions(everything).tolist() == [0, 1, 2, 3, 4]
    assert buffer.transitions(everything, time_limits_as_terminals=True).tolist() == list(range(6))
    assert buffer.time_limit_episodes() == 1
    # The TD mask: no bootstrap after the terminal (row 2) nor on a row without a next frame (row 5).
    assert buffer.done.tolist() == [0, 0, 1, 0, 0, 1]
    assert buffer.next_index.tolist() == [1, 2, 2, 4, 5, 5]
    # The flags survive what the fast trainer does with buffers: selecting episodes, caching, concatenating.
    assert buffer.select_episodes([1]).time_limit.tolist() == [False, False, True]
    again = ReplayBuffer.from_tensors(buffer.tensors(), "cpu")
    assert torch.equal(again.time_limit, buffer.time_limit)
    both = ReplayBuffer.concat([buffer, buffer])
    assert both.transitions(torch.arange(12)).tolist() == [0, 1, 2, 3, 4, 6, 7, 8, 9, 10]


def test_a_dataset_without_the_column_keeps_every_end_a_terminal(tmp_path: Path, caplog) -> None:
    """Recorded before time limits were stored: all rows train, every episode end is done, and it is said."""
    a = {k: v[:6] for k, v in _ring_arrays(timeouts=True).items()}
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (2,), "names": ["c", "s"]},
        ACTION: {"dtype": "float32", "shape": (1,), "names": ["a"]},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("test/old", fps=10, root=tmp_path / "old", features=features, use_videos=False)
    for start in (0, 3):
        for t in range(start, start + 3):
            ds.add_frame(
                {
                    OBS_STATE: a["observations"][t],
                    ACTION: a["actions"][t],
                    REWARD: a["rewards"][t : t + 1],
                    DONE: np.array([t == start + 2]),
                    "task": "offline",
                }
            )
        ds.save_episode()
    ds.finalize()
    with caplog.at_level(logging.INFO, logger="lerobot_dough.policies.iql.modeling_iql"):
        buffer, _ = _buffer(tmp_path / "old", "test/old")
    assert f"no {TRUNCATED} column" in caplog.text
    assert buffer.time_limit is None
    assert buffer.transitions(torch.arange(6)).tolist() == list(range(6))
    assert buffer.done.tolist() == [0, 0, 1, 0, 0, 1]


def _values(ckpt: Path) -> np.ndarray:
    """V of every ring state from a trained checkpoint, through its own pre-processor."""
    pretrained = ckpt / PRETRAINED_MODEL_DIR
    policy = IQLPolicy.from_pretrained(pretrained).eval()
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(pretrained))
    batch = pre({OBS_STATE: torch.from_numpy(_ring(np.arange(RING))), ACTION: torch.zeros(RING, 1)})
    with torch.no_grad():
        return policy.value({OBS_STATE: batch[OBS_STATE]}).numpy()


@pytest.fixture
def one_thread():
    """One torch thread: a tiny MLP steps far faster that way on a shared CPU (no thread oversubscription)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("as_terminals", [False, True])
def test_the_critic_bootstraps_through_a_time_limit_and_not_through_a_terminal(
    ring_root: Path, tmp_path: Path, as_terminals: bool, one_thread: None
) -> None:
    """The ring never ends: with time limits bootstrapped, V of every state (each one is where some episode was
    cut) learns the discounted value 1 / (1 - discount) = 3.33. Reading the cuts as terminals (the old
    behaviour) stops one target in EPISODE_LEN at r = 1: V = 1 / (1 - discount * (1 - 1/EPISODE_LEN)) = 1.88."""
    policy = IQLConfig(
        device="cpu",
        hidden_dims=(32, 32),
        discount=DISCOUNT,
        target_update_rate=0.1,
        optimizer_lr=3e-3,
        time_limits_as_terminals=as_terminals,
    )
    cfg = FastTrainConfig(
        dataset=FastDatasetConfig(repo_id="test/ring", root=str(ring_root)),
        policy=policy,
        output_dir=str(tmp_path / "run"),
        steps=400,
        batch_size=64,
        log_freq=100,
        eval_freq=0,
        test_episodes=[],
        seed=0,
    )
    values = _values(train(cfg))
    bootstrapped = 1 / (1 - DISCOUNT)
    terminal = 1 / (1 - DISCOUNT * (1 - 1 / EPISODE_LEN))
    expected = terminal if as_terminals else bootstrapped
    np.testing.assert_allclose(
        values, expected, rtol=0.1, err_msg=f"V {values.round(2)}, want {expected:.2f}"
    )


def _lerobot_batch(root: Path, repo_id: str, **policy) -> tuple[IQLPolicy, dict]:
    """One batch of every row as lerobot-train builds it: [current, next] frames, through the pre-processor."""
    meta = LeRobotDataset(repo_id, root=root).meta
    cfg = IQLConfig(device="cpu", **policy)
    policy_ = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=len(ds), shuffle=False)))
    return policy_, pre(batch)


def test_lerobot_train_leaves_out_the_same_rows_and_bootstraps_into_the_cut(ring_root: Path) -> None:
    """lerobot-train's batch of the ring: the rows the fast trainer leaves out get weight 0, the row into a cut
    state bootstraps (done 0), and the loss is the loss of the remaining rows alone."""
    policy, batch = _lerobot_batch(ring_root, "test/ring")
    obs, next_obs, action, reward, done = policy.split_batch(batch)
    valid = policy.time_limit_mask(batch, reward)
    last = torch.arange(len(reward)) % EPISODE_LEN == EPISODE_LEN - 1
    assert torch.equal(valid, (~last).float())
    assert torch.equal(done.bool(), last)  # only the rows without a next frame are done: the cut ones
    buffer, _ = _buffer(ring_root)
    assert torch.equal(buffer.transitions(torch.arange(len(reward))), torch.nonzero(~last).squeeze(1))

    policy.eval()  # no random shift (state-only anyway): the same loss twice
    torch.manual_seed(0)
    masked, _ = policy.compute_loss(
        obs, next_obs, action, reward, done, update_reward_bound=False, valid=valid
    )
    keep = ~last
    subset, _ = policy.compute_loss(
        {k: v[keep] for k, v in obs.items()},
        {k: v[keep] for k, v in next_obs.items()},
        action[keep],
        reward[keep],
        done[keep],
        update_reward_bound=False,
    )
    torch.testing.assert_close(masked, subset)
    loss, _ = policy.forward(batch)
    torch.testing.assert_close(loss, subset)


def test_lerobot_train_reads_the_old_behaviour_setting_and_terminals(ring_root: Path, tmp_path: Path) -> None:
    """``time_limits_as_terminals`` (the one setting both trainers read) keeps every row; a terminal episode's
    end stays in the loss, done."""
    policy, batch = _lerobot_batch(ring_root, "test/ring", time_limits_as_terminals=True)
    assert policy.time_limit_mask(batch, batch[REWARD].reshape(-1)) is None
    dataset_from_arrays("test/ring_t", tmp_path / "t", **_ring_arrays(timeouts=False), progress=False)
    policy, batch = _lerobot_batch(tmp_path / "t", "test/ring_t")
    *_, reward, done = policy.split_batch(batch)
    assert policy.time_limit_mask(batch, reward).min() == 1.0
    assert done.sum() == EPISODES
