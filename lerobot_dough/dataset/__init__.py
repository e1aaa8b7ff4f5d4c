"""Dough datasets: the LeRobotDataset v3 schema, the crash-safe recorder, relative actions, splits, Hub push.

``docs/dataset.md`` is the full description. The names other modules use:

- :func:`dough_features`, :func:`validate_dough_dataset`, :func:`load_dough_dataset`, :class:`DoughSchemaError`
- :class:`DoughRecorder` (the one way to write dough data)
"""

from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import DoughRecorder, recover_interrupted_write
from lerobot_dough.dataset.schema import (
    DoughSchemaError,
    dough_features,
    source_code,
    validate_dough_dataset,
)

__all__ = [
    "DoughRecorder",
    "DoughSchemaError",
    "dough_features",
    "load_dough_dataset",
    "recover_interrupted_write",
    "source_code",
    "validate_dough_dataset",
]
