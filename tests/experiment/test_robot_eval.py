"""The evaluation on a LeRobot robot: reference start states, overlays, Fig. 6.7, IoU per state (dough_sim)."""

from __future__ import annotations

from pathlib import Path

import draccus
import numpy as np
import pytest

from lerobot_dough.experiment.evaluate import EvaluateConfig
from lerobot_dough.experiment.robot_eval import RobotEvaluation, start_state_error
from lerobot_dough.sources.random import DatasetRandom


def test_start_state_error_on_hand_made_images() -> None:
    a = np.zeros((4, 4, 3), dtype=np.uint8)
    b = a.copy()
    b[:2] = 100  # half the pixels differ by 100 in every channel
    assert start_state_error(a, a) == 0.0
    assert start_state_error(a, b) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="size"):
        start_state_error(a, np.zeros((4, 5, 3), dtype=np.uint8))


def test_robot_config_parses_from_the_command_line() -> None:
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cfg = draccus.parse(EvaluateConfig, args=["--robot.type=dough_sim", "--robot.fidelity=fast"])
    assert cfg.robot is not None and cfg.robot.type == "dough_sim"


def test_attempts_on_the_simulated_robot(tmp_path: Path) -> None:
    from lerobot_dough.robots import DoughSim, DoughSimConfig

    robot = DoughSim(DoughSimConfig(fidelity="fast"))
    robot.connect()
    asked: list[str] = []
    try:
        runner = RobotEvaluation(robot, tmp_path, confirm=asked.append)
        policy = DatasetRandom(np.array([[0.0, 0.05, 0.0, -0.1]], dtype=np.float32), seed=0)
        results = [runner.run(policy, "dent", attempt, seed=0) for attempt in range(2)]
        fig = runner.write_start_state_report()
    finally:
        robot.disconnect()
    assert all(len(r.ious) == 11 and all(0.0 <= v <= 1.0 for v in r.ious) for r in results)
    # The dough is at the Dent start: a clearly positive IoU with the dent goal.
    assert results[0].ious[0] > 0.5
    assert (tmp_path / "references" / "dent.png").is_file()
    assert (
        len(list((tmp_path / "overlays").glob("dent__*.png"))) == 1
    )  # the second attempt is set up against it
    assert len(asked) == 1
    # The simulated cell resets deterministically (same seed), so the second start state equals the reference.
    assert runner.start_errors["dent"][0] < 0.5
    assert fig.is_file() and (tmp_path / "start_state_errors.csv").read_text().count("\n") == 2
