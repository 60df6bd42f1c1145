"""The one error type of the recording package."""

from __future__ import annotations


class RecordingError(ValueError):
    """A recording cannot be written or read as asked: not an MCAP recording of ours, corrupt beyond recovery,
    unfinished (left open by a crash), or a writer used after ``close()``. The message says what to do."""
