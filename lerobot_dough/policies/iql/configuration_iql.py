"""Configuration of the goal-conditioned IQL policy (``--policy.type=iql``).

Implicit Q-Learning (thesis 2.3, Eqs. 2.7-2.10) with the thesis's defaults (expectile ``tau`` 0.9, AWR inverse
temperature ``beta`` 5, batch 64; not the IQL paper's 0.7 / 3 on locomotion, docs/policy.md) and the stabilisers the thesis's runs lacked (its critics diverged): reward
scaling, a clipped exponentiated advantage, LayerNorm critics, a slow target network with done masking and
DrQ-style random shifts.

Target-network convention (one, everywhere): after every optimiser step
``target <- (1 - target_update_rate) * target + target_update_rate * online``, i.e. the rate weighs the
*online* network, exactly like the thesis's Eq. 2.9 (``alpha``) and d3rlpy's ``tau``. The thesis's
``alpha = 0.00005`` is therefore ``target_update_rate=5e-5`` (a target that lags ~20k steps); the default
0.005 (~200 steps) is the value IQL's authors, CORL and d3rlpy use. (LeRobot's TD-MPC "momentum" is the other
convention: momentum = 1 - target_update_rate.)

Dough actions ``<x, y, gamma, d>``: when the dataset's action names are the dough cell's (``ACTION_NAMES``),
``dough_actions`` switches on (auto) and the policy learns *relative* actions (thesis 5.1.3; the post-processor
adds the state back, so the policy hands out absolute actions like every other), with the gripper
orientation ``gamma`` as a 3-way categorical head (classes -1, 0, +1, trained with the same AWR weights) and a
Gaussian head for the continuous ``x, y, d``. Any other dataset (e.g. a low-dimensional gymnasium task) gets
a plain Gaussian actor on min-max-normalised actions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig, LRSchedulerConfig

from lerobot_dough.constants import (
    ACTION,
    ACTION_DIM,
    ACTION_NAMES,
    GAMMA_INDEX,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_IOU,
    OBS_RELIEF,
)
from lerobot_dough.utils.errors import DoughUserError

#: Dataset bookkeeping columns that look like observations but are no policy input (envs do not provide them).
NON_INPUT_KEYS: tuple[str, ...] = (OBS_IOU,)

#: ``relief_frame`` values (``relief.py``): the image's columns, or a window centred on the gripper.
RELIEF_FRAMES: tuple[str, ...] = ("image", "gripper")
#: Samples per relief in the window: about one per image column (128 px over 1.5 widths: 1.2 px apart).
RELIEF_SAMPLES: int = GOAL_WIDTH
#: Length of ``observation.relief``: the dough's relief (or window), then the goal's.
RELIEF_DIM: int = 2 * RELIEF_SAMPLES
#: Policy extraction rules of ``IQLConfig.policy_extraction``.
POLICY_EXTRACTIONS: tuple[str, ...] = ("awr", "ddpg_bc")
#: Learning-rate schedules of ``optimizer_lr_schedule``.
LR_SCHEDULES: tuple[str, ...] = ("constant", "cosine")

#: ``output_to`` values of the post-processor.
OUTPUT_ABSOLUTE = "absolute"
OUTPUT_RELATIVE = "relative"


@PreTrainedConfig.register_subclass("iql")
@dataclass
class IQLConfig(PreTrainedConfig):
    """IQL hyper-parameters, network sizes and the action conventions (see the module docstring).

    Attributes are grouped as: inputs/normalisation, dough action handling (None = decide from the action
    names), networks, IQL (thesis 2.3, 5.3), stabilisers, contrastive pre-trained encoder, optimiser (one Adam
    over actor, twin Q and V, as LeRobot's training loop expects). The fields inherited from LeRobot's
    ``PreTrainedConfig`` that it leaves undescribed are re-declared with its defaults, to describe them in
    ``--help`` (draccus reads the comment above a field; section headings would become a field's help, so the
    groups are listed here instead).
    """

    # Observation steps per decision; IQL uses exactly 1.
    n_obs_steps: int = 1
    # Policy inputs (key -> feature type and shape); filled from the dataset when empty, None = infer them.
    input_features: dict[str, PolicyFeature] | None = field(default_factory=dict)
    # Policy outputs (the action feature); filled from the dataset when empty.
    output_features: dict[str, PolicyFeature] | None = field(default_factory=dict)
    # Push the trained policy to the Hub after training (checked before it starts): lerobot-train needs
    # --policy.repo_id with it, lerobot-dough train pushes when --policy.repo_id is given.
    push_to_hub: bool = True
    # Hub repo id (user/name) the policy is pushed to.
    repo_id: str | None = None
    # License written into the Hub model card; None = apache-2.0.
    license: str | None = None
    # Normalisation per feature type (VISUAL | STATE | ENV | ACTION -> IDENTITY | MEAN_STD | MIN_MAX). Images
    # arrive as float in [0, 1] and the encoder centres them itself; Gaussian means are tanh-squashed, so
    # actions live in [-1, 1]. Dough actions already do (the relative ones by construction):
    # `resolve_action_mode` switches ACTION to IDENTITY for them.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    # Filled by LeRobot's `make_policy` from the dataset's action names (used to detect dough actions).
    action_feature_names: list[str] | None = None

    # Dough <x, y, gamma, d> actions: relative conversion + categorical gamma head. None = auto (decided
    # from the action names).
    dough_actions: bool | None = None
    # Learn relative actions (thesis 5.1.3); the pre-processor converts the dataset's absolute ones.
    relative_actions: bool = True
    # Read and ignored (kept so that older checkpoints' config.json still parse): the post-processor always
    # hands out absolute actions, adding observation.state back to the relative ones.
    output_to: str = OUTPUT_ABSOLUTE
    # Removed (a mixture-of-Gaussians actor): read only so that older checkpoints' config.json still parse;
    # one that used it is refused with the reason.
    actor_components: int = 1
    # Removed (a hold-or-move actor head): read only so that older checkpoints' config.json still parse; one
    # that used it is refused with the reason.
    hold_head: bool = False

    # Output features of the goal-conditioned convolutional encoder (thesis 5.3: 16).
    encoder_feature_dim: int = 16
    # Channels of the four stride-2 conv blocks (128 px -> 8 px).
    encoder_channels: tuple[int, ...] = (32, 32, 64, 64)
    # Hidden width of the goal MLP that produces the FiLM scales/shifts.
    goal_hidden_dim: int = 128
    # The encoder reads images at 1/N of their side (area average): 2 = 64 px from 128 px, about 4x cheaper.
    encoder_downsample: int = 1
    # Also give the heads the dough's and the goal's reliefs around the gripper (``observation.relief``, read
    # from the image by the reward's mask in the pre-processor; ``relief.py``): the dough's place and shape to
    # a pixel, which the encoder's features are not.
    relief_input: bool = False
    # The relief's frame: "image" (the image's columns) or "gripper" (a window centred on the gripper's x).
    relief_frame: str = "image"
    # Hidden layers of the actor / Q / V heads (on the encoder features + low-dim inputs).
    hidden_dims: tuple[int, ...] = (256, 256)
    # LayerNorm after every hidden layer of the critics (Q, V): keeps their targets from running away (the
    # thesis's runs diverged without; the IQL paper has none: false).
    critic_layer_norm: bool = True
    # Relative steps smaller than this in x, y or d are executed as no step in that dim (0 = off; at execution
    # only, training is unchanged): the Gaussian mean averages a state's hold with its neighbours' moves into
    # small steps that add up over an episode into strokes that spoil a shape already made.
    deadband: float = 0.0
    # Lower bound of the Gaussian head's state-independent log-std.
    log_std_min: float = -5.0
    # Upper bound of the Gaussian head's state-independent log-std.
    log_std_max: float = 2.0

    # IQL discount factor gamma of the TD target (thesis 2.3).
    discount: float = 0.99
    # Expectile of the V regression on the target Q (Eq. 2.7). 0.9 is the thesis's; the IQL paper uses 0.7 on
    # locomotion and 0.9 on AntMaze.
    expectile: float = 0.9
    # AWR inverse temperature (Eq. 2.10). 5 is the thesis's; the IQL paper uses 3 on locomotion, 10 on AntMaze.
    beta: float = 5.0
    # Rate of the soft target update, weighing the online network (see the module docstring).
    target_update_rate: float = 0.005
    # Treat an episode cut by a time limit (``next.truncated``: a horizon or step limit) as a true end, as
    # before that column existed: its last frame s_T then trains as a done transition and V(s_T) is pulled to
    # its hold reward. False (default): s_T is only the next observation of the transition into it, which
    # bootstraps from V(s_T); the frame's own hold row has no next observation and is left out (d3rlpy's rule
    # for a timed-out episode). Both trainers read this one setting.
    time_limits_as_terminals: bool = False

    # r' = reward_scale * r + reward_bias before the TD target (Q is then bounded by max|r'| / (1 - discount))
    reward_scale: float = 1.0
    # Added to the scaled reward before the TD target (see reward_scale).
    reward_bias: float = 0.0
    # Train on IoU *changes* r = IoU(s_{t+1}) - IoU(s_t) (thesis 5.1.3) instead of the stored IoU(s_{t+1}):
    # the pre-processor converts ``next.reward`` with the dataset's ``observation.iou``.
    relative_rewards: bool = False
    # How the actor is read from the critics: "awr" (IQL's advantage-weighted regression, Eq. 2.10) or
    # "ddpg_bc" (TD3+BC's rule on IQL's critics: maximise Q(s, mu(s)) / mean|Q| next to a squared-error pull
    # to the data's action). AWR only re-weights the data's actions; DDPG+BC can follow the critic to actions
    # near the data that the data does not hold (Park et al. 2024, "Is value learning really the main
    # bottleneck in offline RL?").
    policy_extraction: str = "awr"
    # Weight alpha of the Q term with policy_extraction="ddpg_bc" (TD3+BC: 2.5; 0 = plain squared-error BC).
    ddpg_bc_alpha: float = 2.5
    # Upper clip of exp(beta * advantage) (IQL, CORL and d3rlpy all use 100).
    max_exp_advantage: float = 100.0
    # DrQ random-shift padding in pixels for training images (0 = off); 4 px at 128 px as in DrQ-v2.
    random_shift_pad: int = 4

    # Contrastive pre-trained encoder: safetensors written by `lerobot-dough pretrain`; every network's image
    # encoder starts from it.
    pretrained_encoder_path: str | None = None
    # Keep the pre-trained image encoders frozen (True) or fine-tune them with IQL (False).
    freeze_encoder: bool = False

    # Learning rate of the one Adam over actor, twin Q and V.
    optimizer_lr: float = 3e-4
    # "constant", or "cosine": from optimizer_lr down to 0 over the run's steps, no warm-up (the IQL paper's
    # actor schedule; LeRobot's cosine_annealing_with_warmup, so lerobot-train applies it too). The decay
    # lets the heads settle instead of ending on one noisy step at the full rate (docs/results).
    optimizer_lr_schedule: str = "constant"
    # Gradient-norm clip of that Adam step (10, the thesis's; the IQL paper clips nothing: 0 turns it off).
    optimizer_grad_clip_norm: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.expectile < 1.0:
            raise ValueError(f"expectile must lie in (0, 1), got {self.expectile}.")
        if not 0.0 < self.target_update_rate <= 1.0:
            raise ValueError(f"target_update_rate must lie in (0, 1], got {self.target_update_rate}.")
        if not 0.0 <= self.discount < 1.0:
            raise ValueError(f"discount must lie in [0, 1), got {self.discount}.")
        if self.relief_frame not in RELIEF_FRAMES:
            raise ValueError(f"relief_frame must be one of {RELIEF_FRAMES}, got {self.relief_frame!r}.")
        if self.beta < 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}.")
        if self.policy_extraction not in POLICY_EXTRACTIONS:
            raise ValueError(
                f"policy_extraction must be one of {POLICY_EXTRACTIONS}, got {self.policy_extraction!r}."
            )
        if self.optimizer_lr_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"optimizer_lr_schedule must be one of {LR_SCHEDULES}, got {self.optimizer_lr_schedule!r}."
            )
        if not 0.0 <= self.deadband < 1.0:
            raise ValueError(f"deadband must lie in [0, 1), got {self.deadband}.")
        if self.ddpg_bc_alpha < 0:
            raise ValueError(f"ddpg_bc_alpha must be >= 0, got {self.ddpg_bc_alpha}.")
        if self.actor_components != 1 or self.hold_head:
            raise ValueError(
                "this checkpoint uses a removed actor option "
                f"(actor_components={self.actor_components}, hold_head={self.hold_head}): its actor head no "
                "longer exists; retrain it with this version (one Gaussian, no hold head)."
            )
        if self.output_to not in (OUTPUT_ABSOLUTE, OUTPUT_RELATIVE):
            raise ValueError(
                f"output_to must be {OUTPUT_ABSOLUTE!r} or {OUTPUT_RELATIVE!r}, got {self.output_to!r}."
            )
        if self.encoder_feature_dim < 1 or not self.encoder_channels:
            raise ValueError("encoder_feature_dim must be >= 1 and encoder_channels non-empty.")
        if self.encoder_downsample < 1:
            raise ValueError(f"encoder_downsample must be >= 1, got {self.encoder_downsample}.")
        if self.random_shift_pad < 0:
            raise ValueError(f"random_shift_pad must be >= 0, got {self.random_shift_pad}.")
        if self.n_obs_steps != 1:
            raise ValueError(f"IQL uses one observation step, got n_obs_steps={self.n_obs_steps}.")
        if self.dough_actions:
            self._apply_dough_normalization()

    # --- Dough action mode ---------------------------------------------------------------------------------
    def set_dataset_feature_metadata(self, features: dict[str, dict]) -> None:
        """Hook LeRobot's `make_policy` calls with the dataset features: resolves the auto action mode."""
        names = features.get(ACTION, {}).get("names")
        if names is not None and self.action_feature_names is None:
            self.action_feature_names = list(names)
        self.resolve_action_mode()

    def resolve_action_mode(self) -> None:
        """Decide `dough_actions` from the action names when left on auto, and set the matching normalisation."""
        if self.dough_actions is None:
            self.dough_actions = self.action_feature_names is not None and tuple(
                self.action_feature_names
            ) == tuple(ACTION_NAMES)
        if self.dough_actions:
            self._apply_dough_normalization()

    def _apply_dough_normalization(self) -> None:
        # Dough actions (absolute and relative) already lie in [-1, 1] with gamma in {-1, 0, 1}: min-max
        # statistics of *absolute* actions would be wrong for the relative ones the network sees.
        self.normalization_mapping = {**self.normalization_mapping, "ACTION": NormalizationMode.IDENTITY}

    @property
    def uses_relative_actions(self) -> bool:
        return bool(self.dough_actions) and self.relative_actions

    @property
    def gamma_index(self) -> int | None:
        """Index of the discrete orientation in the action vector (None: all actions continuous)."""
        return GAMMA_INDEX if self.dough_actions else None

    # --- Features --------------------------------------------------------------------------------------------
    @property
    def image_key(self) -> str | None:
        """The one camera the encoder sees (``observation.image`` preferred)."""
        keys = list(self.image_features)
        if not keys:
            return None
        return OBS_IMAGE if OBS_IMAGE in keys else keys[0]

    @property
    def goal_key(self) -> str | None:
        """The goal vector that conditions the image encoder (FiLM); None without an image or goal."""
        if self.image_key is None or not self.input_features or OBS_GOAL not in self.input_features:
            return None
        return OBS_GOAL

    @property
    def low_dim_keys(self) -> list[str]:
        """Vector inputs concatenated into the heads' input (state, env state, and the goal when no image)."""
        if not self.input_features:
            return []
        return [
            key
            for key, ft in self.input_features.items()
            if ft.type in (FeatureType.STATE, FeatureType.ENV)
            and key != self.goal_key
            and key not in NON_INPUT_KEYS
        ]

    def add_derived_features(self) -> None:
        """Declare the inputs the pre-processor derives from the dataset's (``observation.relief``)."""
        if self.relief_input and self.input_features and OBS_RELIEF not in self.input_features:
            self.input_features[OBS_RELIEF] = relief_feature()

    def validate_features(self) -> None:
        _check_training_push(self)  # lerobot-train --resume: before the first step (see get_optimizer_preset)
        if not self.input_features:
            raise ValueError("IQL needs input features (an image and/or state vectors); none were given.")
        if self.action_feature is None:
            raise ValueError(f"IQL needs an {ACTION!r} output feature.")
        if self.image_key is None and not self.low_dim_keys:
            raise ValueError(f"IQL found no usable inputs in {list(self.input_features)}.")
        if self.image_key is not None:
            shape = self.image_features[self.image_key].shape
            if len(shape) != 3 or shape[1] != shape[2]:
                # A display-size camera column is what LeRobot's own recorders write: name the way in.
                raise DoughUserError(
                    f"IQL's encoder takes square (C, H, W) images, got {tuple(shape)} for {self.image_key}: "
                    "make a dough dataset (square policy image, goal, reward) from this one with `lerobot-dough "
                    "label --repo_id=<dataset> --root=<its folder> --new_root=<new folder> --goal=<goal>` and "
                    "train on the new folder (docs/dataset.md)"
                )
        if self.relief_input and (self.image_key is None or self.goal_key is None):
            raise ValueError(
                f"relief_input reads the dough from the camera image and compares it with the goal: it needs "
                f"{OBS_IMAGE!r} and {OBS_GOAL!r} inputs, got {sorted(self.input_features)}."
            )
        if self.dough_actions and self.action_feature.shape != (ACTION_DIM,):
            raise ValueError(
                f"dough_actions expects {ACTION_DIM}-d actions, got {self.action_feature.shape}."
            )
        if self.relative_rewards and OBS_IOU not in self.input_features:
            raise ValueError(
                f"relative_rewards needs the dataset's {OBS_IOU!r} column (IoU of s_t); it has "
                f"{sorted(self.input_features)}."
            )
        if self.deadband > 0 and not self.uses_relative_actions:
            raise ValueError(
                "deadband zeroes small relative steps: it needs relative dough actions (dough_actions and "
                f"relative_actions), got dough_actions={self.dough_actions}, "
                f"relative_actions={self.relative_actions}."
            )
        if self.uses_relative_actions and self.robot_state_feature is None:
            raise ValueError(
                "relative dough actions need observation.state to convert to/from absolute actions."
            )

    # --- LeRobot hooks ---------------------------------------------------------------------------------------
    @property
    def observation_delta_indices(self) -> list[int]:
        # Current and next observation for the TD targets; padding at episode ends is masked by next.done.
        return [0, 1]

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        _check_training_push(
            self
        )  # lerobot-train calls this first: check its push now, not after the last step
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.optimizer_grad_clip_norm)

    def get_scheduler_preset(self) -> LRSchedulerConfig | None:
        if self.optimizer_lr_schedule == "cosine":
            return CosineAnnealingWithWarmupSchedulerConfig(num_warmup_steps=0)
        return None


def _check_training_push(config: IQLConfig) -> None:
    if config.push_to_hub:  # the Hub client is imported only when a push is asked for
        from lerobot_dough.dataset.hub import check_training_push

        check_training_push(config)


def relief_feature() -> PolicyFeature:
    """The policy feature of ``observation.relief`` (an environment-state vector, not normalised: no stats)."""
    return PolicyFeature(type=FeatureType.ENV, shape=(RELIEF_DIM,))
