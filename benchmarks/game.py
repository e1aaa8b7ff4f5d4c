"""Game frame latency and throughput, measured the way a browser sees them (real uvicorn server + WebSocket).

1. Click-to-new-frame: time from sending a click until the first JPEG frame of the new state arrives, against
   the baseline of the bare simulator step + render (``DoughCell.step`` + ``render_display``) run side by side
   on the same cell; the difference is what the web layer adds (validation, recording, IoU, JPEG, transport).
2. Frames/s delivered to browsers from a live camera (the simulated cell re-rendered at every poll, as a real
   camera changes without actions), for 1 and several watching browsers, against the configured ``fps``.

    python benchmarks/game.py [--clicks 6] [--seconds 5] [--fps 15] [--watchers 3] [--record]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend
from lerobot_dough.teleoperators.dough_game.play import PlayConfig, build_game
from lerobot_dough.teleoperators.dough_game.server import GameServer

#: Clicks alternate between these targets so that every click moves the gripper (and may touch the dough).
TARGETS = [(0.35, 0.55, 0, 0.2), (0.6, 0.6, 1, 0.7), (0.5, 0.45, -1, 1.0), (0.45, 0.65, 0, 0.0)]


class LiveSimBackend(SimCellBackend):
    """The simulated cell seen through a 'live' camera: every poll re-renders (a new frame each time)."""

    live = True


def _ws_url(server: GameServer) -> str:
    return server.url.replace("http://", "ws://") + "ws"


def _recv_state(ws, pred, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = ws.recv(timeout=timeout)
        if isinstance(msg, str):
            data = json.loads(msg)
            if data["type"] == "state" and pred(data):
                return data
    raise TimeoutError("no matching state")


def click_latency(clicks: int, record: bool, tmp: Path) -> tuple[list[float], list[float], list[float], int]:
    cfg = PlayConfig(root=tmp / "dataset", db_path=tmp / "latency.sqlite", port=0, record=record)
    game, recorder = build_game(cfg, backend=SimCellBackend(seed=0))
    latencies, steps, jpeg_sizes = [], [], []
    with GameServer(game, cfg) as server, connect(_ws_url(server), open_timeout=60, max_size=None) as ws:
        ws.send(json.dumps({"type": "start", "name": "bench"}))
        _recv_state(ws, lambda s: s["session"] is not None)
        for i in range(clicks):
            x, y, gamma, d = TARGETS[i % len(TARGETS)]
            turn = i + 1
            frame_version = game.frame_version
            t0 = time.perf_counter()
            ws.send(json.dumps({"type": "click", "x": x, "y": y, "gamma": gamma, "d": d}))
            while True:
                msg = ws.recv(timeout=120)
                if (
                    isinstance(msg, bytes)
                    and game.frame_version > frame_version
                    and game.session.turn >= turn
                ):
                    latencies.append(time.perf_counter() - t0)
                    jpeg_sizes.append(len(msg))
                    break
            steps.append(game.last_step_s or float("nan"))
    if recorder is not None:
        recorder.close()
    # Baseline, side by side: the bare simulator on the same kind of cell, same targets.
    base = SimCellBackend(seed=0)
    base.connect()
    baseline = []
    for i in range(clicks):
        t0 = time.perf_counter()
        base.cell.step(np.array(TARGETS[i % len(TARGETS)], dtype=np.float32))
        base.cell.render_display()
        baseline.append(time.perf_counter() - t0)
    return latencies, baseline, steps, int(statistics.mean(jpeg_sizes)) if jpeg_sizes else 0


def delivered_fps(seconds: float, fps: float, watchers: int, tmp: Path) -> list[float]:
    cfg = PlayConfig(
        root=tmp / "unused", db_path=tmp / f"fps{watchers}.sqlite", port=0, record=False, fps=fps
    )
    game, _ = build_game(cfg, backend=LiveSimBackend(seed=0))
    counts = [0] * watchers
    stop = threading.Event()
    with GameServer(game, cfg) as server:

        def watch(k: int) -> None:
            with connect(_ws_url(server), open_timeout=60, max_size=None) as ws:
                while not stop.is_set():
                    try:
                        msg = ws.recv(timeout=0.5)
                    except TimeoutError:
                        continue
                    if isinstance(msg, bytes):
                        counts[k] += 1

        threads = [threading.Thread(target=watch, args=(k,), daemon=True) for k in range(watchers)]
        for t in threads:
            t.start()
        time.sleep(2.0)  # connect + warm up
        start = list(counts)
        time.sleep(seconds)
        end = list(counts)
        stop.set()
        for t in threads:
            t.join(timeout=10)
    return [(e - s) / seconds for s, e in zip(start, end, strict=True)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clicks", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--fps", type=float, default=15.0)
    parser.add_argument("--watchers", type=int, default=3)
    parser.add_argument(
        "--record", action="store_true", help="record every click into a dataset (as play does)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        lat, base, steps, jpeg = click_latency(args.clicks, args.record, tmp_path)
        fps1 = delivered_fps(args.seconds, args.fps, 1, tmp_path)
        fpsn = delivered_fps(args.seconds, args.fps, args.watchers, tmp_path)
    med = statistics.median
    print(
        f"Game frame latency ({args.clicks} clicks, record={args.record}); JPEG frame ~{jpeg / 1024:.0f} KiB"
    )
    print("| metric | value | baseline | ratio |")
    print("| --- | --- | --- | --- |")
    print(
        f"| click-to-new-frame, median (s) | {med(lat):.3f} | {med(base):.3f} (bare sim step + render) "
        f"| {med(lat) / med(base):.2f}x |"
    )
    print(f"| click-to-new-frame, max (s) | {max(lat):.3f} | {max(base):.3f} | {max(lat) / max(base):.2f}x |")
    overhead = [a - s for a, s in zip(lat, steps, strict=True)]
    print(f"| web-layer overhead per click, median (s) | {med(overhead):.3f} | - | - |")
    print(
        f"| frames/s to 1 browser (live camera) | {fps1[0]:.1f} | {args.fps:.0f} (target fps) "
        f"| {fps1[0] / args.fps:.2f} |"
    )
    mean_n = statistics.mean(fpsn)
    print(
        f"| frames/s to each of {args.watchers} browsers | {mean_n:.1f} (min {min(fpsn):.1f}) "
        f"| {args.fps:.0f} (target fps) | {mean_n / args.fps:.2f} |"
    )


if __name__ == "__main__":
    main()
