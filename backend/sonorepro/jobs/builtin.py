"""Job kinds every worker can run, independent of the clinical services."""

from __future__ import annotations

import time
from typing import Any

from sonorepro.jobs.core import JobContext, JobKind

MAX_SLEEP_S = 600.0


def _sleep(context: JobContext, payload: dict[str, Any]) -> dict[str, Any]:
    """Sleep ``payload["seconds"]`` reporting progress: a deployment check that a worker picks up and runs jobs."""
    seconds = float(payload.get("seconds", 1.0))
    if not 0.0 <= seconds <= MAX_SLEEP_S:
        raise ValueError(f"seconds must be between 0 and {MAX_SLEEP_S:g}, got {seconds}")
    steps = max(1, int(seconds / 0.05))
    for step in range(steps):
        time.sleep(seconds / steps)
        context.progress((step + 1) / steps, f"slept {(step + 1) * seconds / steps:.2f} s")
    return {"slept_s": seconds, "worker": context.worker_id}


#: ``diagnostic.sleep``: used by ``sonorepro worker --check`` and the durability tests.
BUILTIN_KINDS: dict[str, JobKind] = {"diagnostic.sleep": JobKind(run=_sleep)}
