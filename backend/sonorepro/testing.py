"""Settings and browser launch shared by the test suite and the benchmarks (never used by the product itself).

``FAST_HASH`` lowers argon2id to its cheapest cost so tests and benchmarks hash quickly on a shared machine (they
measure the same code, not the hashing). ``launch_chromium`` starts Debian's chromium headless with the flags this
workplace requires; no browser is ever downloaded. ``scan_until_aborted``, ``scan_that_dies`` and
``scan_that_dies_recording`` stand in for the control loop in a scan process (``sonorepro.services.scan_process``):
a scan process imports its target by name, so it must live in an installed module, not in a test file.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sonorepro.services.scans import ScanOutcome, ScanRequest

#: argon2id at its lowest cost, as keyword arguments of ``sonorepro.settings.Settings``.
FAST_HASH: dict[str, int] = {"password_time_cost": 1, "password_memory_kib": 1024, "password_parallelism": 1}
#: Debian's chromium (installed by ``make chromium``).
CHROMIUM_EXECUTABLE = "/usr/bin/chromium"
CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def launch_chromium(playwright: Any) -> Any:
    """A headless chromium ``Browser`` from a started sync ``playwright`` (``sync_playwright().start()``)."""
    return playwright.chromium.launch(executable_path=CHROMIUM_EXECUTABLE, args=list(CHROMIUM_ARGS))


def scan_until_aborted(request: ScanRequest) -> ScanOutcome:
    """Publishes a state every 10 ms until aborted; reports its process id, whether it held the scan lock, and how
    its thread is scheduled."""
    import time

    from sonorepro.services.scan_process import wait_until_released
    from sonorepro.services.scans import ScanOutcome

    lock_held = not wait_until_released(request.recording_path.parent, timeout_s=0.0)
    while not request.abort.wait(0.01):
        request.hub.publish_state({"t_s": time.monotonic(), "progress": 0.5})
    scheduling = {
        "policy": os.sched_getscheduler(0),
        "priority": os.sched_getparam(0).sched_priority,
        "niceness": os.getpriority(os.PRIO_PROCESS, 0),
    }
    return ScanOutcome(status="aborted", safety_events=[{"pid": os.getpid(), "lock_held": lock_held, **scheduling}])


def scan_that_dies(request: ScanRequest) -> ScanOutcome:
    """Ends its process at once with exit code 3, as a crash would."""
    os._exit(3)


#: Contact-force samples :func:`scan_that_dies_recording` writes before it dies.
SAMPLES_BEFORE_DEATH = 250


def scan_that_dies_recording(request: ScanRequest) -> ScanOutcome:
    """Records :data:`SAMPLES_BEFORE_DEATH` force samples (2 ms apart) to the scan's recording, waits until they are
    on disk, then ends its process with exit code 3 with the recording still open, as a crash mid-scan would."""
    from sonorepro.recording import RecordingWriter

    writer = RecordingWriter(request.recording_path, {"kind": "scan", "patient": request.patient_code})
    for k in range(SAMPLES_BEFORE_DEATH):
        writer.write_wrench(1_000_000_000 + k * 2_000_000, [0.0, 0.0, -5.0], [0.0, 0.0, 0.0], "sensor")
    writer.flush()
    os._exit(3)
