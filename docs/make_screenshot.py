"""Render ``docs/game.png``: the game UI in headless Chromium after a few clicks on the simulated cell.

python docs/make_screenshot.py [--out docs/game.png] [--chromium /usr/bin/chromium]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend
from lerobot_dough.teleoperators.dough_game.browser import CHROMIUM_ARGS
from lerobot_dough.teleoperators.dough_game.play import PlayConfig, build_game
from lerobot_dough.teleoperators.dough_game.server import GameServer

#: (x, y, gamma, opening 0..100) clicks that dent the block a little before the picture is taken.
CLICKS = [(0.45, 0.62, 0, 0), (0.55, 0.62, 0, 0), (0.62, 0.45, 1, 80)]


def make_screenshot(out: Path, chromium: str) -> Path:
    from playwright.sync_api import expect, sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        cfg = PlayConfig(root=Path(tmp) / "dataset", db_path=Path(tmp) / "game.sqlite", port=0, record=False)
        game, _ = build_game(cfg, backend=SimCellBackend(seed=0))
        game.store.add_score("Grace", 3.41, 5, 42)
        game.store.add_score("Alan", 2.87, 5, 35)
        with GameServer(game, cfg) as server, sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 960, "height": 860}, device_scale_factor=1)
            page.goto(server.url)
            page.fill("#player-name", "Ada")
            page.click("#start-button")
            expect(page.locator("#goal-label")).to_contain_text("1/5")
            box = page.locator("#view").bounding_box()
            for turn, (x, y, gamma, opening) in enumerate(CLICKS, start=1):
                page.click(f"#orientation button[data-gamma='{gamma}']")
                page.locator("#opening").fill(str(opening))
                page.mouse.click(box["x"] + x * box["width"], box["y"] + y * box["height"])
                expect(page.locator("#turn")).to_have_text(str(turn), timeout=120_000)
            # Show the white guide line from the last command to the cursor.
            page.mouse.move(box["x"] + 0.35 * box["width"], box["y"] + 0.55 * box["height"])
            page.wait_for_timeout(1500)  # one running-score refresh
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out), full_page=True)
            browser.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("game.png"))
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = parser.parse_args()
    print(make_screenshot(args.out, args.chromium))


if __name__ == "__main__":
    main()
