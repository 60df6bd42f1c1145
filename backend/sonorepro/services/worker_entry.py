"""The task rq work horses run: a fresh interpreter builds the job runtime from the settings in its environment
(``sonorepro worker`` puts them there) and runs one job."""

from __future__ import annotations

from sonorepro.jobs.rq_backend import perform_with
from sonorepro.services.context import job_runtime
from sonorepro.settings import load_settings


def perform(job_id: str) -> str:
    """Run the job ``job_id``; returns its final status (or "already taken")."""
    runtime = job_runtime(load_settings())
    try:
        return perform_with(runtime, job_id)
    finally:
        runtime.sessions.kw["bind"].dispose()
