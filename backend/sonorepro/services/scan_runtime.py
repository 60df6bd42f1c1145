"""How a scan request runs: the control loop (``sonorepro.control.run_scan``) on the simulated or real robot.

Imported only when a scan starts, so the server runs without the control or simulator modules installed.
The simulated robot lives in a :class:`~sonorepro.hardware.simulator.world.SimWorld` of the requested patient
preset, scanning the preset's vein line from its start point over the model's path length (as ``sonorepro
replay`` does). The real UR5e is not driven from here yet: a site selects it once its driver factory is wired
(``UnavailableError`` until then, never a pretend scan).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro.services.errors import UnavailableError
from sonorepro.services.profile import control_config, shape_model
from sonorepro.services.scans import ScanOutcome, ScanRequest
from sonorepro.services.telemetry import TelemetryHub


class _TeeRecorder:
    """Writes everything to the recording and also shows ultrasound frames live (thinned by the hub).

    ``run_scan`` calls ``write_image`` from its image thread, never from the control tick, so encoding the live
    frame here does not delay control.
    """

    def __init__(self, writer: Any, hub: TelemetryHub) -> None:
        self._writer = writer
        self._hub = hub

    def write_image(self, t_ns: int, image: NDArray[np.uint8], mm_per_pixel: tuple[float, float]) -> None:
        self._writer.write_image(t_ns, image, mm_per_pixel)
        self._hub.publish_image(t_ns / 1e9, image, mm_per_pixel)

    def write_robot(
        self,
        t_ns: int,
        tcp_position: ArrayLike,
        tcp_orientation_wxyz: ArrayLike,
        tcp_force: ArrayLike,
        tcp_torque: ArrayLike,
        joint_positions: ArrayLike,
        mode: str,
    ) -> None:
        self._writer.write_robot(t_ns, tcp_position, tcp_orientation_wxyz, tcp_force, tcp_torque, joint_positions, mode)

    def write_control(self, t_ns: int, **values: Any) -> None:
        self._writer.write_control(t_ns, **values)

    def write_event(self, t_ns: int, kind: str, data: Mapping[str, Any]) -> None:
        self._writer.write_event(t_ns, kind, data)


def _thrombus(spec: str | None) -> Any:
    if spec is None:
        return None
    from sonorepro.hardware.simulator import Thrombus

    at_mm, length_mm = (float(part) for part in spec.split(":"))
    return Thrombus(at_mm=at_mm, length_mm=length_mm)


def execute_scan(request: ScanRequest) -> ScanOutcome:
    """Run ``request`` to its end and report how it ended."""
    if request.robot != "sim":
        raise UnavailableError(f"robot {request.robot!r} has no driver wired in this server; use robot 'sim'")
    from sonorepro.control import ScanPlan, parse_controller, run_scan
    from sonorepro.control.reference import demonstrated_speed
    from sonorepro.hardware.simulator import patient_preset
    from sonorepro.hardware.simulator.world import SimWorld
    from sonorepro.learning.model import ForceModel
    from sonorepro.recording import RecordingWriter

    # The clinician's cap and compression scale reshape the model (what the profile endpoint showed); the cap also
    # bounds every target the supervisor passes on, whichever controller runs.
    model = shape_model(ForceModel.load(request.model_path), request.options.shaping)
    profile = parse_controller(request.options.controller, model)
    config = control_config(request.force_limit_n, request.options.cap_n)
    thrombus = _thrombus(request.options.sim_thrombus)
    patient = patient_preset(request.options.sim_patient, thrombus=thrombus)
    start = np.asarray(patient.scan_start, dtype=float)
    length = min(float(profile.path_length_m), float(patient.scan_length_m))
    plan = ScanPlan.straight(start, start + np.array([length, 0.0, 0.0]), speed_m_s=demonstrated_speed(model))
    world = SimWorld(patient, seed=request.options.seed, realtime=request.sim_realtime)
    world.robot.connect()
    world.ultrasound.connect()
    metadata = {
        "kind": "scan",
        "patient": request.patient_code,
        "scenario": "follow-up",
        "source": "sim",
        "controller": request.options.controller,
        "cap_n": "" if request.options.cap_n is None else str(request.options.cap_n),
        "compression_scale": str(request.options.compression_scale),
        "wrench_frame": "base",
        "scan_id": str(request.scan_id),
        "sim_ground_truth": json.dumps(
            {"patient": patient.name, "thrombus": request.options.sim_thrombus, "seed": request.options.seed}
        ),
    }
    try:
        with RecordingWriter(request.recording_path, metadata) as writer:
            result = run_scan(
                world.robot,
                profile,
                plan,
                config,
                writer=_TeeRecorder(writer, request.hub),
                abort=request.abort,
                telemetry=request.hub.publish_state,
                ultrasound=world.ultrasound,
            )
    finally:
        world.ultrasound.disconnect()
        world.robot.disconnect()
    events = [event.as_record() for event in result.safety_events]
    error = None if result.status != "failed" else f"scan stopped: {result.final_state}"
    if result.status == "failed" and events:
        error = "; ".join(str(e.get("message", e.get("kind"))) for e in events if e.get("stops", True)) or error
    return ScanOutcome(status=result.status, safety_events=events, error=error)
