"""The dough LeRobotDataset v3 schema: one definition that every producer and consumer of dough data shares.

``docs/dataset.md`` documents each column. Producers write through :class:`lerobot_dough.dataset.recorder.DoughRecorder`
(which uses :func:`dough_features`); consumers load through :func:`load_dough_dataset`, which checks the schema
first so that a dataset without goal/reward columns, with a wrong goal width or a wrong dtype fails with an
error that names the column instead of failing somewhere deep inside training.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata

from lerobot_dough.constants import (
    ACTION,
    ACTION_DIM,
    ACTION_NAMES,
    AUGMENT_PARAMS,
    AUGMENT_PARAMS_DIM,
    CORRECTION,
    DONE,
    GOAL_WIDTH,
    KEYFRAME,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_IOU,
    OBS_STATE,
    PLAYER_ID,
    POLICY_IMAGE_SIZE,
    REWARD,
    SESSION,
    SOURCE,
    SOURCE_CODES,
    STATE_NAMES,
    TRUNCATED,
    TURN,
)
from lerobot_dough.dataset.integrity import (
    INFO_FILE,
    DoughDatasetError,
)
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

#: Storage of ``observation.image`` when a caller does not choose: lossless PNG images in parquet, so that rewards
#: recomputed from stored frames match ``next.reward`` exactly (docs/dataset.md has the measurements: video is
#: smaller and in the measured run also faster; pass ``use_videos=True`` for it).
DEFAULT_USE_VIDEOS: bool = False

#: Columns without which a dataset is not a dough dataset (``observation.image`` is checked separately).
REQUIRED_COLUMNS: tuple[str, ...] = (OBS_STATE, OBS_GOAL, ACTION, REWARD, DONE)
#: Bookkeeping columns written by DoughRecorder; datasets from other tools may lack them (a warning, not an error).
BOOKKEEPING_COLUMNS: tuple[str, ...] = (
    OBS_IOU,
    TURN,
    SESSION,
    PLAYER_ID,
    SOURCE,
    AUGMENT_PARAMS,
    KEYFRAME,
    CORRECTION,
)
#: Columns checked when present but not required: datasets recorded before they existed still load, and their
#: readers say what they assume instead (``next.truncated``: every episode end counts as a terminal).
OPTIONAL_COLUMNS: tuple[str, ...] = (TRUNCATED,)
#: Inverse of ``SOURCE_CODES``.
SOURCE_NAMES: dict[int, str] = {code: name for name, code in SOURCE_CODES.items()}


class DoughSchemaError(DoughUserError):
    """A dataset does not follow the dough schema; the message names the offending column (and file)."""

    def __init__(self, column: str, problem: str, where: Path | None = None):
        self.column, self.problem, self.where = column, problem, where
        text = f"dough dataset column {column!r}: {problem}"
        if where is not None:
            text += (
                f" (in {where}): the dataset was changed since it was written; restore the original file, or"
                " record the dataset again"
            )
        super().__init__(text)


def source_code(source: int | str) -> int:
    """Map a source name (``"human"``, ``"scripted"``, ...) or code to its integer code, rejecting unknown ones."""
    if isinstance(source, str):
        if source not in SOURCE_CODES:
            raise ValueError(f"unknown source {source!r}; expected one of {sorted(SOURCE_CODES)}")
        return SOURCE_CODES[source]
    code = int(source)
    if code not in SOURCE_NAMES:
        raise ValueError(f"unknown source code {source!r}; expected one of {sorted(SOURCE_NAMES)}")
    return code


def dough_features(
    image_size: int = POLICY_IMAGE_SIZE,
    goal_width: int = GOAL_WIDTH,
    use_videos: bool = DEFAULT_USE_VIDEOS,
) -> dict[str, dict[str, Any]]:
    """The LeRobot feature dict of a dough dataset (pass to ``LeRobotDataset.create(features=...)``).

    One frame per transition (s_t, a_t, IoU(s_{t+1})) plus a terminal frame per episode (docs/design.md). The
    terminal frame holds s_T with ``next.done``; its ``next.truncated`` says whether the episode was cut by a
    time limit (s_T is then a state to bootstrap from) or truly ended (nothing to bootstrap).
    """
    if image_size <= 0 or goal_width <= 0:
        raise ValueError(f"image_size and goal_width must be positive, got {image_size} and {goal_width}")
    one = (1,)
    return {
        OBS_IMAGE: {
            "dtype": "video" if use_videos else "image",
            "shape": (image_size, image_size, 3),
            "names": ["height", "width", "channels"],
        },
        OBS_STATE: {"dtype": "float32", "shape": (ACTION_DIM,), "names": list(STATE_NAMES)},
        OBS_GOAL: {"dtype": "float32", "shape": (goal_width,), "names": None},
        ACTION: {"dtype": "float32", "shape": (ACTION_DIM,), "names": list(ACTION_NAMES)},
        REWARD: {"dtype": "float32", "shape": one, "names": None},
        DONE: {"dtype": "bool", "shape": one, "names": None},
        TRUNCATED: {"dtype": "bool", "shape": one, "names": None},
        # IoU(s_t): with next.reward = IoU(s_{t+1}) the relative reward is computable for every frame.
        OBS_IOU: {"dtype": "float32", "shape": one, "names": None},
        TURN: {"dtype": "int64", "shape": one, "names": None},
        SESSION: {"dtype": "int64", "shape": one, "names": None},
        PLAYER_ID: {"dtype": "string", "shape": one, "names": None},
        SOURCE: {"dtype": "int64", "shape": one, "names": None},
        AUGMENT_PARAMS: {"dtype": "float32", "shape": (AUGMENT_PARAMS_DIM,), "names": None},
        KEYFRAME: {"dtype": "bool", "shape": one, "names": None},
        CORRECTION: {"dtype": "bool", "shape": one, "names": None},
    }


def _features_of(
    ds_or_meta: LeRobotDataset | LeRobotDatasetMetadata | Mapping[str, Any],
) -> tuple[dict, Path | None]:
    if isinstance(ds_or_meta, LeRobotDataset):
        return dict(ds_or_meta.meta.features), Path(ds_or_meta.root)
    if isinstance(ds_or_meta, LeRobotDatasetMetadata):
        return dict(ds_or_meta.features), Path(ds_or_meta.root)
    if isinstance(ds_or_meta, Mapping):
        return dict(ds_or_meta), None
    raise TypeError(
        f"expected a LeRobotDataset, LeRobotDatasetMetadata or feature dict, got {type(ds_or_meta)}"
    )


def _check(features: dict, key: str, dtype: str | tuple[str, ...], shape: tuple[int, ...] | None) -> None:
    if key not in features:
        raise DoughSchemaError(key, "missing (every dough dataset needs it; see docs/dataset.md)")
    ft = features[key]
    dtypes = (dtype,) if isinstance(dtype, str) else dtype
    if ft.get("dtype") not in dtypes:
        raise DoughSchemaError(
            key, f"dtype is {ft.get('dtype')!r}, expected {' or '.join(map(repr, dtypes))}"
        )
    if shape is not None and tuple(ft.get("shape", ())) != shape:
        raise DoughSchemaError(key, f"shape is {tuple(ft.get('shape', ()))}, expected {shape}")


def validate_dough_dataset(
    ds_or_meta: LeRobotDataset | LeRobotDatasetMetadata | Mapping[str, Any],
    goal_width: int = GOAL_WIDTH,
    image_size: int | None = None,
) -> None:
    """Raise :class:`DoughSchemaError` naming the column if ``ds_or_meta`` does not follow the dough schema.

    Checks the feature declarations (``meta/info.json``) and, when a dataset root is known, that the stored
    parquet columns carry the declared arrow types (a file rewritten by another tool could disagree).
    ``image_size=None`` accepts any square image size.
    """
    features, root = _features_of(ds_or_meta)
    try:
        _validate_features(features, root, goal_width, image_size)
    except DoughSchemaError as err:
        if root is None or err.where is not None:
            raise
        raise DoughSchemaError(err.column, err.problem, root / INFO_FILE) from None


def _validate_features(features: dict, root: Path | None, goal_width: int, image_size: int | None) -> None:
    expected = dough_features(image_size or POLICY_IMAGE_SIZE, goal_width)
    for key in REQUIRED_COLUMNS:
        _check(features, key, expected[key]["dtype"], tuple(expected[key]["shape"]))
    _check(features, OBS_IMAGE, ("image", "video"), None)
    img_shape = tuple(features[OBS_IMAGE]["shape"])
    if len(img_shape) != 3 or img_shape[2] != 3 or img_shape[0] != img_shape[1]:
        raise DoughSchemaError(OBS_IMAGE, f"shape is {img_shape}, expected a square (H, H, 3) RGB image")
    if image_size is not None and img_shape[0] != image_size:
        raise DoughSchemaError(OBS_IMAGE, f"shape is {img_shape}, expected {(image_size, image_size, 3)}")
    missing = [key for key in BOOKKEEPING_COLUMNS if key not in features]
    for key in (*BOOKKEEPING_COLUMNS, *OPTIONAL_COLUMNS):
        if key in features:
            _check(features, key, expected[key]["dtype"], tuple(expected[key]["shape"]))
    if missing:
        logger.warning("dough dataset lacks the bookkeeping columns %s (defaults are assumed)", missing)
    if root is not None:
        _check_parquet_types(root, features)


def _check_parquet_types(root: Path, features: dict) -> None:
    """Compare the arrow schema of the first data file with the declared features (cheap: footer only)."""
    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        return
    try:
        schema = pq.read_schema(files[0])
    except Exception as err:  # a truncated or overwritten file
        raise DoughDatasetError(
            f"{files[0]} is damaged ({str(err).splitlines()[0]}); restore it from a copy, or record the dataset again"
        ) from err
    for key in (*REQUIRED_COLUMNS, OBS_IOU, *OPTIONAL_COLUMNS):
        if key not in features:
            continue
        if key not in schema.names:
            raise DoughSchemaError(key, "declared in meta/info.json but missing", files[0])
        arrow_type = schema.field(key).type
        # Vectors are (fixed-size) lists: compare their element type.
        value_type = getattr(arrow_type, "value_type", arrow_type)
        declared = features[key]["dtype"]
        if str(value_type) != {"float32": "float", "bool": "bool", "int64": "int64"}.get(declared, declared):
            raise DoughSchemaError(key, f"stored as arrow {arrow_type} but declared {declared!r}", files[0])
        size = getattr(arrow_type, "list_size", None)
        shape = tuple(features[key]["shape"])
        if size is not None and size > 0 and (size,) != shape:
            raise DoughSchemaError(
                key, f"stored with length {size} but meta/info.json declares shape {shape}", files[0]
            )
