"""LeRobot's own console scripts with the game: ``lerobot-record`` and ``lerobot-teleoperate``, unmodified, in a
subprocess, typed as docs/game.md tells a user to, and a person's clicks from headless Chromium."""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lerobot_dough.robots.features import CAMERA_KEY

from .helpers import canvas_pixels, page_gripper

BIN = Path(sys.executable).parent
ROOT = Path(__file__).parents[2]
#: Generous: the subprocess imports torch + LeRobot and compiles the simulator's kernels on a loaded machine.
START_TIMEOUT_S = 240
MOTION_TIMEOUT_S = 90
#: The moves a player repeats in the recording test: (x, y) on the image, orientation button, opening slider.
CLICKS = [(0.3, 0.55, 1, 80), (0.62, 0.5, -1, 30), (0.45, 0.6, 0, 100), (0.55, 0.52, 1, 50)]
#: More clicks than fit into the episode even on a fast machine (about 1.5 s a click).
MAX_CLICKS = 200

#: docs/game.md's commands (its dataset root and the game's database are relative: the test runs in tmp_path).
RECORD_ARGS = [
    "--robot.type=dough_sim",
    "--robot.fidelity=fast",
    "--teleop.type=dough_game",
    "--teleop.port=0",
    "--dataset.repo_id=local/dough_game_stock",
    "--dataset.root=outputs/dough_game_stock",
    "--dataset.single_task=block",
    "--dataset.num_episodes=1",
    "--dataset.episode_time_s=10",
    "--dataset.reset_time_s=0",
    "--dataset.video=false",
    "--dataset.push_to_hub=false",
    "--dataset.no_stamp=true",
    "--play_sounds=false",
]
TELEOPERATE_ARGS = [
    "--robot.type=dough_sim",
    "--robot.fidelity=fast",
    "--teleop.type=dough_game",
    "--teleop.port=0",
]


def _sigint_as_in_a_terminal() -> None:
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Script:
    """A console script in a subprocess whose output is collected as it comes (for the game's address)."""

    def __init__(self, name: str, args: list[str], cwd: Path):
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
        env["HF_LEROBOT_HOME"] = str(cwd / "lerobot_home")  # LeRobot's calibration folders land here
        env["HF_LEROBOT_CALIBRATION"] = str(cwd / "lerobot_home" / "calibration")
        self.proc = subprocess.Popen(
            [str(BIN / name), *args],
            cwd=cwd,
            env=env,
            # Ctrl-C as in a terminal: a background job of a shell starts with SIGINT ignored, and a child
            # inherits an ignored or blocked SIGINT (Python keeps both), so it would never see the Ctrl-C.
            preexec_fn=_sigint_as_in_a_terminal,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            errors="replace",
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def url(self) -> str:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            match = re.search(r"open (http://127\.0\.0\.1:\d+/) in a browser", self.output)
            if match:
                return match.group(1)
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise AssertionError(f"the game's address was not printed; output:\n{self.output[-4000:]}")

    def wait(self, timeout: float) -> int:
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise AssertionError(f"still running after {timeout} s; output:\n{self.output[-4000:]}") from None
        self._reader.join(timeout=10)
        return rc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=30)


@pytest.fixture
def scripts() -> Iterator[list[Script]]:
    started: list[Script] = []
    yield started
    for script in started:
        script.kill()


def _open_game(browser: Any, script: Script) -> Any:
    """Load the page, wait for the robot's first camera frame, enter a name and press Start."""
    from playwright.sync_api import expect

    page = browser.new_page(viewport={"width": 1000, "height": 900})
    page.goto(script.url())
    deadline = time.monotonic() + START_TIMEOUT_S
    while not page.evaluate("Number(document.getElementById('view').dataset.frames) > 0"):
        assert script.proc.poll() is None, f"the script ended before any frame:\n{script.output[-4000:]}"
        assert time.monotonic() < deadline, f"no camera frame in the page:\n{script.output[-4000:]}"
        page.wait_for_timeout(200)
    expect(page.locator("#banner")).to_be_hidden(timeout=30_000)  # the "no frame yet" outage is over
    page.fill("#player-name", "Ann")
    page.click("#start-button")
    expect(page.locator("#goal-label")).to_contain_text("1/5: block")
    return page


def _click(page: Any, x: float, y: float, gamma: int, opening: int) -> None:
    """What a player does for one move: orientation button, opening slider, a click on the image."""
    page.click(f"#orientation button[data-gamma='{gamma}']")
    page.locator("#opening").fill(str(opening))
    box = page.locator("#view").bounding_box()
    page.mouse.click(box["x"] + x * box["width"], box["y"] + y * box["height"])


def _idle(page: Any) -> bool:
    return not page.evaluate("document.getElementById('stage').classList.contains('busy')")


def _wait_result_or_exit(page: Any, script: Script, turn: int) -> bool:
    """True once the page shows the click's result (turn counter, idle); False if the script has exited."""
    deadline = time.monotonic() + MOTION_TIMEOUT_S
    while time.monotonic() < deadline:
        if script.proc.poll() is not None:
            return False
        if page.locator("#turn").inner_text() == str(turn) and _idle(page):
            return True
        page.wait_for_timeout(200)
    raise AssertionError(f"no result of click {turn} within {MOTION_TIMEOUT_S} s:\n{script.output[-3000:]}")


@pytest.mark.browser
def test_lerobot_record_records_every_click_of_the_game(
    browser: Any, scripts: list[Script], tmp_path: Path
) -> None:
    """``lerobot-record --robot.type=dough_sim --teleop.type=dough_game``: each click is one dataset frame.

    The stock loop ends the episode after the first step that finishes past ``episode_time_s``, so the player
    clicks until the recorder exits: every click it took is a frame (the last one ends the episode).
    """
    from lerobot.datasets import LeRobotDataset

    script = Script("lerobot-record", RECORD_ARGS, tmp_path)
    scripts.append(script)
    page = _open_game(browser, script)
    start_state = page_gripper(page)
    clicked: list[tuple[float, float, int, float]] = []
    shown: list[list[float]] = [start_state]
    for turn, (x, y, gamma, opening) in enumerate(itertools.islice(itertools.cycle(CLICKS), MAX_CLICKS), 1):
        assert _idle(page)
        _click(page, x, y, gamma, opening)
        clicked.append((x, y, gamma, opening / 100))
        if not _wait_result_or_exit(page, script, turn):
            break
        shown.append(page_gripper(page))
    else:
        raise AssertionError(f"the episode did not end after {MAX_CLICKS} clicks")
    page.close()
    assert script.wait(120) == 0, script.output[-4000:]
    assert "Record loop is running slower" not in script.output  # the wait for a click is not a slow loop

    ds = LeRobotDataset("local/dough_game_stock", root=tmp_path / "outputs" / "dough_game_stock")
    assert len(clicked) >= 2  # 10 s hold several moves (about 1.5 s a click on a loaded 2-core machine)
    assert ds.num_episodes == 1 and len(ds) == len(clicked)
    frames = [ds[i] for i in range(len(ds))]
    actions = np.stack([f["action"].numpy() for f in frames])
    states = np.stack([f["observation.state"].numpy() for f in frames])
    np.testing.assert_allclose(actions, np.array(clicked), atol=0.01)  # the clicked positions, as clicked
    # Each frame's state is the one the player saw when clicking: the start, then the result of the last click.
    np.testing.assert_allclose(states, np.array(shown[: len(clicked)]), atol=0.011)
    np.testing.assert_allclose(states[1:], actions[:-1], atol=0.03)  # the robot went where it was sent
    images = [f[f"observation.images.{CAMERA_KEY}"].numpy() for f in frames]
    assert all(img.shape == (3, 480, 640) for img in images)
    assert all(np.abs(a - b).mean() > 1e-3 for a, b in itertools.pairwise(images))
    assert all(f["task"] == "block" for f in frames)


@pytest.mark.browser
def test_lerobot_teleoperate_shows_the_game_and_clicks_move_the_sim(
    browser: Any, scripts: list[Script], tmp_path: Path
) -> None:
    script = Script("lerobot-teleoperate", TELEOPERATE_ARGS, tmp_path)
    scripts.append(script)
    page = _open_game(browser, script)
    before, pixels_before = page_gripper(page), canvas_pixels(page)
    _click(page, 0.3, 0.55, 1, 80)
    assert _wait_result_or_exit(page, script, 1), script.output[-3000:]
    after = page_gripper(page)
    assert after == pytest.approx([0.3, 0.55, 1, 0.8], abs=0.03) and after != before
    assert canvas_pixels(page) != pixels_before  # the new camera image shows the moved gripper
    page.close()
    script.proc.send_signal(signal.SIGINT)  # Ctrl-C, as a person stops lerobot-teleoperate
    assert script.wait(60) == 0, script.output[-4000:]


def _one_line(path: Path) -> str:
    return " ".join(path.read_text().replace("\\\n", " ").split())


@pytest.mark.parametrize("doc", ["README.md", "docs/game.md"])
def test_the_docs_show_the_commands_these_tests_type(doc: str) -> None:
    text = _one_line(ROOT / doc)
    assert " ".join(["lerobot-record", *RECORD_ARGS]) in text
    assert " ".join(["lerobot-teleoperate", *TELEOPERATE_ARGS]) in text
