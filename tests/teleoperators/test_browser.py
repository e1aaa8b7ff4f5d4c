"""End-to-end: the real web UI in headless Chromium (Debian's package) against the simulated cell."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend
from lerobot_dough.teleoperators.dough_game.play import build_game
from lerobot_dough.teleoperators.dough_game.server import GameServer

from .helpers import canvas_pixels as _canvas_pixels
from .helpers import page_gripper as _gripper

pytestmark = pytest.mark.browser

#: Generous: one simulated motion takes a second or two, more on a loaded CI machine.
MOTION_TIMEOUT_MS = 90_000


@pytest.fixture
def served(play_config) -> Iterator[tuple[GameServer, Any]]:
    game, recorder = build_game(play_config, backend=SimCellBackend(seed=0))
    server = GameServer(game, play_config).start()
    yield server, recorder
    server.stop()
    recorder.close()


def test_click_moves_the_gripper_and_next_records_the_episode(browser, served, play_config) -> None:
    from playwright.sync_api import expect

    server, _ = served
    page = browser.new_page(viewport={"width": 1000, "height": 900})
    page.goto(server.url)
    expect(page.locator("#menu")).to_be_visible()
    page.fill("#player-name", "Ann")
    page.click("#start-button")
    expect(page.locator("#goal-label")).to_contain_text("1/5: block")
    page.wait_for_function("Number(document.getElementById('view').dataset.frames) > 0")
    expect(page.locator("#turn")).to_have_text("0")
    before, pixels_before = _gripper(page), _canvas_pixels(page)
    frames_before = int(page.locator("#view").get_attribute("data-frames"))

    # Orientation +90°, opening 0.8, then a click at 30 % / 55 % of the image.
    page.click("#orientation button[data-gamma='1']")
    page.locator("#opening").fill("80")
    box = page.locator("#view").bounding_box()
    page.mouse.click(box["x"] + 0.3 * box["width"], box["y"] + 0.55 * box["height"])
    expect(page.locator("#turn")).to_have_text("1", timeout=MOTION_TIMEOUT_MS)
    page.wait_for_function(
        f"Number(document.getElementById('view').dataset.frames) > {frames_before}", timeout=MOTION_TIMEOUT_MS
    )
    after = _gripper(page)
    assert after != before
    assert after[0] == pytest.approx(0.3, abs=0.03) and after[1] == pytest.approx(0.55, abs=0.03)
    assert after[2] == 1 and after[3] == pytest.approx(0.8, abs=0.02)
    assert _canvas_pixels(page) != pixels_before  # the new camera image shows the moved gripper

    # A malformed message (as a tampered page could send) is refused with a visible error.
    page.evaluate("""() => ws.send(JSON.stringify({type: 'click', x: 7, y: 0.5, gamma: 0, d: 0.5}))""")
    expect(page.locator("#toast")).to_contain_text("less than or equal to 1")
    expect(page.locator("#turn")).to_have_text("1")

    page.click("#next-button")
    expect(page.locator("#goal-label")).to_contain_text("2/5: dent", timeout=MOTION_TIMEOUT_MS)
    expect(page.locator("#turn")).to_have_text("0")
    page.close()

    # The committed episode is on disk while the next goal's episode is still being recorded.
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(play_config.repo_id, root=play_config.root)
    assert ds.num_episodes == 1 and ds.num_frames == 2  # the click + the terminal frame
    first = ds[0]
    assert first["task"] == "block"
    assert first["action"].tolist() == pytest.approx([0.3, 0.55, 1.0, 0.8], abs=0.01)
    assert first["observation.state"].tolist() == pytest.approx(before, abs=0.01)


class _FixedPolicy:
    """The robot's policy of correction mode: proposes the same action in every state (a fake policy, so the
    test reads exactly what was proposed; the real one is loaded by ``play --policy_path``)."""

    name = "policy"
    action = np.array([0.4, 0.62, 0.0, 0.3])

    def reset(self) -> None:
        pass

    def act(self, observation: Any) -> np.ndarray:
        return self.action.copy()

    def close(self) -> None:
        pass


def test_correction_mode_accept_then_correct_records_both_as_a_player_did(browser, play_config) -> None:
    from lerobot.datasets import LeRobotDataset
    from playwright.sync_api import expect

    from lerobot_dough.constants import ACTION, CORRECTION, SOURCE, SOURCE_CODES

    game, recorder = build_game(play_config, backend=SimCellBackend(seed=0), proposer=_FixedPolicy())
    server = GameServer(game, play_config).start()
    try:
        page = browser.new_page(viewport={"width": 1000, "height": 900})
        page.goto(server.url)
        expect(page.locator("#mode-correction")).to_be_visible()  # offered: the game has a policy
        page.fill("#player-name", "Ann")
        page.check("input[name=mode][value=correction]")
        page.click("#start-button")
        page.wait_for_function("Number(document.getElementById('view').dataset.frames) > 0")
        accept = page.locator("#accept-button")
        expect(accept).to_be_visible()
        expect(accept).to_be_enabled(timeout=MOTION_TIMEOUT_MS)  # the policy's proposal is on the screen
        before = _gripper(page)

        accept.click()  # the player takes the robot's proposal
        expect(page.locator("#turn")).to_have_text("1", timeout=MOTION_TIMEOUT_MS)
        accepted = _gripper(page)
        assert accepted != before
        assert accepted[0] == pytest.approx(0.4, abs=0.03) and accepted[1] == pytest.approx(0.62, abs=0.03)

        expect(accept).to_be_enabled(timeout=MOTION_TIMEOUT_MS)  # a new proposal for the new state
        box = page.locator("#view").bounding_box()  # ... and corrects the next one with a click
        page.mouse.click(box["x"] + 0.3 * box["width"], box["y"] + 0.55 * box["height"])
        expect(page.locator("#turn")).to_have_text("2", timeout=MOTION_TIMEOUT_MS)
        corrected = _gripper(page)
        assert corrected[0] == pytest.approx(0.3, abs=0.03) and corrected[1] == pytest.approx(0.55, abs=0.03)

        page.click("#next-button")
        expect(page.locator("#turn")).to_have_text("0", timeout=MOTION_TIMEOUT_MS)
        page.close()
    finally:
        server.stop()
        recorder.close()

    ds = LeRobotDataset(play_config.repo_id, root=play_config.root)
    assert ds.num_episodes == 1 and ds.num_frames == 3  # accept, correct, the terminal frame
    assert [bool(ds[i][CORRECTION].item()) for i in range(2)] == [False, True]
    assert ds[0][ACTION].numpy() == pytest.approx(_FixedPolicy.action, abs=0.01)  # the proposal, executed
    assert ds[1][ACTION].numpy()[:2] == pytest.approx([0.3, 0.55], abs=0.01)  # the player's click
    assert int(ds[0][SOURCE].item()) == SOURCE_CODES["correction"]


def test_survey_page_stores_the_answers(browser, served, play_config) -> None:
    from playwright.sync_api import expect

    from lerobot_dough.teleoperators.dough_game.store import GameStore

    server, _ = served
    page = browser.new_page()
    page.goto(server.url + "survey?player=Ann")
    page.wait_for_selector("#submit-survey")
    assert page.locator("#survey").get_attribute("data-items") == "24"
    page.click("#submit-survey")
    expect(page.locator("#result")).to_contain_text("24 question(s) still need an answer")
    for item in page.locator(".item").all():
        item.locator("input[type=radio]").nth(1).check()  # the second choice of every item
    page.fill("#comment", "fun")
    page.click("#submit-survey")
    expect(page.locator("#result")).to_contain_text("Thank you")
    (answers,) = GameStore(play_config.db_path).survey_responses()
    assert answers["sus_1"] == 2 and answers["tlx_mental"] == 5 and answers["overall"] == 2
    assert answers["comment"] == "fun" and len(answers) == 25
    page.close()
