"""Errors a user can fix: a flag or a file. The commands print their message (no traceback) and exit with 2."""

from __future__ import annotations


class DoughUserError(ValueError):
    """A problem with what the user passed or has on disk; the message names the flag or file and the fix."""


class CollectSettingsError(DoughUserError):
    """``collect`` was asked to resume into a folder recorded with other settings, or to replace a dataset."""
