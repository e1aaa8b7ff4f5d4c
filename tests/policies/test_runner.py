"""``PolicyRunner``: one loader for the evaluation, the record command and the game's correction mode, through
both front-ends (env observations and dough dataset keys); every checkpoint's post-processor hands out absolute
actions, also those saved in the older format with ``output_to="relative"``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from iql_data import SMALL

from lerobot_dough.actions import to_absolute_action
from lerobot_dough.constants import DISPLAY_IMAGE_HW, GOAL_WIDTH, OBS_GOAL, OBS_IMAGE, OBS_STATE
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.runner import PolicyRunner
from lerobot_dough.robots.features import robot_action_dict

#: relative_actions of each kind of checkpoint, and the post-processor's saved ``enabled`` of the older format
#: (None: the format written now).
KINDS: dict[str, tuple[bool, bool | None]] = {
    "relative_policy": (True, None),  # learned relative actions: the post-processor adds the state back
    "legacy_relative_output": (True, False),  # saved with output_to="relative": the caller used to add it
    "legacy_absolute_output": (True, True),  # saved with output_to="absolute"
    "absolute_policy": (False, None),  # learned absolute actions: nothing to add
}
STATE = np.array([0.3, 0.4, 1.0, 0.2], dtype=np.float32)
#: What the stubbed network outputs (a relative action for the relative policies, an absolute one otherwise).
NET_OUT = np.array([0.25, 0.125, 1.0, 0.5], dtype=np.float32)
#: NET_OUT made absolute with STATE: x, y, d add up; gamma takes the cyclic step +1 from +90 deg to -90 deg.
NET_OUT_FROM_STATE = np.array([0.55, 0.525, -1.0, 0.7])
EXPECTED = {
    "relative_policy": NET_OUT_FROM_STATE,
    "legacy_relative_output": NET_OUT_FROM_STATE,
    "legacy_absolute_output": NET_OUT_FROM_STATE,
    "absolute_policy": NET_OUT,
}


def as_legacy_format(path: Path, post_enabled: bool) -> None:
    """Rewrite a checkpoint's processor files as the older format saved them (the files are all that differs)."""
    post_file, pre_file = path / "policy_postprocessor.json", path / "policy_preprocessor.json"
    post, pre = json.loads(post_file.read_text()), json.loads(pre_file.read_text())
    for step in post["steps"]:
        if step["registry_name"] == "dough_absolute_action":
            step["config"] = {"enabled": post_enabled}
    for step in pre["steps"]:
        if step["registry_name"] == "dough_relative_action":
            step["config"] = {"enabled": step["config"]["enabled"]}
    post_file.write_text(json.dumps(post, indent=2))
    pre_file.write_text(json.dumps(pre, indent=2))
    config = json.loads((path / "config.json").read_text())
    config["output_to"] = "absolute" if post_enabled else "relative"
    config.update(actor_components=1, hold_head=False)  # options of that format, since removed
    (path / "config.json").write_text(json.dumps(config, indent=2))


@pytest.fixture(scope="module")
def checkpoints(dough_like_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Untrained tiny IQL checkpoints of each kind, with identical weights (same seed, same architecture)."""
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    meta = LeRobotDatasetMetadata("test/dough_like", root=dough_like_root)
    out = {}
    for kind, (relative, legacy_post) in KINDS.items():
        cfg = IQLConfig(device="cpu", relative_actions=relative, **SMALL)
        torch.manual_seed(0)
        policy = make_policy(cfg, ds_meta=meta)
        pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        path = tmp_path_factory.mktemp(kind) / "pretrained_model"
        for part in (policy, pre, post):
            part.save_pretrained(path)
        if legacy_post is not None:
            as_legacy_format(path, legacy_post)
        out[kind] = path
    return out


def _image(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (128, 128, 3), dtype=np.uint8)


def _goal() -> np.ndarray:
    goal = np.zeros(GOAL_WIDTH, dtype=np.float32)
    goal[40:90] = 0.3
    return goal


def _env_obs() -> dict[str, np.ndarray]:
    return {"pixels": _image(), "agent_pos": STATE.copy(), "environment_state": _goal()}


def _dough_inputs() -> dict[str, np.ndarray]:
    return {OBS_IMAGE: _image(), OBS_STATE: STATE.copy(), OBS_GOAL: _goal()}


def _run_env(path: Path) -> np.ndarray:
    runner = PolicyRunner.from_checkpoint(path)
    runner.reset()
    return runner.act_env(_env_obs(), "dent")


def _run_dough_keys(path: Path) -> np.ndarray:
    runner = PolicyRunner.from_checkpoint(path)
    runner.reset()
    return runner.act(_dough_inputs())


def _run_evaluation(path: Path) -> np.ndarray:
    from lerobot_dough.envs.episode import Observation
    from lerobot_dough.sources.checkpoint import Checkpoint
    from lerobot_dough.sources.factory import SourceSpec, make_source

    policy = make_source(SourceSpec(name="p", path=str(path)), None, seed=0)
    assert isinstance(policy, Checkpoint)
    policy.reset()
    return policy.act(Observation.from_env(_env_obs(), task="dent"))


def _run_correction(path: Path) -> np.ndarray:
    from lerobot_dough.envs.episode import Observation
    from lerobot_dough.sources.factory import make_proposer

    proposer = make_proposer(path)
    proposer.reset()
    return proposer.act(Observation.from_inputs(_dough_inputs()))


def _run_record(path: Path) -> np.ndarray:
    from lerobot_dough.envs.episode import Observation
    from lerobot_dough.robots.episodes import camera_image
    from lerobot_dough.robots.features import policy_image, state_from_observation
    from lerobot_dough.sources.checkpoint import Checkpoint

    observation: dict[str, object] = robot_action_dict(STATE)
    observation["front"] = np.zeros((*DISPLAY_IMAGE_HW, 3), dtype=np.uint8)
    source = Checkpoint(path, device="cpu")
    source.reset()
    seen = Observation(
        image=policy_image(camera_image(observation, "front")),
        state=state_from_observation(observation),
        goal=_goal(),
        iou=0.0,
    )
    return source.act(seen)


FRONT_ENDS: dict[str, Callable[[Path], np.ndarray]] = {
    "env": _run_env,
    "dough_keys": _run_dough_keys,
    "evaluation": _run_evaluation,
    "correction": _run_correction,
    "record": _run_record,
}


@pytest.fixture
def policy_sees(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, torch.Tensor]]:
    """Stubs IQL's ``select_action`` with ``NET_OUT``; returns the pre-processed batches it was given."""
    from lerobot_dough.policies.iql.modeling_iql import IQLPolicy

    seen: list[dict[str, torch.Tensor]] = []

    def select_action(self: IQLPolicy, batch: dict[str, object]) -> torch.Tensor:
        seen.append({k: v.clone() for k, v in batch.items() if isinstance(v, torch.Tensor)})
        return torch.from_numpy(NET_OUT).unsqueeze(0)

    monkeypatch.setattr(IQLPolicy, "select_action", select_action)
    return seen


@pytest.mark.parametrize("front_end", list(FRONT_ENDS))
@pytest.mark.parametrize("kind", list(KINDS))
def test_every_front_end_returns_the_absolute_action(
    checkpoints: dict[str, Path], policy_sees: list, kind: str, front_end: str
) -> None:
    action = FRONT_ENDS[front_end](checkpoints[kind])
    assert len(policy_sees) == 1  # one select_action per decision
    assert action.shape == (4,) and action.dtype == np.float64
    np.testing.assert_allclose(action, EXPECTED[kind], atol=1e-6)


def test_both_front_ends_feed_the_policy_the_same_batch(
    checkpoints: dict[str, Path], policy_sees: list
) -> None:
    runner = PolicyRunner.from_checkpoint(checkpoints["legacy_relative_output"])
    runner.act_env(_env_obs(), "dent")
    runner.act(_dough_inputs())
    from_env, from_keys = policy_sees
    assert set(from_env) == set(from_keys) >= {OBS_IMAGE, OBS_STATE, OBS_GOAL}
    for key in from_env:
        torch.testing.assert_close(from_env[key], from_keys[key], rtol=0, atol=0)
    image = from_keys[OBS_IMAGE]
    assert image.shape == (1, 3, 128, 128) and image.dtype == torch.float32
    torch.testing.assert_close(image[0], torch.from_numpy(_image()).permute(2, 0, 1).float() / 255)


def test_real_networks_agree_on_the_absolute_action(checkpoints: dict[str, Path]) -> None:
    """The same weights, unstubbed: the absolute-action policy shows the network's raw output; the relative ones
    must come out as that output applied to the state, whichever of them adds the state."""
    raw = _run_env(checkpoints["absolute_policy"])
    assert raw[2] in (-1.0, 0.0, 1.0)
    expected = to_absolute_action(raw.astype(np.float32), STATE)
    for kind in ("relative_policy", "legacy_relative_output", "legacy_absolute_output"):
        for front_end in ("env", "dough_keys"):
            action = FRONT_ENDS[front_end](checkpoints[kind])
            np.testing.assert_allclose(action, expected, atol=1e-6, err_msg=f"{kind} via {front_end}")
    np.testing.assert_allclose(_run_dough_keys(checkpoints["absolute_policy"]), raw, atol=1e-6)


def test_lerobot_loader_links_the_pair_and_adds_the_state(checkpoints: dict[str, Path]) -> None:
    """LeRobot's own loader (as lerobot-eval and lerobot-rollout use it): the post-processor it loads adds the
    state its pre-processor saw, also for the older format whose saved step said not to."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    path = checkpoints["legacy_relative_output"]
    pre, post = make_pre_post_processors(PreTrainedConfig.from_pretrained(path), pretrained_path=str(path))
    pre(
        {
            OBS_IMAGE: torch.zeros(3, 128, 128),
            OBS_STATE: torch.from_numpy(STATE),
            OBS_GOAL: torch.zeros(GOAL_WIDTH),
        }
    )
    out = post(torch.from_numpy(NET_OUT)[None])
    torch.testing.assert_close(out, torch.from_numpy(NET_OUT_FROM_STATE).float()[None])


def test_runner_errors_name_the_problem(
    checkpoints: dict[str, Path], tmp_path: Path, policy_sees: list
) -> None:
    with pytest.raises(FileNotFoundError, match=r"no config\.json"):
        PolicyRunner.from_checkpoint(tmp_path)
    runner = PolicyRunner.from_checkpoint(checkpoints["legacy_relative_output"])
    inputs = _dough_inputs()
    with pytest.raises(ValueError, match="uint8 image"):
        runner.act({**inputs, OBS_IMAGE: inputs[OBS_IMAGE].astype(np.float32)})
    runner.preprocessor = lambda batch: batch  # no state cached: the conversion has none to add
    with pytest.raises(RuntimeError, match=r"no observation\.state cached"):
        runner.act({k: v for k, v in inputs.items() if k != OBS_STATE})


@pytest.mark.parametrize("kind", ["relative_policy", "legacy_relative_output"])
def test_a_robot_frame_and_a_task_name_reach_the_policy_as_its_own_inputs(
    checkpoints: dict[str, Path], policy_sees: list, kind: str
) -> None:
    """What lerobot-rollout hands the pre-processor (the display frame renamed to observation.image, the state, the
    task string, no goal) reaches the policy as the policy image and the task's goal (both checkpoint formats)."""
    from lerobot_dough.envs.dough_env import task_goal
    from lerobot_dough.robots.features import policy_image

    display = np.random.default_rng(1).integers(0, 256, (*DISPLAY_IMAGE_HW, 3), dtype=np.uint8)
    runner = PolicyRunner.from_checkpoint(checkpoints[kind])
    frame = torch.from_numpy(display).permute(2, 0, 1).float().div(255.0)[None]
    rollout_batch = {OBS_IMAGE: frame, OBS_STATE: torch.from_numpy(STATE)[None], "task": ["dent"]}
    action = runner._select(rollout_batch)
    reference = runner.act({OBS_IMAGE: policy_image(display), OBS_STATE: STATE, OBS_GOAL: task_goal("dent")})
    from_robot, from_keys = policy_sees
    for key in (OBS_IMAGE, OBS_STATE, OBS_GOAL):
        torch.testing.assert_close(from_robot[key], from_keys[key], rtol=0, atol=0)
    np.testing.assert_array_equal(action, reference)
    with pytest.raises(ValueError, match="unknown dough task 'shape the dough'"):
        runner._select({**rollout_batch, "task": ["shape the dough"]})


def test_a_checkpoint_that_used_a_removed_actor_option_is_refused_by_name(
    checkpoints: dict[str, Path],
) -> None:
    from lerobot.configs.policies import PreTrainedConfig

    path = checkpoints["legacy_relative_output"]
    config = json.loads((path / "config.json").read_text())
    assert PreTrainedConfig.from_pretrained(path).actor_components == 1  # the older format loads
    for removed in ({"hold_head": True}, {"actor_components": 3}):
        (path / "config.json").write_text(json.dumps({**config, **removed}))
        try:
            with pytest.raises(Exception) as info:  # draccus wraps the config's ValueError
                PreTrainedConfig.from_pretrained(path)
            chain = [info.value, info.value.__cause__, info.value.__context__]
            assert any("removed actor option" in str(e) for e in chain if e is not None), chain
        finally:
            (path / "config.json").write_text(json.dumps(config))
