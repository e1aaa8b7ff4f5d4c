"""Action sources: correction (a proposal and its corrector) in the episode loop and in a recording, and the
sources by name (lerobot_dough.sources)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.constants import ACTION, CORRECTION, SOURCE, SOURCE_CODES
from lerobot_dough.envs.dough_env import DoughEnv
from lerobot_dough.envs.episode import EnvWorld, Observation, ReferenceScript, Transition, run_episode
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.planning.oracle import SimulatorOracle
from lerobot_dough.sources.correction import Corrected, SourceCorrector
from lerobot_dough.sources.factory import SourceSpec, make_proposer, make_source
from lerobot_dough.utils.errors import DoughUserError


class HoldStill:
    """A corrector's source that never wants to move."""

    name = "hold"

    def reset(self) -> None:
        pass

    def act(self, observation: Observation) -> np.ndarray:
        return np.asarray(observation.state, dtype=np.float32)

    def close(self) -> None:
        pass


def _world(task: str = "dent") -> tuple[DoughEnv, EnvWorld]:
    env = DoughEnv(task=task, action_mode="absolute", render_mode=None, fidelity="fast")
    return env, EnvWorld(env)


def test_a_corrector_accepts_what_it_would_do_and_replaces_the_rest() -> None:
    env, world = _world("dent")
    script = EVAL_TASKS["dent"].script
    # The same script as proposer and corrector: every proposal accepted, executed as proposed. (A script
    # counts its steps: no fresh start per proposal, as the game gives policies and planners.)
    agree = Corrected(ReferenceScript(), SourceCorrector(ReferenceScript()), fresh_proposals=False)
    seen: list[Transition] = []
    episode = run_episode(world, agree, world.reset(seed=0), max_steps=2, on_step=seen.append)
    assert episode.interventions == [False, False]
    for i, t in enumerate(seen):
        np.testing.assert_array_equal(t.decision.action, t.decision.proposal)
        np.testing.assert_allclose(t.decision.proposal, script[i], atol=1e-6)
    # A corrector that holds still: each proposal replaced, and the cell executes the correction.
    hold = Corrected(ReferenceScript(), SourceCorrector(HoldStill()), fresh_proposals=False)
    seen.clear()
    start = world.reset(seed=0)
    episode = run_episode(world, hold, start, max_steps=2, on_step=seen.append)
    assert episode.interventions == [True, True]
    np.testing.assert_allclose(seen[0].decision.proposal, script[0], atol=1e-6)
    np.testing.assert_allclose(seen[0].after.executed, start.state, atol=1e-6)
    assert episode.ious[-1] == pytest.approx(episode.ious[0], abs=0.02)  # nothing moved the dough
    # By default each proposal is a fresh decision (the game's rule): the proposer is reset before each one.
    resets: list[int] = []

    class Counted(HoldStill):
        def reset(self) -> None:
            resets.append(1)

    run_episode(world, Corrected(Counted(), SourceCorrector(HoldStill())), world.reset(seed=0), max_steps=2)
    assert len(resets) == 1 + 2  # the episode's reset, then one per proposal
    env.close()


def test_corrections_are_recorded_with_their_flag(tmp_path: Path) -> None:
    """A corrected episode on the simulated robot: each frame's action is the executed one, and says whether it
    was a correction (the dataset's ``correction`` column)."""
    from lerobot.datasets import LeRobotDataset

    from lerobot_dough.dataset.recorder import DoughRecorder
    from lerobot_dough.robots import DoughSim, DoughSimConfig
    from lerobot_dough.robots.episodes import RecordPlan, record_episodes

    class EveryOther:
        """Accepts the first proposal, then corrects by holding still."""

        def __init__(self) -> None:
            self.n = 0

        def reset(self) -> None:
            self.n = 0

        def correct(self, observation: Observation, proposal: np.ndarray) -> np.ndarray | None:
            self.n += 1
            return None if self.n == 1 else np.asarray(observation.state, dtype=np.float64)

    class Propose:
        name = "propose"

        def reset(self) -> None:
            pass

        def act(self, observation: Observation) -> np.ndarray:
            return np.array([0.45, 0.5, 0.0, 1.0])

        def close(self) -> None:
            pass

    robot = DoughSim(DoughSimConfig(fidelity="fast", calibration_dir=tmp_path / "calib"))
    robot.connect()
    plan = RecordPlan(
        goals=("dent",),
        num_episodes=1,
        max_steps=2,
        iou_target=1.1,
        reset_each_episode=True,
        seed=0,
        source_code="correction",
        source_kind="correction",
    )
    root = tmp_path / "ds"
    try:
        with DoughRecorder.create("local/corr", root, robot_type=robot.name) as rec:
            record_episodes(robot, Corrected(Propose(), EveryOther()), plan, rec)
    finally:
        robot.disconnect()
    ds = LeRobotDataset("local/corr", root=root)
    assert [bool(ds[i][CORRECTION].item()) for i in range(2)] == [False, True]
    np.testing.assert_allclose(ds[0][ACTION].numpy(), [0.45, 0.5, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(ds[1][ACTION].numpy(), ds[1]["observation.state"].numpy(), atol=1e-6)
    assert int(ds[0][SOURCE].item()) == SOURCE_CODES["correction"]


def test_sources_by_name_and_their_errors() -> None:
    assert isinstance(make_source(SourceSpec.parse("ref=scripted")), ReferenceScript)
    oracle = make_source(SourceSpec.parse("o=oracle:budget=4x1x1"))
    assert isinstance(oracle, SimulatorOracle) and oracle.name == "o"
    with pytest.raises(ValueError, match="random_repo_id"):
        make_source(SourceSpec.parse("r=random"))
    with pytest.raises(ValueError, match="NAME=PATH"):
        SourceSpec.parse("scripted")
    # The oracle peeks at the simulator: an observation without one (a robot, the game) is refused by name.
    blind = Observation(np.zeros((128, 128, 3), np.uint8), np.zeros(4, np.float32), np.zeros(128, np.float32))
    with pytest.raises(RuntimeError, match="simulator"):
        oracle.act(blind)
    with pytest.raises(DoughUserError, match="oracle"):
        make_proposer("oracle")
    with pytest.raises(ValueError, match="evaluation tasks"):
        ReferenceScript().act(blind)
