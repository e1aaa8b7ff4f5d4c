"""One runner for LeRobot policy checkpoints: load, reset, act -> one absolute dough action <x, y, gamma, d>.

The evaluation (``lerobot_dough.experiment.policies``), ``lerobot-dough record --source=policy`` and the game's
correction mode all run checkpoints through :class:`PolicyRunner`, so that loading (config, weights, the saved
pre/post-processors on one device), the ``select_action`` call and the relative/absolute rule
(:func:`outputs_relative`) exist once. Two front-ends build the policy's input batch:

- :meth:`PolicyRunner.act_env`: a raw dough env observation (``pixels``, ``agent_pos``,
  ``environment_state``), prepared exactly as ``lerobot-eval`` does (LeRobot's ``preprocess_observation``, then
  the dough env's processors, which rename the goal to ``observation.goal``), so evaluation numbers match
  ``lerobot-eval``'s;
- :meth:`PolicyRunner.act`: dough dataset keys (``observation.image`` as a policy-size HWC uint8 image,
  ``observation.state``, ``observation.goal``), what the robots and the game hand out.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lerobot_dough.actions import as_action, to_absolute_action
from lerobot_dough.constants import ACTION_DIM, OBS_IMAGE, OBS_STATE
from lerobot_dough.policies.iql.configuration_iql import OUTPUT_ABSOLUTE, OUTPUT_RELATIVE

logger = logging.getLogger(__name__)

#: Prefix of LeRobot's multi-camera image keys (``observation.images.<camera>``).
OBS_IMAGES_PREFIX = "observation.images."


def outputs_relative(config: Any) -> bool:
    """Whether a policy's post-processor hands on *relative* dough actions (the state still to be added).

    The one place this is decided. IQL learns relative actions when ``uses_relative_actions`` (dough actions with
    ``relative_actions`` on); its saved post-processor adds the state back only with ``output_to="absolute"``.
    A policy trained with relative actions off, or any other policy type, outputs absolute actions.
    """
    relative_policy = bool(getattr(config, "uses_relative_actions", False))
    return relative_policy and getattr(config, "output_to", OUTPUT_ABSOLUTE) == OUTPUT_RELATIVE


def dough_batch(inputs: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """Dough dataset keys -> a batch of one, as LeRobot feeds a policy (images float CHW in [0, 1])."""
    batch: dict[str, torch.Tensor] = {}
    for key, value in inputs.items():
        array = np.ascontiguousarray(value)
        if key == OBS_IMAGE or key.startswith(OBS_IMAGES_PREFIX):
            if array.ndim != 3 or array.shape[-1] != 3 or array.dtype != np.uint8:
                raise ValueError(
                    f"{key} must be an (H, W, 3) uint8 image, got shape {array.shape} and dtype {array.dtype}"
                )
            tensor = torch.from_numpy(array).permute(2, 0, 1).float().div(255.0)
        else:
            tensor = torch.from_numpy(array).float()
        batch[key] = tensor.unsqueeze(0)
    return batch


class PolicyRunner:
    """A loaded policy with its pre/post-processors; :meth:`act` / :meth:`act_env` return absolute actions."""

    def __init__(
        self,
        policy: Any,
        preprocessor: Any,
        postprocessor: Any,
        *,
        relative_output: bool,
        name: str = "policy",
    ) -> None:
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        #: The post-processor's actions are relative: the runner adds the observed state (``outputs_relative``).
        self.relative_output = relative_output
        self.name = name
        self._env_processors: dict[str, Any] = {}

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | None = "cpu") -> PolicyRunner:
        """Load a LeRobot ``pretrained_model`` folder onto ``device`` (None: the checkpoint's own device, or the
        one LeRobot picks when that is not available here)."""
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        from lerobot.utils.import_utils import register_third_party_plugins

        register_third_party_plugins()  # plug-in policy types register on import, as in LeRobot's scripts
        path = Path(path)
        if not (path / "config.json").is_file():
            raise FileNotFoundError(f"{path} is not a LeRobot policy checkpoint (no config.json)")
        config = PreTrainedConfig.from_pretrained(path)
        if device is not None:
            config.device = device
        config.pretrained_path = path
        policy = get_policy_class(config.type).from_pretrained(path, config=config)
        policy.eval()
        # The saved device step is overridden so that inputs land where the weights are.
        preprocessor, postprocessor = make_pre_post_processors(
            policy_cfg=config,
            pretrained_path=str(path),
            preprocessor_overrides={"device_processor": {"device": config.device}},
        )
        relative = outputs_relative(config)
        logger.info(
            "%s policy from %s on %s (relative output: %s)", config.type, path, config.device, relative
        )
        return cls(policy, preprocessor, postprocessor, relative_output=relative, name=str(path))

    def reset(self) -> None:
        """Clear the policy's internal state (action queues, observation history): a new episode."""
        self.policy.reset()

    def act(self, inputs: Mapping[str, np.ndarray], task: str | None = None) -> np.ndarray:
        """The absolute action for dough dataset keys (``observation.image`` HWC uint8 at policy size,
        ``observation.state``, ``observation.goal``); ``task`` is handed on for language-conditioned policies."""
        batch: dict[str, Any] = dough_batch(inputs)
        if task is not None:
            batch["task"] = [task]
        return self._select(batch, inputs.get(OBS_STATE))

    def act_env(self, observation: Mapping[str, np.ndarray], task: str) -> np.ndarray:
        """The absolute action for a raw dough env observation, prepared as ``lerobot-eval`` prepares it."""
        from lerobot.envs.utils import preprocess_observation

        batch = preprocess_observation({k: v[None] for k, v in observation.items()})  # a vector env of one
        batch["task"] = [task]
        return self._select(self._env_preprocessor(task)(batch), observation.get("agent_pos"))

    def _env_preprocessor(self, task: str) -> Any:
        if task not in self._env_processors:
            from lerobot_dough.envs.configuration_dough import DoughEnvConfig

            self._env_processors[task] = DoughEnvConfig(task=task).get_env_processors()[0]
        return self._env_processors[task]

    def _select(self, batch: dict[str, Any], state: np.ndarray | None) -> np.ndarray:
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        values = np.asarray(torch.as_tensor(action).detach().cpu().numpy(), dtype=np.float32).reshape(-1)
        if values.shape != (ACTION_DIM,):
            raise ValueError(
                f"policy {self.name} returned {values.size} values; a dough cell takes one <x, y, gamma, d>"
            )
        if self.relative_output:
            if state is None:
                raise KeyError(
                    f"policy {self.name} hands on relative actions: the observation needs the state "
                    f"({OBS_STATE} / agent_pos) to make them absolute"
                )
            values = to_absolute_action(values, np.asarray(state, dtype=np.float32).reshape(ACTION_DIM))
        return as_action(values, name=f"action of policy {self.name}")
