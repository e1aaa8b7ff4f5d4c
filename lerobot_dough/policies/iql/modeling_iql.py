"""Goal-conditioned Implicit Q-Learning as a LeRobot policy (thesis 2.3 and 5.3).

Networks (each with its own encoder, as in d3rlpy, so no gradient crosses between actor and critics):
actor pi(a|s), twin critics Q1/Q2(s, a) with a slow target copy, and V(s). One loss for LeRobot's single
optimiser, with the right ``detach``es:

* V (Eq. 2.7): expectile regression of V(s) on min(Q1_target, Q2_target)(s, a).
* Q (Eq. 2.8): MSE of Q_i(s, a) on r' + discount * (1 - done) * V(s'), with r' = reward_scale * r + reward_bias
  and ``done`` also set where the next frame is episode-end padding (it must never bootstrap on itself).
  Time limits (``next.truncated``): an episode cut by its horizon is not over, so the transition into its last
  frame s_T bootstraps from V(s_T) (s_T's frame is the next observation), and s_T's own row, which has no next
  observation, is left out of the losses: d3rlpy's rule (a timed-out episode has one transition fewer than
  frames), rather than a done row that would pull V(s_T) to the hold reward as if the dough could never
  improve. ``IQLConfig.time_limits_as_terminals`` restores the old reading (every episode end a terminal).
* Actor (Eq. 2.10): advantage-weighted log-likelihood, weights exp(beta * (Q_target - V)) clipped at
  ``max_exp_advantage``; Gaussian head (tanh mean, state-independent std) for continuous dims and, for dough
  actions, a 3-way categorical head for the orientation gamma in {-1, 0, 1}.
  ``policy_extraction="ddpg_bc"`` reads the actor from the same critics by TD3+BC's rule instead: the squared
  error to the data's action minus alpha * Q_target(s, mu(s)) / mean|Q_target|.

``update()`` (called by lerobot-train on the unwrapped model after each optimiser step) moves the target
critics towards the online ones; see ``IQLConfig`` for the one update-rate convention.
"""

from __future__ import annotations

import contextlib
import copy
import io
import logging
import math
import sys
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from safetensors.torch import load_file
from torch import Tensor, nn

from lerobot_dough.constants import ACTION, DONE, GAMMA_VALUES, OBS_GOAL, REWARD, TRUNCATED
from lerobot_dough.policies.iql import model_card
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder, mlp, random_shift, size_mismatch
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

N_GAMMA_CLASSES = len(GAMMA_VALUES)
#: Observation key of precomputed image-encoder features (a frozen encoder's output, see
#: ``training/features.py``): when a batch carries it, the networks use it instead of running their image
#: encoder.
IMAGE_FEATURES = "observation.image_features"
#: What ``PreTrainedPolicy.from_pretrained`` prints at every load from a local folder.
_LOCAL_LOAD_LINE = "Loading weights from local directory"
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class ObservationEncoder(nn.Module):
    """Image (goal-conditioned conv encoder) features concatenated with the low-dimensional inputs."""

    def __init__(self, config: IQLConfig) -> None:
        super().__init__()
        self.image_key = config.image_key
        self.goal_key = config.goal_key
        self.low_dim_keys = config.low_dim_keys
        out = 0
        self.image_encoder: GoalConditionedEncoder | None = None
        if self.image_key is not None:
            goal_dim = config.input_features[self.goal_key].shape[0] if self.goal_key else 0
            self.image_encoder = GoalConditionedEncoder(
                config.input_features[self.image_key].shape,
                goal_dim=goal_dim,
                feature_dim=config.encoder_feature_dim,
                channels=config.encoder_channels,
                goal_hidden_dim=config.goal_hidden_dim,
                downsample=config.encoder_downsample,
            )
            out += config.encoder_feature_dim
        for key in self.low_dim_keys:
            out += int(torch.Size(config.input_features[key].shape).numel())
        self.output_dim = out

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        parts = []
        if self.image_encoder is not None:
            features = obs.get(IMAGE_FEATURES)
            if features is None:
                goal = obs[self.goal_key] if self.goal_key else None
                features = self.image_encoder(obs[self.image_key], goal)
            parts.append(features)
        parts += [obs[key].flatten(1) for key in self.low_dim_keys]
        return torch.cat(parts, dim=-1) if len(parts) > 1 else parts[0]


class Critic(nn.Module):
    """Q(s, a) (``action_dim`` > 0) or V(s) (``action_dim`` == 0) on its own observation encoder."""

    def __init__(self, config: IQLConfig, action_dim: int) -> None:
        super().__init__()
        self.encoder = ObservationEncoder(config)
        self.head = mlp(self.encoder.output_dim + action_dim, config.hidden_dims, 1, config.critic_layer_norm)

    def forward(self, obs: dict[str, Tensor], action: Tensor | None = None) -> Tensor:
        h = self.encoder(obs)
        if action is not None:
            h = torch.cat([h, action], dim=-1)
        return self.head(h).squeeze(-1)


class Actor(nn.Module):
    """Gaussian head for the continuous action dims (+ categorical head for gamma when it is discrete)."""

    def __init__(self, config: IQLConfig, action_dim: int) -> None:
        super().__init__()
        self.encoder = ObservationEncoder(config)
        self.gamma_index = config.gamma_index
        self.action_dim = action_dim
        self.continuous_idx = [i for i in range(action_dim) if i != self.gamma_index]
        width = config.hidden_dims[-1] if config.hidden_dims else self.encoder.output_dim
        body = (
            mlp(self.encoder.output_dim, config.hidden_dims[:-1], width)
            if config.hidden_dims
            else nn.Identity()
        )
        self.body = nn.Sequential(body, nn.ReLU()) if config.hidden_dims else body
        n_cont = len(self.continuous_idx)
        self.mean = nn.Linear(width, n_cont)
        self.log_std = nn.Parameter(torch.zeros(n_cont))
        self.logits = nn.Linear(width, N_GAMMA_CLASSES) if self.gamma_index is not None else None
        self.log_std_min, self.log_std_max = config.log_std_min, config.log_std_max

    def forward(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor | None]:
        """-> (tanh mean of the continuous dims, their std, gamma logits or None)."""
        return self._heads(self.body(self.encoder(obs)))

    def _heads(self, h: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        std = self.log_std.clamp(self.log_std_min, self.log_std_max).exp()
        logits = self.logits(h) if self.logits is not None else None
        mean = torch.tanh(self.mean(h))
        return mean, std, logits

    def log_prob(self, obs: dict[str, Tensor], action: Tensor) -> tuple[Tensor, Tensor]:
        """Log-likelihood of dataset actions, and the deterministic action for the same observations."""
        mean, std, logits = self(obs)
        cont = self._continuous(action)
        # Normal log-density written out: torch.distributions' argument checks cost more than the maths.
        logp = (-0.5 * ((cont - mean) / std).square() - std.log() - _HALF_LOG_2PI).sum(-1)
        if logits is not None:
            target = gamma_to_class(action[:, self.gamma_index])
            logp = logp + torch.gather(F.log_softmax(logits, -1), 1, target[:, None]).squeeze(1)
        return logp, self._assemble(mean, logits)

    def apply_deadband(self, action: Tensor, deadband: float) -> Tensor:
        """``action`` with its continuous (relative) steps smaller than ``deadband`` set to 0."""
        small = action.abs() < deadband
        if self.gamma_index is not None:
            small[:, self.gamma_index] = False  # the orientation step is a class, -1, 0 or 1
        return torch.where(small, torch.zeros_like(action), action)

    def ddpg_bc_terms(self, obs: dict[str, Tensor], action: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """TD3+BC's data term per sample, the actor's action for the critics and its deterministic action.

        The data term is the squared error of the Gaussian mean (TD3+BC's pull to the data) plus the
        orientation's cross-entropy; the std, which the rule does not use, keeps its log-likelihood with the
        mean held fixed, so that sampled actions stay meaningful. The critics get the mean with the data's
        orientation: the Q term moves the continuous dims, the categorical head is cloned.
        """
        mean, std, logits = self(obs)
        cont = self._continuous(action)
        data_term = (cont - mean).square().sum(-1)
        data_term = data_term + (0.5 * ((cont - mean.detach()) / std).square() + std.log()).sum(-1)
        g = self.gamma_index
        if logits is None or g is None:
            return data_term, mean, mean.detach()
        target = gamma_to_class(action[:, g])
        data_term = data_term + F.cross_entropy(logits, target, reduction="none")
        q_action = torch.cat([mean[:, :g], action[:, g : g + 1], mean[:, g:]], dim=1)
        return data_term, q_action, self._assemble(mean.detach(), logits)

    def act(self, obs: dict[str, Tensor]) -> Tensor:
        """Deterministic action: the Gaussian mean and the most likely orientation class."""
        mean, _, logits = self(obs)
        return self._assemble(mean, logits)

    # Slices and a concatenation rather than a list index and an indexed write: the same values, and a
    # graph Inductor's CPU code generator compiles (it fails on the gather with a constant index list).
    def _continuous(self, action: Tensor) -> Tensor:
        g = self.gamma_index
        return action if g is None else torch.cat([action[:, :g], action[:, g + 1 :]], dim=1)

    def _assemble(self, mean: Tensor, logits: Tensor | None) -> Tensor:
        if logits is None:
            return mean
        g = self.gamma_index
        gamma = logits.argmax(-1, keepdim=True).to(mean.dtype) - 1.0
        return torch.cat([mean[:, :g], gamma, mean[:, g:]], dim=1)


def gamma_to_class(gamma: Tensor) -> Tensor:
    """Orientation values {-1, 0, 1} (possibly off by float noise) -> class indices {0, 1, 2}."""
    return (torch.round(gamma).clamp(-1, 1) + 1).long()


def expectile_loss(diff: Tensor, expectile: float, valid: Tensor | None = None) -> Tensor:
    """Eq. 2.4 with u = target - prediction: |tau - 1(u < 0)| * u**2, averaged (over the ``valid`` samples)."""
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return masked_mean(weight * diff.square(), valid)


def masked_mean(x: Tensor, valid: Tensor | None) -> Tensor:
    """The mean of ``x`` over the samples where ``valid`` is 1 (all of them without a mask)."""
    if valid is None:
        return x.mean()
    return (x * valid).sum() / valid.sum().clamp(min=1.0)


class IQLPolicy(PreTrainedPolicy):
    """Goal-conditioned IQL (see the module docstring)."""

    config_class = IQLConfig
    name = "iql"
    #: The scalars ``compute_loss`` reports, in this order.
    METRICS = (
        "v_loss",
        "q_loss",
        "actor_loss",
        "q_mean",
        "q_max",
        "v_mean",
        "q_bound",
        "adv_mean",
        "weight_mean",
        "action_mae",
    )

    def __init__(self, config: IQLConfig, **kwargs: Any) -> None:
        # LeRobot's make_policy passes dataset_stats / dataset_meta: normalisation lives in the processors.
        super().__init__(config)
        config.resolve_action_mode()
        config.add_derived_features()
        config.validate_features()
        self.config = config
        action_dim = int(config.action_feature.shape[0])
        self.action_dim = action_dim
        self.actor = Actor(config, action_dim)
        self.q1 = Critic(config, action_dim)
        self.q2 = Critic(config, action_dim)
        self.value = Critic(config, 0)
        self.q1_target = copy.deepcopy(self.q1).requires_grad_(False)
        self.q2_target = copy.deepcopy(self.q2).requires_grad_(False)
        # Largest |scaled reward| seen so far: the critics' r/(1-discount) bound is logged against it.
        self.register_buffer("reward_abs_max", torch.zeros(()))
        if config.pretrained_encoder_path:
            self.load_pretrained_encoder(config.pretrained_encoder_path, freeze=config.freeze_encoder)
        # The training dataset, for the model card (LeRobot's make_policy hands its metadata over).
        meta = kwargs.get("dataset_meta")
        self._card_datasets = [model_card.dataset_summary(meta)] if meta is not None else []
        if meta is not None and TRUNCATED not in meta.features and not config.time_limits_as_terminals:
            logger.info(
                "The dataset has no %s column (recorded before time limits were stored): every episode end is"
                " read as a terminal, as before.",
                TRUNCATED,
            )

    # --- Construction helpers ------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: IQLConfig | None = None, **kwargs
    ):
        """Load a checkpoint; the encoder weights are in it, so the pre-training file is not read again."""
        if config is None:
            config = IQLConfig.from_pretrained(pretrained_name_or_path, **kwargs)
        encoder_path, config.pretrained_encoder_path = config.pretrained_encoder_path, None
        # LeRobot prints "Loading weights from local directory" (print, not logging) at every local load: one
        # line per checkpoint and evaluation worker, hundreds in a study. That line is dropped, anything else
        # printed is passed on.
        with contextlib.redirect_stdout(io.StringIO()) as printed:
            policy = super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)
        kept = [
            line for line in printed.getvalue().splitlines(keepends=True) if line.strip() != _LOCAL_LOAD_LINE
        ]
        sys.stdout.write("".join(kept))
        policy.config.pretrained_encoder_path = encoder_path
        if encoder_path and config.freeze_encoder:
            policy.freeze_image_encoders()
        return policy

    # --- Model card (model_card.py) -------------------------------------------------------------------------
    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        """LeRobot's save (config + weights), then the dough model card beside them (``README.md``)."""
        super()._save_pretrained(save_directory, state_dict=state_dict)
        model_card.write_model_card(save_directory, self.config, datasets=self._card_datasets)

    def generate_model_card(
        self,
        dataset_repo_id: str,
        model_type: str,
        license: str | None,
        tags: list[str] | None,
        cfg: Any = None,
        dataset_meta: Any = None,
    ) -> Any:
        """The card ``push_model_to_hub`` uploads: the dough card with the Hub repo id in its commands."""
        if not model_card.is_dough_policy(self.config):
            return super().generate_model_card(dataset_repo_id, model_type, license, tags, cfg, dataset_meta)
        if dataset_meta is not None:
            datasets = [model_card.dataset_summary(dataset_meta)]
        else:
            datasets = self._card_datasets or [{"repo_id": dataset_repo_id, "episodes": None, "tasks": []}]
        train = None
        if cfg is not None:
            train = {"trainer": "train_config.json", "steps": cfg.steps, "batch_size": cfg.batch_size}
            train["seed"] = cfg.seed
        card = model_card.build_model_card(
            self.config,
            policy_path=self.config.repo_id or "<hf_user>/<policy_repo_id>",
            datasets=datasets,
            train=train,
            license=license,
            tags=tags,
        )
        card.validate()  # as LeRobot's card: the Hub checks the metadata before the upload
        return card

    def _networks(self) -> list[nn.Module]:
        return [self.actor, self.q1, self.q2, self.value, self.q1_target, self.q2_target]

    def load_pretrained_encoder(self, path: str | Path, freeze: bool = False) -> None:
        """Initialise every network's image encoder from a `lerobot-dough pretrain` safetensors file."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"pretrained encoder weights not found: {path}")
        if self.actor.encoder.image_encoder is None:
            raise ValueError("pretrained_encoder_path is set, but this policy has no image input to encode.")
        state = load_file(str(path))
        # Sizes first, in one line: load_state_dict would list every mismatched tensor of every network.
        mismatch = size_mismatch(self.actor.encoder.image_encoder, state)
        if mismatch is not None:
            raise DoughUserError(
                f"--policy.pretrained_encoder_path={path} does not fit this policy's image encoder: {mismatch}"
            )
        for net in self._networks():
            try:
                net.encoder.image_encoder.load_state_dict(state, strict=True)
            except RuntimeError as e:
                raise ValueError(f"{path} does not match this policy's image encoder: {e}") from e
        if freeze:
            self.freeze_image_encoders()
        logger.info("Loaded pre-trained image encoder from %s (frozen=%s)", path, freeze)

    def freeze_image_encoders(self) -> None:
        for net in self._networks():
            if net.encoder.image_encoder is not None:
                net.encoder.image_encoder.requires_grad_(False)

    def shared_frozen_encoder(self) -> GoalConditionedEncoder:
        """The one image encoder all networks share, frozen: what makes cached features exact.

        Raises if an encoder is trainable or the networks' encoders differ (features computed once would then
        not be what each network computes).
        """
        encoders = [net.encoder.image_encoder for net in self._networks()]
        if encoders[0] is None:
            raise ValueError("this policy has no image input: there are no image features to cache.")
        if any(p.requires_grad for enc in encoders for p in enc.parameters()):
            raise ValueError(
                "cached image features need a frozen encoder: set --policy.pretrained_encoder_path and "
                "--policy.freeze_encoder=true (or train end to end on images with --cache_features=false)."
            )
        reference = encoders[0].state_dict()
        for enc in encoders[1:]:
            if any(not torch.equal(reference[k], v) for k, v in enc.state_dict().items()):
                raise ValueError("the networks' frozen image encoders differ: features cannot be shared.")
        return encoders[0]

    # --- LeRobot API ---------------------------------------------------------------------------------------
    def get_optim_params(self) -> list[nn.Parameter]:
        online = [self.actor, self.q1, self.q2, self.value]
        return [p for net in online for p in net.parameters() if p.requires_grad]

    def reset(self) -> None:
        """IQL is reactive (no observation history or action queue): nothing to clear."""

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """Deterministic action in the policy's (normalised, relative for dough) action space."""
        missing = [key for key in self._input_keys() if key not in batch]
        if missing:
            hint = (
                " (name the goal as the task: lerobot-rollout --task=<task or goal>)"
                if OBS_GOAL in missing
                else ""
            )
            raise KeyError(f"IQL policy inputs {missing} are missing from the batch {sorted(batch)}{hint}")
        obs = {key: batch[key] for key in self._input_keys()}
        for key, x in obs.items():
            shape = tuple(self.config.input_features[key].shape)
            if x.ndim == len(shape):
                x = x.unsqueeze(0)
            obs[key] = x.reshape(x.shape[0], *shape) if shape == (1,) else x
        action = self.actor.act(obs)
        if self.config.deadband > 0:
            action = self.actor.apply_deadband(action, self.config.deadband)
        return action

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict[str, float]]:
        """LeRobot training batch (observations with a [current, next] time axis) -> loss, logged scalars."""
        if reduction != "mean":
            raise ValueError("IQL combines three losses per batch; only reduction='mean' is supported.")
        obs, next_obs, action, reward, done = self.split_batch(batch)
        valid = self.time_limit_mask(batch, reward)
        loss, metrics = self.compute_loss(obs, next_obs, action, reward, done, valid=valid)
        return loss, {key: float(value) for key, value in metrics.items()}

    def update(self) -> None:
        """Soft target update: target <- (1 - rate) * target + rate * online (acts on the unwrapped model)."""
        rate = self.config.target_update_rate
        with torch.no_grad():
            for online, target in ((self.q1, self.q1_target), (self.q2, self.q2_target)):
                t_params = list(target.parameters())
                torch._foreach_lerp_(t_params, [p.detach() for p in online.parameters()], rate)

    # --- IQL -------------------------------------------------------------------------------------------------
    def _input_keys(self) -> list[str]:
        enc = self.actor.encoder
        keys = list(enc.low_dim_keys)
        if enc.image_key:
            keys.append(enc.image_key)
        if enc.goal_key:
            keys.append(enc.goal_key)
        return keys

    def split_batch(self, batch: dict[str, Tensor]) -> tuple[dict, dict, Tensor, Tensor, Tensor]:
        """Split observations into s and s' along the time axis; done also where s' is episode-end padding."""
        obs, next_obs = {}, {}
        next_pad = None
        for key in self._input_keys():
            if key not in batch:
                raise KeyError(f"IQL batch is missing {key!r} (have {sorted(batch)}).")
            x = batch[key]
            shape = tuple(self.config.input_features[key].shape)
            if x.ndim == 2 and shape == (1,):
                x = x.unsqueeze(-1)  # LeRobot collates (1,)-shaped features without their last axis
            if x.ndim != len(shape) + 2 or x.shape[1] != 2:
                raise ValueError(
                    f"{key} has shape {tuple(x.shape)}; IQL needs (B, 2, ...) [current, next] observations "
                    "(observation_delta_indices=[0, 1])."
                )
            obs[key], next_obs[key] = x[:, 0], x[:, 1]
            pad = batch.get(f"{key}_is_pad")
            if pad is not None:
                next_pad = pad[:, 1] if next_pad is None else next_pad | pad[:, 1]
        if REWARD not in batch:
            raise KeyError(f"IQL needs rewards: the dataset has no {REWARD!r} column.")
        action = batch[ACTION]
        b = next(iter(obs.values())).shape[0]
        if self.action_dim == 1 and action.numel() == b:
            # 1-d actions are collated to (B,), and the batch-dim step may have made that (1, B).
            action = action.reshape(b, 1)
        if action.shape != (b, self.action_dim):
            raise ValueError(f"{ACTION} must be (B, {self.action_dim}), got {tuple(action.shape)}.")
        reward = batch[REWARD].reshape(b).to(action.dtype)
        done = (
            batch[DONE].reshape(b).bool()
            if DONE in batch
            else torch.zeros(b, dtype=torch.bool, device=action.device)
        )
        if next_pad is not None:
            done = done | next_pad.reshape(b).bool()
        return obs, next_obs, action, reward, done.to(action.dtype)

    def time_limit_mask(self, batch: dict[str, Tensor], reward: Tensor) -> Tensor | None:
        """1 for the rows to train on, 0 for the last frame s_T of an episode cut by a time limit (its
        ``next.truncated`` row: no next observation; the row before it bootstraps from V(s_T)); None when
        nothing is left out (``time_limits_as_terminals``, or a dataset without the column: LeRobot's
        pre-processor then hands a plain ``False`` over)."""
        truncated = batch.get(TRUNCATED)
        if self.config.time_limits_as_terminals or not isinstance(truncated, Tensor):
            return None
        return 1.0 - truncated.reshape(reward.shape[0]).to(reward.dtype)

    def _augment(self, obs: dict[str, Tensor]) -> dict[str, Tensor]:
        key = self.actor.encoder.image_key
        if key is None or key not in obs or not self.training or self.config.random_shift_pad <= 0:
            return obs  # no image (cached features were shifted when they were computed)
        return {**obs, key: random_shift(obs[key], self.config.random_shift_pad)}

    def compute_loss(
        self,
        obs: dict[str, Tensor],
        next_obs: dict[str, Tensor],
        action: Tensor,
        reward: Tensor,
        done: Tensor,
        update_reward_bound: bool = True,
        valid: Tensor | None = None,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """The summed IQL loss and detached metric tensors (no host sync: the caller decides when to read).

        ``update_reward_bound=False`` leaves the ``reward_abs_max`` buffer alone (a function transformed by
        ``torch.func`` may not mutate it): the caller then calls ``track_reward_bound`` itself first.
        ``valid`` (1 = train on the row, 0 = leave it out; see ``time_limit_mask``) averages the losses over
        the valid rows only; the fast trainer never samples such rows and passes None.
        """
        cfg = self.config
        obs, next_obs = self._augment(obs), self._augment(next_obs)
        if update_reward_bound:
            self.track_reward_bound(reward)
        reward = reward * cfg.reward_scale + cfg.reward_bias
        with torch.no_grad():
            target_q = torch.minimum(self.q1_target(obs, action), self.q2_target(obs, action))
            td_target = reward + cfg.discount * (1.0 - done) * self.value(next_obs)

        v = self.value(obs)
        v_loss = expectile_loss(target_q - v, cfg.expectile, valid)

        q1, q2 = self.q1(obs, action), self.q2(obs, action)
        if valid is None:
            q_loss = F.mse_loss(q1, td_target) + F.mse_loss(q2, td_target)
        else:
            q_loss = masked_mean((q1 - td_target).square() + (q2 - td_target).square(), valid)

        advantage = target_q - v.detach()
        if cfg.policy_extraction == "ddpg_bc":
            data_term, q_action, pred_action = self.actor.ddpg_bc_terms(obs, action)
            # The target critics: their weights are no trainable parameters, so this term's gradient reaches
            # the actor only (the online critics would be pulled by it through the one shared optimiser).
            q_pi = torch.minimum(self.q1_target(obs, q_action), self.q2_target(obs, q_action))
            scale = cfg.ddpg_bc_alpha / q_pi.detach().abs().mean().clamp(min=1e-6)
            actor_loss = masked_mean(data_term - scale * q_pi, valid)
            weight = torch.ones_like(advantage)  # no advantage weights in this rule
        else:
            weight = torch.exp(cfg.beta * advantage).clamp(max=cfg.max_exp_advantage)
            log_prob, pred_action = self.actor.log_prob(obs, action)
            actor_loss = -masked_mean(weight * log_prob, valid)

        loss = v_loss + q_loss + actor_loss
        q_min = torch.minimum(q1, q2).detach()
        values = (
            v_loss.detach(),
            q_loss.detach(),
            actor_loss.detach(),
            q_min.mean(),
            q_min.max(),
            v.detach().mean(),
            self.reward_abs_max / (1.0 - cfg.discount),
            advantage.mean(),
            weight.mean(),
            (pred_action.detach() - action).abs().mean(),
        )
        metrics = dict(zip(self.METRICS, values, strict=True))
        return loss, metrics

    @torch.no_grad()
    def track_reward_bound(self, reward: Tensor) -> None:
        """Keep the largest |scaled reward| seen (the critics' r/(1-discount) bound is logged against it)."""
        scaled = reward * self.config.reward_scale + self.config.reward_bias
        self.reward_abs_max.copy_(torch.maximum(self.reward_abs_max, scaled.abs().max()))

    @torch.no_grad()
    def action_mae(self, obs: dict[str, Tensor], action: Tensor) -> Tensor:
        """Per-dimension mean absolute error of the deterministic actions (thesis Fig. 5.11), policy space."""
        return (self.actor.act(obs) - action).abs().mean(0)
