"""The server app fed into a live view its caller started (the browser tests and ``benchmarks/ui.py``).

``sonorepro.api.app.create_app`` now does the wiring itself (starts a LiveView in its lifespan, includes the
proxy router, wraps the scan executor with :func:`~sonorepro.live.executor.with_live_view`); this keeps the
older entry point for callers that start and stop one view themselves.
"""

from __future__ import annotations

from fastapi import FastAPI

from sonorepro.live.view import LiveView
from sonorepro.services.scans import ScanExecutor
from sonorepro.settings import Settings


def create_app_with_live_view(settings: Settings, live: LiveView, *, executor: ScanExecutor | None = None) -> FastAPI:
    """``create_app(settings)`` whose scans also feed ``live`` (started and stopped by the caller) and whose
    ``/api/v1/live`` proxies to it. ``executor`` defaults to the server's own (the control loop)."""
    from sonorepro.api.app import create_app

    return create_app(settings, scan_executor=executor, live_view=live)
