"""API tests of the game server: FastAPI TestClient + WebSocket against the real simulated cell."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from lerobot_dough.actions import as_action
from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend
from lerobot_dough.teleoperators.dough_game.config import DoughGameConfig, ServerSettings
from lerobot_dough.teleoperators.dough_game.protocol import Click, parse_client_message
from lerobot_dough.teleoperators.dough_game.store import GameStore

from .helpers import FlakyBackend, WsDriver, session_of

BAD_MESSAGES = [
    ("not json", "not valid JSON"),
    ('{"type": "click", "x": 1.5, "y": 0.5, "gamma": 0, "d": 0.5}', "less than or equal to 1"),
    ('{"type": "click", "x": -0.1, "y": 0.5, "gamma": 0, "d": 0.5}', "greater than or equal to 0"),
    ('{"type": "click", "x": NaN, "y": 0.5, "gamma": 0, "d": 0.5}', "finite"),
    ('{"type": "click", "x": 0.5, "y": 0.5, "gamma": 2, "d": 0.5}', "gamma"),
    ('{"type": "click", "x": "0.5", "y": 0.5, "gamma": 0, "d": 0.5}', "valid number"),
    ('{"type": "click", "x": 0.5, "y": 0.5, "gamma": 0}', "d: Field required"),
    ('{"type": "click", "x": 0.5, "y": 0.5, "gamma": 0, "d": 0.5, "speed": 9}', "Extra inputs"),
    ('{"type": "teleport"}', "does not match any of the expected tags"),
    ("[1, 2]", "JSON object"),
    ('{"type": "ping", "t": 0.0, "pad": "' + "x" * 3000 + '"}', "too long"),
]


def test_a_click_parses_into_the_action_dict_the_game_executes() -> None:
    msg = parse_client_message('{"type": "click", "x": 0.25, "y": 0.5, "gamma": -1, "d": 1}')
    assert isinstance(msg, Click)
    assert msg.action == {"x": 0.25, "y": 0.5, "gamma": -1, "d": 1.0}
    np.testing.assert_array_equal(as_action(msg.action, in_range=True), [0.25, 0.5, -1.0, 1.0])


class CountingBackend(SimCellBackend):
    def __init__(self) -> None:
        super().__init__(seed=0)
        self.actions: list[np.ndarray] = []

    def act(self, action):
        self.actions.append(np.asarray(action).copy())
        return super().act(action)


def test_malformed_messages_are_rejected_and_never_reach_the_robot(make_client) -> None:
    backend = CountingBackend()
    client, game, _ = make_client(backend=backend)
    with client.websocket_connect("/ws") as ws:
        drv = WsDriver(ws)
        drv.send(type="start", name="Ann", mode="game")
        drv.state(lambda s: session_of(s) is not None)
        for text, expected in BAD_MESSAGES:
            ws.send_text(text)
            assert expected in drv.error(), text
        ws.send_bytes(b"\x00\x01")
        assert "binary messages are not accepted" in drv.error()
        # A player name with markup is refused as well (it ends up on the leaderboard page).
        drv.send(type="start", name="<img src=x>", mode="game")
        assert "name" in drv.error()
    assert backend.actions == []
    assert game.snapshot()["gripper"] is not None


def test_click_moves_the_gripper_and_counts_a_turn(make_client) -> None:
    client, _, recorder = make_client()
    with client.websocket_connect("/ws") as ws:
        drv = WsDriver(ws)
        before = drv.state()["gripper"]
        drv.send(type="start", name="Ann")
        drv.state(lambda s: session_of(s) is not None)
        frames_before = drv.frames
        drv.send(type="click", x=0.3, y=0.5, gamma=1, d=0.8)
        after = drv.state(lambda s: session_of(s)["turn"] == 1 and not s["busy"])
        assert after["gripper"] != before
        assert after["gripper"][:2] == pytest.approx([0.3, 0.5], abs=0.02)
        assert after["gripper"][2] == 1
        assert after["last_action"] == pytest.approx([0.3, 0.5, 1, 0.8])
        # The new image follows the state (a binary JPEG frame).
        drv.until(lambda m: drv.frames > frames_before, limit=50) if drv.frames == frames_before else None
        assert drv.frames > frames_before
        # Stopping commits the episode of the clicked goal (leaving without "stop" commits too: see
        # test_leaving_commits_the_episode_even_while_the_worker_is_busy).
        drv.send(type="stop")
        drv.state(lambda s: session_of(s) is None)
    assert recorder.num_episodes == 1


class SlowBackend(CountingBackend):
    """Each motion takes 0.3 s, like a real arm: long enough for a burst of clicks to arrive meanwhile."""

    def act(self, action):
        time.sleep(0.3)
        return super().act(action)


def test_clicks_sent_while_the_robot_moves_are_refused_not_queued(make_client) -> None:
    backend = SlowBackend()
    client, _, recorder = make_client(backend=backend)
    with client.websocket_connect("/ws") as ws:
        drv = WsDriver(ws)
        drv.send(type="start", name="Ann", mode="game")
        drv.state(lambda s: session_of(s) is not None and not s["busy"])
        for i in range(20):  # a burst: every click after the first is made on an image the move invalidates
            drv.send(type="click", x=0.2 + 0.02 * i, y=0.5, gamma=0, d=0.5)
        refused = [drv.error() for _ in range(19)]
        assert all("still moving" in text for text in refused)
        done = drv.state(lambda s: session_of(s)["turn"] >= 1 and not s["busy"])
        assert session_of(done)["turn"] == 1 and len(backend.actions) == 1
        assert backend.actions[0][0] == pytest.approx(0.2)
        # Once the move is shown, the next click runs.
        drv.send(type="click", x=0.6, y=0.5, gamma=0, d=0.5)
        assert session_of(drv.state(lambda s: session_of(s)["turn"] == 2 and not s["busy"]))["turn"] == 2
        drv.send(type="stop")
        drv.state(lambda s: session_of(s) is None)
    assert len(backend.actions) == 2
    assert recorder.num_episodes == 1


def test_token_is_required_off_loopback(make_client, play_config) -> None:
    with pytest.raises(ValueError, match="token"):
        ServerSettings(host="0.0.0.0").validate()
    with pytest.raises(ValueError, match="token"):
        DoughGameConfig(host="0.0.0.0")
    with pytest.raises(ValueError, match="at least 8"):
        ServerSettings(token="short").validate()
    token = "s3cret-token-for-tests"
    play_config.host = "0.0.0.0"  # the app is served by the TestClient; the setting only decides the checks
    client, _, _ = make_client(token=token)
    assert client.get("/").status_code == 401
    assert client.get("/api/leaderboard").status_code == 401
    assert client.get("/api/state", headers={"Authorization": "Bearer wrong-token-xx"}).status_code == 401
    assert client.get("/api/state", headers={"X-Dough-Token": token}).status_code == 200
    ok = client.get(f"/?token={token}")
    assert ok.status_code == 200 and "Dough shaping" in ok.text
    assert "HttpOnly" in ok.headers["set-cookie"]
    # The cookie set by the page load authorises its assets and its WebSocket.
    assert client.get("/static/game.js").status_code == 200
    with client.websocket_connect("/ws") as ws:
        assert WsDriver(ws).state()["type"] == "state"
    client.cookies.clear()
    assert client.get("/static/game.js").status_code == 401
    with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect("/ws") as ws:
        ws.receive_text()
    assert exc.value.code == 4401
    with pytest.raises(WebSocketDisconnect), client.websocket_connect("/ws?token=wrong-token-xx") as ws:
        ws.receive_text()
    with client.websocket_connect(f"/ws?token={token}") as ws:
        assert WsDriver(ws).state()["type"] == "state"


def test_cross_origin_websocket_is_refused(make_client) -> None:
    client, _, _ = make_client()
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect("/ws", headers={"Origin": "http://evil.example"}) as ws,
    ):
        ws.receive_text()
    assert exc.value.code == 4403


def test_dns_rebinding_is_refused_without_a_token(make_client, play_config) -> None:
    # A page whose host name resolves to 127.0.0.1 is same-origin with itself: its Origin matches its Host, so
    # only the Host name tells it from the player's own browser.
    client, _, _ = make_client()
    rebound = "rebind.example:8765"
    assert client.get("/", headers={"Host": rebound}).status_code == 403
    assert client.get("/api/state", headers={"Host": rebound}).status_code == 403
    assert "--token" in client.get("/api/state", headers={"Host": rebound}).json()["detail"]
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect("/ws", headers={"Host": rebound, "Origin": f"http://{rebound}"}) as ws,
    ):
        ws.receive_text()
    assert exc.value.code == 4403
    for host in ("localhost:8765", "127.0.0.1:8765", "[::1]:8765", "LOCALHOST", "127.0.0.1"):
        assert client.get("/api/state", headers={"Host": host}).status_code == 200, host
    with client.websocket_connect("/ws", headers={"Host": "localhost:8765"}) as ws:
        assert WsDriver(ws).state()["type"] == "state"


def test_with_a_token_any_host_name_is_served(make_client) -> None:
    token = "s3cret-token-for-tests"
    client, _, _ = make_client(token=token)
    headers = {"Host": "dough-cell.lab:8765", "X-Dough-Token": token}
    assert client.get("/api/state", headers=headers).status_code == 200
    assert client.get("/api/state", headers={"Host": "dough-cell.lab:8765"}).status_code == 401


def test_one_controlling_player_at_a_time(make_client) -> None:
    client, game, _ = make_client()
    with client.websocket_connect("/ws") as ws1, client.websocket_connect("/ws") as ws2:
        p1, p2 = WsDriver(ws1), WsDriver(ws2)
        p1.send(type="start", name="Ann")
        assert p1.state(lambda s: session_of(s) is not None)["role"] == "player"
        watcher_view = p2.state(lambda s: s["controlled"])
        assert watcher_view["role"] == "watcher"
        p2.send(type="start", name="Bob")
        assert "Ann is playing" in p2.error()
        p2.send(type="click", x=0.5, y=0.5, gamma=0, d=0.5)
        assert "you are watching" in p2.error()
        p2.send(type="next")
        assert "you are watching" in p2.error()
        assert game.session.player == "Ann" and game.session.turn == 0
        p1.send(type="stop")
        p1.state(lambda s: session_of(s) is None)
        p2.send(type="start", name="Bob")
        assert (
            p2.state(lambda s: session_of(s) is not None and s["role"] == "player")["session"]["player"]
            == "Bob"
        )


def _play_full_game(drv: WsDriver, name: str) -> dict:
    drv.send(type="start", name=name)
    drv.state(lambda s: session_of(s) is not None and not s["busy"])
    for i in range(4):  # each "next" once the previous one is shown (one sent earlier would be refused)
        drv.send(type="next")
        drv.state(lambda s, i=i: not s["busy"] and session_of(s)["goal_index"] == i + 1)
    drv.send(type="next")
    return drv.until(lambda m: m["type"] == "game_over")


def test_leaderboard_persists_across_app_restarts(make_client, play_config) -> None:
    client, _, recorder = make_client()
    with client.websocket_connect("/ws") as ws:
        over = _play_full_game(WsDriver(ws), "Ann")
    assert over["rank"] == 1 and over["player"] == "Ann"
    client.__exit__(None, None, None)  # the app (and its server loop) is gone
    recorder.close()
    # A new app on the same database file sees the score.
    play_config.record = False
    client2, _, _ = make_client(cfg=play_config)
    entries = client2.get("/api/leaderboard").json()["entries"]
    assert [e["player"] for e in entries] == ["Ann"]
    assert entries[0]["goals_done"] == 5
    assert entries[0]["total_score"] == pytest.approx(over["total_score"])
    assert GameStore(play_config.db_path).leaderboard()[0].player == "Ann"
    assert client2.get("/api/leaderboard?limit=0").status_code == 422


def _start_and_play_one_turn(ws) -> WsDriver:
    """Start a session as "Ann" and play one click; returns the driver once the turn is done."""
    drv = WsDriver(ws)
    drv.send(type="start", name="Ann")
    drv.state(lambda s: session_of(s) is not None)
    drv.send(type="click", x=0.5, y=0.55, gamma=0, d=0.2)
    drv.state(lambda s: session_of(s)["turn"] == 1 and not s["busy"])
    return drv


def test_outage_is_shown_and_recorded_episodes_survive(make_client) -> None:
    backend = FlakyBackend(SimCellBackend(seed=1))
    client, _, recorder = make_client(backend=backend)
    with client.websocket_connect("/ws") as ws:
        drv = _start_and_play_one_turn(ws)
        backend.down = True
        drv.send(type="click", x=0.4, y=0.55, gamma=0, d=0.2)
        assert "robot controller not reachable" in drv.error()
        shown = drv.state(lambda s: s["outage"] is not None)
        assert "not reachable" in shown["outage"]
        # The transition recorded before the outage is already committed to the dataset.
        assert recorder.num_episodes == 1
        drv.send(type="next")
        assert "unavailable" in drv.error()
        backend.down = False
        t0 = time.monotonic()
        drv.state(lambda s: s["outage"] is None)
        assert time.monotonic() - t0 < 15
        drv.send(type="click", x=0.6, y=0.55, gamma=0, d=0.2)
        drv.state(lambda s: session_of(s)["turn"] == 2 and not s["busy"])
        drv.send(type="next")
        drv.state(lambda s: session_of(s)["goal_index"] == 1)
    assert recorder.num_episodes == 2
    # Leaving closes the episode the server opened for the next goal; wait for that before loading.
    deadline = time.monotonic() + 120
    while recorder.in_episode and time.monotonic() < deadline:
        time.sleep(0.05)
    ds = recorder.load()
    assert ds.num_episodes == 2 and ds.num_frames == 4  # (1 transition + terminal frame) x 2


def test_survey_api_validates_and_stores(make_client, play_config) -> None:
    from .test_survey import full_answers

    client, _, _ = make_client()
    q = client.get("/api/questionnaire").json()
    keys = [item["key"] for section in q["sections"] for item in section["items"]]
    assert len(keys) == 24 and keys[-1] == "sus_10"
    answers = full_answers(sus=[4] * 10)
    missing = {k: v for k, v in answers.items() if k != "tlx_effort"}
    r = client.post("/api/survey", json={"answers": missing})
    assert r.status_code == 422 and "tlx_effort" in r.json()["detail"]
    r = client.post("/api/survey", json={"answers": {**answers, "sus_3": 6}})
    assert r.status_code == 422 and "sus_3" in r.json()["detail"]
    assert client.post("/api/survey", content=b"{oops").status_code == 422
    r = client.post("/api/survey", json={"answers": answers, "player": "Ann"})
    assert r.status_code == 200 and r.json()["ok"]
    stored = GameStore(play_config.db_path).survey_responses()
    assert stored == [answers]
    assert client.get("/survey").status_code == 200


def test_state_json_is_serialisable_and_has_the_goal_line(make_client) -> None:
    client, _, _ = make_client()
    with client.websocket_connect("/ws") as ws:
        drv = WsDriver(ws)
        drv.send(type="start", name="Ann")
        state = drv.state(lambda s: session_of(s) is not None)
    line = state["session"]["goal_line"]
    assert len(line) == 160 and all(0 <= x <= 1 and 0 <= y <= 1 for x, y in line)
    assert state["session"]["goal_name"] == "block" and state["n_goals"] == 5
    # The browser draws the line with the style DoughEnv.render() uses for lerobot-eval's videos.
    assert state["goal_line_style"] == {"colors": ["#ff00ff", "#ffff00"], "dash": 10, "width": 3}
    json.dumps(state)


def test_leaving_commits_the_episode_even_while_the_worker_is_busy(make_client) -> None:
    """The commit on leave is queued behind a slow robot command; closing the socket must not drop it."""
    client, _, recorder = make_client()
    hub = client.app.state.hub
    release = threading.Event()
    with client.websocket_connect("/ws") as ws:
        _start_and_play_one_turn(ws)
        hub.executor.submit(release.wait, 30)  # the single worker is busy when the player leaves
    time.sleep(0.5)
    assert recorder.in_episode
    release.set()
    deadline = time.monotonic() + 60
    while recorder.in_episode and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not recorder.in_episode
    assert recorder.num_episodes == 1
