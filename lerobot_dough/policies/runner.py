"""One runner for LeRobot policy checkpoints: load, reset, act -> one absolute dough action <x, y, gamma, d>.

The action sources (``lerobot_dough.sources.checkpoint``), ``lerobot-dough record --source=policy`` and the game's
correction mode all run checkpoints through :class:`PolicyRunner`, so that loading (config, weights, the saved
pre/post-processors on one device) and the ``select_action`` call exist once. A policy's post-processor hands out
absolute actions (for IQL: ``processor_iql.AbsoluteActionProcessorStep``, the one place that adds the state
back, also for checkpoints saved with the former ``output_to="relative"``); the runner validates them. Two
front-ends build the policy's input batch:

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

from lerobot_dough.actions import as_action
from lerobot_dough.constants import ACTION_DIM, OBS_IMAGE

logger = logging.getLogger(__name__)

#: Prefix of LeRobot's multi-camera image keys (``observation.images.<camera>``).
OBS_IMAGES_PREFIX = "observation.images."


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
        name: str = "policy",
    ) -> None:
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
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
        logger.info("%s policy from %s on %s", config.type, path, config.device)
        return cls(policy, preprocessor, postprocessor, name=str(path))

    def reset(self) -> None:
        """Clear the policy's internal state (action queues, observation history): a new episode."""
        self.policy.reset()

    def act(self, inputs: Mapping[str, np.ndarray], task: str | None = None) -> np.ndarray:
        """The absolute action for dough dataset keys (``observation.image`` HWC uint8 at policy size,
        ``observation.state``, ``observation.goal``); ``task`` is handed on for language-conditioned policies."""
        batch: dict[str, Any] = dough_batch(inputs)
        if task is not None:
            batch["task"] = [task]
        return self._select(batch)

    def act_env(self, observation: Mapping[str, np.ndarray], task: str) -> np.ndarray:
        """The absolute action for a raw dough env observation, prepared as ``lerobot-eval`` prepares it."""
        from lerobot.envs.utils import preprocess_observation

        batch = preprocess_observation({k: v[None] for k, v in observation.items()})  # a vector env of one
        batch["task"] = [task]
        return self._select(self._env_preprocessor(task)(batch))

    def _env_preprocessor(self, task: str) -> Any:
        if task not in self._env_processors:
            from lerobot_dough.envs.configuration_dough import DoughEnvConfig

            self._env_processors[task] = DoughEnvConfig(task=task).get_env_processors()[0]
        return self._env_processors[task]

    def act_vector(self, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The post-processed action of any policy for its dataset keys, as a float32 vector, unchecked: for
        envs whose actions are not the dough cell's (``lerobot-dough train --eval_env``)."""
        return self._post_processed(dough_batch(inputs))

    def _post_processed(self, batch: dict[str, Any]) -> np.ndarray:
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        return np.asarray(torch.as_tensor(action).detach().cpu().numpy(), dtype=np.float32).reshape(-1)

    def _select(self, batch: dict[str, Any]) -> np.ndarray:
        values = self._post_processed(batch)
        if values.shape != (ACTION_DIM,):
            raise ValueError(
                f"policy {self.name} returned {values.size} values; a dough cell takes one <x, y, gamma, d>"
            )
        return as_action(values, name=f"action of policy {self.name}")
