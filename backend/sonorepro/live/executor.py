"""Feed the live view from every scan the server runs, through the server's own executor seam.

``create_app(scan_executor=...)`` lets the server choose how a scan runs; :func:`with_live_view` wraps an executor
so the control loop's telemetry and ultrasound frames also reach the :class:`~sonorepro.live.LiveView`, and the
scan's planned path is drawn before the robot moves. The telemetry hub the WebSocket clients read keeps receiving
everything unchanged.
"""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from sonorepro.live.messages import ScenePlan
from sonorepro.live.view import LiveView
from sonorepro.services.scans import ScanExecutor, ScanOutcome, ScanRequest
from sonorepro.services.telemetry import TelemetryHub


class _LiveTee:
    """The scan's hub, with state and frames also offered to the live view (which never blocks)."""

    def __init__(self, hub: TelemetryHub, live: LiveView) -> None:
        self._hub = hub
        self._live = live

    def publish_state(self, sample: Any) -> None:
        self._hub.publish_state(sample)
        self._live.publish(sample)

    def publish_image(self, t_s: float, image: NDArray[np.uint8], mm_per_pixel: tuple[float, float]) -> None:
        self._hub.publish_image(t_s, image, mm_per_pixel)
        self._live.publish_frame(image)

    def __getattr__(self, name: str) -> Any:  # everything else is the hub's own
        return getattr(self._hub, name)


def sim_plan(request: ScanRequest) -> ScenePlan | None:
    """The path a simulated scan follows (as ``sonorepro.services.scan_runtime`` plans it), or None off the sim."""
    if request.robot != "sim":
        return None
    from sonorepro.hardware.simulator import patient_preset
    from sonorepro.learning.model import ForceModel

    patient = patient_preset(request.options.sim_patient)
    length = min(float(ForceModel.load(request.model_path).path_length_m), float(patient.scan_length_m))
    start = np.asarray(patient.scan_start, dtype=float)
    return ScenePlan.straight(start, start + np.array([length, 0.0, 0.0]), float(patient.surface_z))


def with_live_view(executor: ScanExecutor, live: LiveView) -> ScanExecutor:
    """``executor`` with its telemetry also shown in ``live``."""

    def run(request: ScanRequest) -> ScanOutcome:
        plan = sim_plan(request)
        if plan is not None:
            live.set_plan(plan)
        tee = cast(TelemetryHub, _LiveTee(request.hub, live))
        # The last state stays on screen after the scan (where the robot stopped); the next plan replaces it.
        return executor(dataclasses.replace(request, hub=tee))

    return run
