"""Shared tiny datasets for the IQL tests (built once per test session and worker)."""

from __future__ import annotations

from pathlib import Path

import pytest
from iql_data import dent_dataset, dough_like_dataset, point_mass_dataset


@pytest.fixture(scope="session")
def point_mass_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("point_mass") / "ds"
    point_mass_dataset(root)
    return root


@pytest.fixture(scope="session")
def dough_like_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("dough_like") / "ds"
    dough_like_dataset(root)
    return root


@pytest.fixture(scope="session")
def dent_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dent_dataset(tmp_path_factory.mktemp("dent") / "ds")
