"""Live telemetry of a scan or a live recording over a WebSocket (messages: :mod:`sonorepro.services.telemetry`)."""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import Callable

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from sonorepro.api.deps import context_of, websocket_watcher
from sonorepro.services import recordings, scans
from sonorepro.services.context import ServerContext
from sonorepro.services.errors import ServiceError
from sonorepro.services.telemetry import TelemetryHub, status_message
from sonorepro.store.models import RecordingStatus, ScanStatus

router = APIRouter(tags=["scans"])
FINAL = {
    ScanStatus.COMPLETED.value,
    ScanStatus.ABORTED.value,
    ScanStatus.FAILED.value,
    RecordingStatus.STOPPED.value,
    RecordingStatus.KEPT.value,
    RecordingStatus.DISCARDED.value,
}
POLICY_VIOLATION = 1008
StatusOf = Callable[[Session], str]


def _authorise(context: ServerContext, websocket: WebSocket, status_of: StatusOf) -> str | None:
    """The watched object's status if the caller may watch it (clinical roles), else None."""
    with context.sessions() as db:
        if websocket_watcher(context, websocket, db) is None:
            return None
        try:
            return status_of(db)
        except ServiceError:
            return None


async def _stream(websocket: WebSocket, status_of: StatusOf, hub_of: Callable[[], TelemetryHub | None]) -> None:
    """Relay a hub to one client until a final status, after checking who asks."""
    context = context_of(websocket)
    status = await run_in_threadpool(_authorise, context, websocket, status_of)
    if status is None:
        await websocket.close(code=POLICY_VIOLATION, reason="not allowed: log in with a clinical role")
        return
    await websocket.accept()
    hub = hub_of()
    if hub is None:
        await websocket.send_json(status_message(status))
        await websocket.close()
        return
    subscriber = hub.subscribe(asyncio.get_running_loop())
    try:
        while True:
            message = await subscriber.next()
            await websocket.send_text(message.text)  # encoded once by the hub for every client
            if message.type == "status" and message.status in FINAL:
                break
        await websocket.close()
    except WebSocketDisconnect:
        pass
    finally:
        hub.unsubscribe(subscriber)


@router.websocket("/scans/{scan_id}/telemetry")
async def scan_telemetry(websocket: WebSocket, scan_id: uuid.UUID) -> None:
    """Force, pose, progress and reduced-rate ultrasound frames of a running scan; ends with its final status."""
    context = context_of(websocket)
    await _stream(websocket, lambda db: scans.get_scan(db, scan_id).status, lambda: context.scans.hub(scan_id))


@router.websocket("/recordings/{recording_id}/telemetry")
async def recording_telemetry(websocket: WebSocket, recording_id: uuid.UUID) -> None:
    """Force, contact, tracking and reduced-rate frames of a live recording; ends when it stops (or fails)."""
    context = context_of(websocket)
    await _stream(
        websocket,
        lambda db: recordings.get_recording(db, recording_id).status,
        lambda: context.recordings.hub(recording_id),
    )
