"""A tensor replay buffer holding a whole (small) LeRobot dataset, already pre-processed, on one device.

The dataset is decoded once, passed through the policy's pre-processor once (relative actions and rewards,
normalisation; all per-frame, so doing it up front equals doing it per batch) and kept as contiguous tensors. Next-frame
indices are precomputed per episode; the last frame of an episode points at itself and is marked done, so it
never bootstraps on itself (like LeRobot's padding + ``next.done``).

Time limits: an episode whose last frame carries ``next.truncated`` was cut (a horizon, a step limit), not ended.
Its last frame has no next observation, so it is no transition to train on: :meth:`ReplayBuffer.transitions`
leaves it out, and the transition into it bootstraps from V(s_T), s_T being that frame (dough datasets store
s_T as the terminal frame; an imported array dataset's timed-out last row is dropped the same way). This is
d3rlpy's rule, whose timed-out episode has one transition fewer than frames, and not "done" on the cut: that
would teach V(s_T) the hold reward, as if the dough could never improve after the horizon. Datasets without
the column, and ``IQLConfig.time_limits_as_terminals``, keep every episode end a terminal (the old behaviour).

With a frozen image encoder (``feature_encoder``), images are encoded chunk by chunk as they are decoded and only
their features are kept (``features``: views x frames x feature_dim; see ``features.py``), so a dataset far
larger than memory as float images fits as a few megabytes.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from lerobot.datasets import LeRobotDataset
from torch import Tensor
from tqdm import tqdm

from lerobot_dough.constants import ACTION, DONE, KEYFRAME, OBS_IOU, OBS_RELIEF, REWARD, TRUNCATED
from lerobot_dough.policies.iql.modeling_iql import IMAGE_FEATURES
from lerobot_dough.training.features import FeatureEncoder

logger = logging.getLogger(__name__)

#: Observations the policy's pre-processor adds (they are no dataset column).
DERIVED_KEYS: tuple[str, ...] = (OBS_RELIEF,)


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
    #: Frozen-encoder features (n_views, frames, feature_dim) standing in for the images; view 0 is unshifted.
    features: Tensor | None = None
    #: Per frame: it is the last frame of an episode cut by a time limit (``next.truncated``); None when the
    #: dataset has no such column (every episode end is then a terminal).
    time_limit: Tensor | None = None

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
        if self.features is not None:
            # One random view per sample for s and, independently, for s' (as per-batch shifts would be).
            n_views = self.features.shape[0]
            views = torch.randint(n_views, (2, idx.numel()), device=idx.device)
            obs[IMAGE_FEATURES] = self.features[views[0], idx]
            next_obs[IMAGE_FEATURES] = self.features[views[1], nxt]
        return obs, next_obs, self.action[idx], self.reward[idx], self.done[idx]

    def transitions(self, idx: Tensor, time_limits_as_terminals: bool = False) -> Tensor:
        """The frames of ``idx`` to train on: all but the last frames of time-limited episodes (they have no next
        observation; the module docstring says why), or all of them with ``time_limits_as_terminals``."""
        if time_limits_as_terminals or self.time_limit is None:
            return idx
        return idx[~self.time_limit[idx]]

    def time_limit_episodes(self) -> int:
        """How many episodes end by a time limit (0 without the ``next.truncated`` column)."""
        return 0 if self.time_limit is None else int(self.time_limit.sum())

    def frames(self, idx: Tensor) -> tuple[dict[str, Tensor], Tensor]:
        """Observations and actions of frames ``idx`` (for evaluation: the unshifted view of the features)."""
        obs = {k: v[idx] for k, v in self.obs.items()}
        if self.features is not None:
            obs[IMAGE_FEATURES] = self.features[0, idx]
        return obs, self.action[idx]

    def tensors(self) -> dict[str, Tensor]:
        """Every tensor of the buffer by name (what a feature cache file stores)."""
        out = {f"obs.{k}": v for k, v in self.obs.items()}
        out.update(
            action=self.action,
            reward=self.reward,
            done=self.done,
            next_index=self.next_index,
            episode_index=self.episode_index,
        )
        if self.keyframes is not None:
            out["keyframes"] = self.keyframes
        if self.features is not None:
            out["features"] = self.features
        if self.time_limit is not None:
            out["time_limit"] = self.time_limit
        return out

    def select_episodes(self, episodes: Sequence[int]) -> ReplayBuffer:
        """The buffer restricted to whole ``episodes`` (next-frame links stay inside each episode)."""
        keep = self.episode_frames(episodes)
        if keep.numel() == 0:
            raise ValueError(f"none of the episodes {list(episodes)[:10]}... is in the buffer.")
        position = torch.full((len(self),), -1, dtype=torch.long, device=self.device)
        position[keep] = torch.arange(keep.numel(), device=self.device)
        keyframes = None
        if self.keyframes is not None:
            kept = position[self.keyframes]
            keyframes = kept[kept >= 0]
        return ReplayBuffer(
            obs={k: v[keep] for k, v in self.obs.items()},
            action=self.action[keep],
            reward=self.reward[keep],
            done=self.done[keep],
            next_index=position[self.next_index[keep]],
            episode_index=self.episode_index[keep],
            keyframes=keyframes,
            features=self.features[:, keep] if self.features is not None else None,
            time_limit=self.time_limit[keep] if self.time_limit is not None else None,
        )

    @classmethod
    def concat(cls, buffers: Sequence[ReplayBuffer]) -> ReplayBuffer:
        """One buffer of several datasets' buffers; later datasets' episodes are renumbered after the first's."""
        if len(buffers) == 1:
            return buffers[0]
        keys = set(buffers[0].obs)
        if any(set(b.obs) != keys or (b.features is None) != (buffers[0].features is None) for b in buffers):
            raise ValueError("the datasets must provide the same observations to be trained on together.")
        offsets, ep_offsets, frames, episodes = [], [], 0, 0
        for b in buffers:
            offsets.append(frames)
            ep_offsets.append(episodes)
            frames += len(b)
            episodes = max(episodes, int(b.episode_index.max()) + 1 + ep_offsets[-1])
        keyframes = [
            b.keyframes + o for b, o in zip(buffers, offsets, strict=True) if b.keyframes is not None
        ]
        # A dataset without the column keeps its episode ends terminals next to one that has it.
        time_limits = [
            b.time_limit
            if b.time_limit is not None
            else torch.zeros(len(b), dtype=torch.bool, device=b.device)
            for b in buffers
        ]
        return cls(
            obs={k: torch.cat([b.obs[k] for b in buffers]) for k in keys},
            action=torch.cat([b.action for b in buffers]),
            reward=torch.cat([b.reward for b in buffers]),
            done=torch.cat([b.done for b in buffers]),
            next_index=torch.cat([b.next_index + o for b, o in zip(buffers, offsets, strict=True)]),
            episode_index=torch.cat([b.episode_index + o for b, o in zip(buffers, ep_offsets, strict=True)]),
            keyframes=torch.cat(keyframes) if keyframes else None,
            features=(
                torch.cat([b.features for b in buffers], dim=1) if buffers[0].features is not None else None
            ),
            time_limit=(torch.cat(time_limits) if any(b.time_limit is not None for b in buffers) else None),
        )

    @classmethod
    def from_tensors(cls, tensors: dict[str, Tensor], device: torch.device | str) -> ReplayBuffer:
        """The inverse of ``tensors()``, moved to ``device``."""
        t = {k: v.to(device) for k, v in tensors.items()}
        return cls(
            obs={k[len("obs.") :]: v for k, v in t.items() if k.startswith("obs.")},
            action=t["action"],
            reward=t["reward"],
            done=t["done"],
            next_index=t["next_index"],
            episode_index=t["episode_index"],
            keyframes=t.get("keyframes"),
            features=t.get("features"),
            time_limit=t.get("time_limit"),
        )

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
        feature_encoder: FeatureEncoder | None = None,
        image_key: str | None = None,
        goal_key: str | None = None,
    ) -> ReplayBuffer:
        """Decode every frame once (images included) and pre-process it in chunks.

        With ``feature_encoder``, ``image_key`` (and the goal ``goal_key`` that conditions it) are encoded per
        chunk and replaced by the features. Observations the pre-processor derives (``DERIVED_KEYS``: the relief
        around the gripper) are taken from its output, from the unshifted images.
        """
        if feature_encoder is not None and image_key not in obs_keys:
            raise ValueError(
                f"feature_encoder needs the image key among the observations, got {image_key!r}."
            )
        encoded = {image_key, goal_key} if feature_encoder is not None else set()
        kept_keys = [k for k in obs_keys if k not in encoded]
        read_keys = [k for k in obs_keys if k not in DERIVED_KEYS]
        if dataset.delta_timestamps:
            raise ValueError(
                "build the replay buffer from a dataset without delta_timestamps (one frame per item)."
            )
        missing = [k for k in (*read_keys, ACTION, REWARD) if k not in dataset.features]
        if missing:
            raise KeyError(
                f"dataset {dataset.repo_id} lacks {missing}; IQL needs observations, actions and rewards."
            )
        loader = torch.utils.data.DataLoader(
            dataset, batch_size=chunk, shuffle=False, num_workers=num_workers
        )
        parts: dict[str, list[Tensor]] = {}
        desc = "decoding + encoding dataset" if feature_encoder is not None else "decoding dataset"
        for raw in tqdm(loader, desc=desc, unit="chunk", leave=False):
            n = raw[ACTION].shape[0]
            # LeRobot collates (1,)-shaped features to (n,): restore (n, *shape) before the processors.
            batch = {k: _frame_shaped(raw[k], dataset.features[k], n) for k in read_keys}
            batch[ACTION] = _frame_shaped(raw[ACTION], dataset.features[ACTION], n)
            batch[REWARD] = raw[REWARD].reshape(n).float()
            if OBS_IOU in raw:  # IoU(s_t), for the relative-reward step of the pre-processor
                batch[OBS_IOU] = raw[OBS_IOU].reshape(n).float()
            processed = preprocessor(batch)
            if feature_encoder is not None:
                image = processed[image_key].reshape(batch[image_key].shape)
                goal = processed[goal_key].reshape(batch[goal_key].shape) if goal_key else None
                parts.setdefault("features", []).append(feature_encoder(image, goal).to(device))
            for k in kept_keys:
                shape = batch[k].shape if k in batch else (n, -1)
                parts.setdefault(k, []).append(processed[k].reshape(shape).to(device))
            parts.setdefault(ACTION, []).append(processed[ACTION].reshape(batch[ACTION].shape).to(device))
            parts.setdefault(REWARD, []).append(processed[REWARD].reshape(n).float().to(device))
            done = raw[DONE].reshape(n).bool() if DONE in raw else torch.zeros(n, dtype=torch.bool)
            parts.setdefault(DONE, []).append(done.to(device))
            if TRUNCATED in raw:
                parts.setdefault(TRUNCATED, []).append(raw[TRUNCATED].reshape(n).bool().to(device))
            parts.setdefault("episode_index", []).append(raw["episode_index"].reshape(n).to(device))
            if KEYFRAME in raw:
                parts.setdefault(KEYFRAME, []).append(raw[KEYFRAME].reshape(n).bool().to(device))
        data = {k: torch.cat(v, dim=1 if k == "features" else 0) for k, v in parts.items()}
        ep = data["episode_index"]
        n = ep.shape[0]
        idx = torch.arange(n, device=ep.device)
        same_next = torch.zeros(n, dtype=torch.bool, device=ep.device)
        same_next[:-1] = ep[1:] == ep[:-1]
        next_index = torch.where(same_next, idx + 1, idx)
        done = data[DONE] | ~same_next
        # The flag counts on an episode's last frame only (where gymnasium's truncated can be true).
        time_limit = data[TRUNCATED] & ~same_next if TRUNCATED in data else None
        logger.info("Replay buffer: %d frames, %d episodes on %s", n, int(torch.unique(ep).numel()), device)
        return cls(
            obs={k: data[k] for k in kept_keys},
            action=data[ACTION],
            reward=data[REWARD],
            done=done.float(),
            next_index=next_index,
            episode_index=ep,
            keyframes=torch.nonzero(data[KEYFRAME]).squeeze(1) if KEYFRAME in data else None,
            features=data.get("features"),
            time_limit=time_limit,
        )
