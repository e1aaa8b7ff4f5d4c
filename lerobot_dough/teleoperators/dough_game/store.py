"""SQLite persistence of the game: players, the leaderboard and survey answers (one file, survives restarts).

One short-lived connection per call keeps the store safe to use from the server's worker threads; WAL mode
lets the leaderboard be read while a score is written.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_SCHEMA = """
CREATE TABLE IF NOT EXISTS players (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS scores (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    player_id INTEGER NOT NULL REFERENCES players(id),
    mode TEXT NOT NULL,
    total_score REAL NOT NULL,
    goals_done INTEGER NOT NULL,
    turns INTEGER NOT NULL,
    created_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS survey_responses (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    player_id INTEGER REFERENCES players(id),
    answers TEXT NOT NULL,
    created_at REAL NOT NULL
);
"""


@dataclass(frozen=True)
class ScoreEntry:
    rank: int
    player: str
    total_score: float
    goals_done: int
    turns: int
    created_at: float


class GameStore:
    """Players, scores and survey responses in one SQLite file."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as con:
            con.execute("PRAGMA journal_mode=WAL")
            con.executescript(_SCHEMA)

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        con = sqlite3.connect(self.path, timeout=10.0)
        try:
            with con:  # commits on success, rolls back on error
                yield con
        finally:
            con.close()

    # --- players ---------------------------------------------------------------------------------------------
    def player_id(self, name: str) -> int:
        """The stable id of a player name (created on first use); datasets store this id, not the name."""
        name = name.strip()
        if not name:
            raise ValueError("player name must not be empty")
        with self._connect() as con:
            con.execute("INSERT OR IGNORE INTO players (name, created_at) VALUES (?, ?)", (name, time.time()))
            (pid,) = con.execute("SELECT id FROM players WHERE name = ?", (name,)).fetchone()
        return int(pid)

    # --- leaderboard -----------------------------------------------------------------------------------------
    def add_score(
        self, player: str, total_score: float, goals_done: int, turns: int, mode: str = "game"
    ) -> int:
        """Record one finished session; returns its rank on the leaderboard of ``mode`` (1 = best)."""
        if not (total_score == total_score) or total_score < 0:  # rejects NaN too
            raise ValueError(f"total_score must be a non-negative number, got {total_score}")
        pid = self.player_id(player)
        with self._connect() as con:
            con.execute(
                "INSERT INTO scores (player_id, mode, total_score, goals_done, turns, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (pid, mode, float(total_score), int(goals_done), int(turns), time.time()),
            )
            (better,) = con.execute(
                "SELECT COUNT(*) FROM scores WHERE mode = ? AND total_score > ?", (mode, float(total_score))
            ).fetchone()
        return int(better) + 1

    def leaderboard(self, limit: int = 10, mode: str = "game") -> list[ScoreEntry]:
        """Best sessions first (ties: the earlier one first)."""
        with self._connect() as con:
            rows = con.execute(
                "SELECT p.name, s.total_score, s.goals_done, s.turns, s.created_at FROM scores s "
                "JOIN players p ON p.id = s.player_id WHERE s.mode = ? "
                "ORDER BY s.total_score DESC, s.created_at ASC LIMIT ?",
                (mode, int(limit)),
            ).fetchall()
        return [ScoreEntry(i + 1, *row) for i, row in enumerate(rows)]

    # --- survey ----------------------------------------------------------------------------------------------
    def add_survey_response(self, answers: dict[str, Any], player: str | None = None) -> int:
        pid = self.player_id(player) if player else None
        with self._connect() as con:
            cur = con.execute(
                "INSERT INTO survey_responses (player_id, answers, created_at) VALUES (?, ?, ?)",
                (pid, json.dumps(answers, sort_keys=True), time.time()),
            )
        return int(cur.lastrowid)

    def survey_responses(self) -> list[dict[str, Any]]:
        with self._connect() as con:
            rows = con.execute("SELECT answers FROM survey_responses ORDER BY id").fetchall()
        return [json.loads(row[0]) for row in rows]
