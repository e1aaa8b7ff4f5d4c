"""The one resume check: a rerun continues what an earlier run wrote only when its settings are the same.

Every resumable command (``collect``, ``augment``, ``experiment``) keeps the settings its outputs depend on as
a JSON record next to them, and compares them with :func:`check_same_settings` before it adds to them; the
difference is named key by key (``train.policy.discount: recorded 0.9, now 0.95``), with the command's own
way out.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lerobot_dough.utils.errors import DoughUserError


def as_record(settings: Any) -> Any:
    """``settings`` as its JSON record reads back (tuples become lists, paths strings)."""
    return json.loads(json.dumps(settings, default=str))


def settings_diff(recorded: dict[str, Any], current: dict[str, Any], prefix: str = "") -> list[str]:
    """``"key: recorded X, now Y"`` for every leaf that differs; nested mappings are compared key by key."""
    out = []
    for key in [*recorded, *(k for k in current if k not in recorded)]:
        old, new = recorded.get(key), current.get(key)
        if isinstance(old, dict) and isinstance(new, dict):
            out += settings_diff(old, new, f"{prefix}{key}.")
        elif old != new:
            out.append(f"{prefix}{key}: recorded {old!r}, now {new!r}")
    return out


def read_settings(path: Path, fix: str) -> dict[str, Any] | None:
    """The settings record at ``path`` (None when there is none); a damaged one is named with ``fix``."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DoughUserError(f"{path} is not valid JSON ({err}); {fix}") from None
    if not isinstance(data, dict):
        raise DoughUserError(f"{path} should hold a JSON object; {fix}")
    return data


def check_same_settings(
    recorded: dict[str, Any] | None,
    current: dict[str, Any],
    what: str,
    fix: str,
    error: type[DoughUserError] = DoughUserError,
    shown: int = 4,
) -> None:
    """Refuse to resume ``what`` (e.g. "outputs/x holds a collection") when ``recorded`` differs from
    ``current``; the message names the first ``shown`` differences, then ``fix``. No record: nothing to check."""
    if recorded is None:
        return
    differ = settings_diff(as_record(recorded), as_record(current))
    if not differ:
        return
    more = f" (and {len(differ) - shown} more)" if len(differ) > shown else ""
    raise error(f"{what} with other settings ({'; '.join(differ[:shown])}{more}); {fix}")
