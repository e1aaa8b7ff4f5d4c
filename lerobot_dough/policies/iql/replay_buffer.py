"""A tensor replay buffer holding a whole (small) LeRobot dataset, already pre-processed, on one device.

The dataset is decoded once, passed through the policy's pre-processor once (relative actions and rewards,
normalisation; all per-frame, so doing it up front equals doing it per batch) and kept as contiguous tensors. Next-frame
indices are precomputed per episode; the last frame of an episode points at itself and is marked done, so it
never bootstraps on itself (like LeRobot's padding + ``next.done``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from lerobot.datasets import LeRobotDataset
from torch import Tensor
from tqdm import tqdm

from lerobot_dough.constants import ACTION, DONE, KEYFRAME, OBS_IOU, REWARD

logger = logging.getLogger(__name__)


def _frame_shaped(x: Tensor, feature: dict, n: int) -> Tensor:
    if feature["dtype"] in ("image", "video"):
        return x
    return x.reshape(n, *feature["shape"])


@dataclass
class ReplayBuffer:
    """Pre-processed transitions: ``obs[key][i]`` is s_i, ``obs[key][next_index[i]]`` is s_{i+1}."""

    obs: dict[str, Tensor]
    action: Tensor
    reward: Tensor
    done: Tensor
    next_index: Tensor
    episode_index: Tensor
    #: Frames flagged in the dataset's ``keyframe`` column (thesis appendix Fig. 5), if it has one.
    keyframes: Tensor | None = None

    def __len__(self) -> int:
        return int(self.action.shape[0])

    @property
    def device(self) -> torch.device:
        return self.action.device

    def batch(self, idx: Tensor) -> tuple[dict[str, Tensor], dict[str, Tensor], Tensor, Tensor, Tensor]:
        """Gather transitions ``idx`` (a device tensor): (obs, next_obs, action, reward, done)."""
        nxt = self.next_index[idx]
        obs = {k: v[idx] for k, v in self.obs.items()}
        next_obs = {k: v[nxt] for k, v in self.obs.items()}
        return obs, next_obs, self.action[idx], self.reward[idx], self.done[idx]

    def frames(self, idx: Tensor) -> tuple[dict[str, Tensor], Tensor]:
        """Observations and actions of frames ``idx`` (for evaluation)."""
        return {k: v[idx] for k, v in self.obs.items()}, self.action[idx]

    def episode_frames(self, episodes: Sequence[int]) -> Tensor:
        """Indices of all frames of the given episodes."""
        wanted = torch.as_tensor(list(episodes), device=self.device, dtype=self.episode_index.dtype)
        return torch.nonzero(torch.isin(self.episode_index, wanted)).squeeze(1)

    @classmethod
    def from_dataset(
        cls,
        dataset: LeRobotDataset,
        obs_keys: Sequence[str],
        preprocessor,
        device: torch.device | str,
        chunk: int = 256,
        num_workers: int = 0,
    ) -> ReplayBuffer:
        """Decode every frame once (images included) and pre-process it in chunks."""
        if dataset.delta_timestamps:
            raise ValueError(
                "build the replay buffer from a dataset without delta_timestamps (one frame per item)."
            )
        missing = [k for k in (*obs_keys, ACTION, REWARD) if k not in dataset.features]
        if missing:
            raise KeyError(
                f"dataset {dataset.repo_id} lacks {missing}; IQL needs observations, actions and rewards."
            )
        loader = torch.utils.data.DataLoader(
            dataset, batch_size=chunk, shuffle=False, num_workers=num_workers
        )
        parts: dict[str, list[Tensor]] = {}
        for raw in tqdm(loader, desc="decoding dataset", unit="chunk", leave=False):
            n = raw[ACTION].shape[0]
            # LeRobot collates (1,)-shaped features to (n,): restore (n, *shape) before the processors.
            batch = {k: _frame_shaped(raw[k], dataset.features[k], n) for k in obs_keys}
            batch[ACTION] = _frame_shaped(raw[ACTION], dataset.features[ACTION], n)
            batch[REWARD] = raw[REWARD].reshape(n).float()
            if OBS_IOU in raw:  # IoU(s_t), for the relative-reward step of the pre-processor
                batch[OBS_IOU] = raw[OBS_IOU].reshape(n).float()
            processed = preprocessor(batch)
            for k in obs_keys:
                parts.setdefault(k, []).append(processed[k].reshape(batch[k].shape).to(device))
            parts.setdefault(ACTION, []).append(processed[ACTION].reshape(batch[ACTION].shape).to(device))
            parts.setdefault(REWARD, []).append(processed[REWARD].reshape(n).float().to(device))
            done = raw[DONE].reshape(n).bool() if DONE in raw else torch.zeros(n, dtype=torch.bool)
            parts.setdefault(DONE, []).append(done.to(device))
            parts.setdefault("episode_index", []).append(raw["episode_index"].reshape(n).to(device))
            if KEYFRAME in raw:
                parts.setdefault(KEYFRAME, []).append(raw[KEYFRAME].reshape(n).bool().to(device))
        data = {k: torch.cat(v) for k, v in parts.items()}
        ep = data["episode_index"]
        n = ep.shape[0]
        idx = torch.arange(n, device=ep.device)
        same_next = torch.zeros(n, dtype=torch.bool, device=ep.device)
        same_next[:-1] = ep[1:] == ep[:-1]
        next_index = torch.where(same_next, idx + 1, idx)
        done = data[DONE] | ~same_next
        logger.info("Replay buffer: %d frames, %d episodes on %s", n, int(torch.unique(ep).numel()), device)
        return cls(
            obs={k: data[k] for k in obs_keys},
            action=data[ACTION],
            reward=data[REWARD],
            done=done.float(),
            next_index=next_index,
            episode_index=ep,
            keyframes=torch.nonzero(data[KEYFRAME]).squeeze(1) if KEYFRAME in data else None,
        )
