"""The dough feature dict, its validation and load-time errors naming the bad column."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from lerobot_dough.constants import ACTION, DONE, GOAL_WIDTH, OBS_GOAL, OBS_IMAGE, OBS_STATE, REWARD
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.schema import (
    DoughSchemaError,
    dough_features,
    validate_dough_dataset,
)


def test_features_declare_the_schema() -> None:
    ft = dough_features()
    assert ft[OBS_IMAGE]["dtype"] == "image" and ft[OBS_IMAGE]["shape"] == (128, 128, 3)
    assert dough_features(use_videos=True)[OBS_IMAGE]["dtype"] == "video"
    assert ft[OBS_STATE]["names"] == ["x", "y", "gamma", "d"] and ft[ACTION]["shape"] == (4,)
    assert ft[OBS_GOAL] == {"dtype": "float32", "shape": (GOAL_WIDTH,), "names": None}
    assert ft[REWARD]["dtype"] == "float32" and ft[DONE]["dtype"] == "bool"
    validate_dough_dataset(ft)
    with pytest.raises(ValueError, match="positive"):
        dough_features(image_size=0)


@pytest.mark.parametrize(
    ("edit", "column", "message"),
    [
        (lambda f: f.pop(OBS_GOAL), OBS_GOAL, "missing"),
        (lambda f: f.pop(REWARD), REWARD, "missing"),
        (lambda f: f[OBS_GOAL].update(shape=(64,)), OBS_GOAL, r"shape is \(64,\)"),
        (lambda f: f[REWARD].update(dtype="float64"), REWARD, "dtype is 'float64'"),
        (lambda f: f[OBS_IMAGE].update(shape=(96, 128, 3)), OBS_IMAGE, "square"),
        (lambda f: f["source"].update(dtype="string"), "source", "dtype"),
    ],
)
def test_validation_names_the_column(edit, column: str, message: str) -> None:
    ft = dough_features()
    edit(ft)
    with pytest.raises(DoughSchemaError, match=message) as err:
        validate_dough_dataset(ft)
    assert err.value.column == column and repr(column) in str(err.value)


def _copy_with_info(src: Path, dst: Path, edit) -> Path:
    shutil.copytree(src, dst)
    info_path = dst / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    edit(info["features"])
    info_path.write_text(json.dumps(info))
    return dst


def test_load_rejects_bad_datasets(small_dataset: tuple[Path, list[dict]], tmp_path: Path) -> None:
    root, _ = small_dataset
    ds = load_dough_dataset(
        "local/dough_test", root=root, delta_timestamps={OBS_IMAGE: [0.0, 0.2], REWARD: [0.0, 0.2]}
    )
    item = ds[0]
    assert item[OBS_IMAGE].shape == (2, 3, 128, 128) and item[REWARD].shape == (2,)
    assert item[f"{OBS_IMAGE}_is_pad"].tolist() == [False, False]
    last = ds[3]  # terminal frame of episode 0: its "next" is padding
    assert last[f"{OBS_IMAGE}_is_pad"].tolist() == [False, True] and bool(last[DONE])
    validate_dough_dataset(ds)
    validate_dough_dataset(ds.meta)

    no_goal = _copy_with_info(root, tmp_path / "no_goal", lambda f: f.pop(OBS_GOAL))
    with pytest.raises(DoughSchemaError, match=r"'observation.goal': missing"):
        load_dough_dataset("local/x", root=no_goal)
    wide = _copy_with_info(root, tmp_path / "wide", lambda f: f[OBS_GOAL].update(shape=[256]))
    with pytest.raises(DoughSchemaError, match=r"'observation.goal': shape is \(256,\)"):
        load_dough_dataset("local/x", root=wide)
    # Declared right but stored wrong: info.json says float64 rewards, the parquet holds float32.
    f64 = _copy_with_info(root, tmp_path / "f64", lambda f: f[REWARD].update(dtype="float64"))
    with pytest.raises(DoughSchemaError, match=r"'next\.reward'"):
        validate_dough_dataset(_meta(f64), goal_width=GOAL_WIDTH)
    with pytest.raises(DoughSchemaError, match=r"observation\.goal"):
        load_dough_dataset("local/dough_test", root=root, goal_width=64)


def _meta(root: Path):
    from lerobot.datasets import LeRobotDatasetMetadata

    return LeRobotDatasetMetadata("local/x", root=root)
