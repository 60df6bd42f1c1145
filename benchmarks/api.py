"""Server benchmark: read latency at 50 concurrent clients, upload rate of a 20 s demonstration, abort latency.

Runs ``sonorepro serve`` on 127.0.0.1 in its own process (SQLite in a temporary folder) and prints one line per
figure; the abort latency is measured in-process on the simulator. Every loop is bounded; the script stops by
itself. Goal (issue 5): p95 under 25 ms for the main reads.

    .venv/bin/python benchmarks/api.py [--clients 50] [--requests 20]
"""

from __future__ import annotations

import argparse
import io
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

PASSWORD = "correct horse battery staple"
# argon2id at low cost: logins are not what is measured here.
FAST_HASH = {"password_time_cost": 1, "password_memory_kib": 1024, "password_parallelism": 1}


def colect_csv(seed: int, duration_s: float) -> bytes:
    """A CoLeCT CSV at 1 kHz with a tracked pose on 1 row in 10 and a compression in the middle."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 0.001)
    contact = np.clip((t - 0.5) / 0.3, 0, 1) * np.clip((duration_s - 0.5 - t) / 0.3, 0, 1)
    force_z = -contact * (6.0 + 14.0 * np.exp(-(((t - duration_s / 2) / 0.6) ** 2))) + 0.1 * rng.standard_normal(t.size)
    rows = np.zeros((t.size, 14))
    rows[:, 0] = t
    tracked = np.arange(t.size) % 10 == 0
    rows[tracked, 1] = 0.12 * np.clip((t[tracked] - 0.5) / (duration_s - 1), 0, 1)
    rows[tracked, 3] = 0.1
    rows[tracked, 7] = 1.0
    rows[:, 10] = force_z
    out = io.StringIO()
    out.write(
        "timestamp,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w,force_x,force_y,force_z,torque_x,torque_y,torque_z\n"
    )
    np.savetxt(out, rows, delimiter=",", fmt="%.6f")
    return out.getvalue().encode()


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def start_server(folder: Path) -> tuple[subprocess.Popen[bytes], str]:
    """Seed a user, then run ``sonorepro serve`` in its own process (a client in the same process would share
    the server's GIL and measure itself)."""
    from sonorepro.services import users
    from sonorepro.services.context import build_context
    from sonorepro.settings import Settings

    settings = Settings(data_dir=folder, **FAST_HASH)  # type: ignore[arg-type]
    context = build_context(settings, run_embedded_worker=False)
    with context.sessions() as db:
        users.create_user(db, None, "bench", PASSWORD, "clinician")
    context.stop()
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    env = {**os.environ, **{f"SONOREPRO_{k.upper()}": str(v) for k, v in FAST_HASH.items()}}
    process = subprocess.Popen(
        [sys.executable, "-m", "sonorepro.cli.main", "serve", "--port", str(port), "--data-dir", str(folder)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}/api/v1"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(f"{base}/health").status_code == 200:
                return process, base
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline or process.poll() is not None:
            process.kill()
            raise SystemExit("server did not start")
        time.sleep(0.2)


def read_latency(base: str, token: str, paths: list[str], clients: int, per_client: int) -> None:
    headers = {"Authorization": f"Bearer {token}"}
    for path in paths:
        latencies: list[float] = []
        lock = threading.Lock()

        def client_run(_: int, path: str = path, latencies: list[float] = latencies, lock=lock) -> None:
            with httpx.Client(base_url=base, headers=headers, timeout=30) as client:
                for _ in range(per_client):
                    start = time.perf_counter()
                    response = client.get(path)
                    elapsed = time.perf_counter() - start
                    response.raise_for_status()
                    with lock:
                        latencies.append(elapsed)

        with ThreadPoolExecutor(clients) as pool:
            list(pool.map(client_run, range(clients)))
        label = path.split("?")[0]
        print(
            f"GET {label:<44} {clients} clients x {per_client}: p50 {percentile(latencies, 50) * 1e3:6.1f} ms  "
            f"p95 {percentile(latencies, 95) * 1e3:6.1f} ms"
        )


def upload_rate(client: httpx.Client, patient: str, count: int) -> list[str]:
    files = [colect_csv(seed, 20.0) for seed in range(count)]
    ids = []
    start = time.perf_counter()
    for seed, data in enumerate(files):
        response = client.post(
            f"/patients/{patient}/demonstrations", files={"file": (f"t{seed}.csv", data, "text/csv")}
        )
        response.raise_for_status()
        ids.append(response.json()["id"])
    elapsed = time.perf_counter() - start
    print(
        f"upload of a 20 s CoLeCT demonstration ({len(files[0]) / 1e6:.1f} MB, parsed): "
        f"{count / elapsed:.2f} uploads/s ({elapsed / count * 1e3:.0f} ms each, n={count})"
    )
    return ids


def abort_latency(folder: Path, trials: int) -> None:
    """Time from ScanManager.abort (what the API calls) to the control loop seeing the abort, on the simulator."""
    import dataclasses

    from sonorepro.services import demonstrations, models, patients, users
    from sonorepro.services.context import build_context
    from sonorepro.services.scan_runtime import execute_scan
    from sonorepro.services.scans import ScanOutcome, ScanRequest
    from sonorepro.settings import Settings
    from sonorepro.store.models import ModelStatus, TrainedModel

    class TimedEvent(threading.Event):
        seen_at: float | None = None

        def is_set(self) -> bool:
            value = super().is_set()
            if value and self.seen_at is None:
                self.seen_at = time.perf_counter()
            return value

    class PhaseHub:
        """The scan's telemetry hub, noting the control loop's phase ("approach" covers the move to the start)."""

        def __init__(self, hub: object) -> None:
            self._hub = hub
            self.phase: str | None = None

        def publish_state(self, sample: object) -> None:
            self.phase = str(getattr(sample, "phase", None))
            self._hub.publish_state(sample)  # type: ignore[attr-defined]

        def __getattr__(self, name: str) -> object:
            return getattr(self._hub, name)

    seen: list[TimedEvent] = []
    hubs: list[PhaseHub] = []
    running = threading.Event()

    def executor(request: ScanRequest) -> ScanOutcome:
        timed = TimedEvent()
        seen.append(timed)
        hubs.append(PhaseHub(request.hub))

        def relay() -> None:  # the manager's event to the one the loop polls (one thread wake-up: an upper bound)
            request.abort.wait()
            timed.set()

        threading.Thread(target=relay, daemon=True).start()
        running.set()
        return execute_scan(dataclasses.replace(request, abort=timed, hub=hubs[-1]))  # type: ignore[arg-type]

    settings = Settings(
        data_dir=folder / "abort", password_time_cost=1, password_memory_kib=1024, password_parallelism=1
    )
    context = build_context(settings, scan_executor=executor)
    context.start()
    try:
        with context.sessions() as db:
            user = users.create_user(db, None, "doc", PASSWORD, "clinician")
            patient = patients.create_patient(db, user, "BENCH-ABORT")
            for seed in range(3):
                upload = demonstrations.Upload(f"t{seed}.csv", "text/csv", io.BytesIO(colect_csv(seed, 8.0)))
                demo = demonstrations.upload_demonstration(
                    db, context.blobs, user, patient.id, upload, max_bytes=10**9, scratch_dir=folder / "up"
                )
                demonstrations.approve(db, user, demo.id, PASSWORD)
            model = models.request_training(db, context.queue, user, patient.id)
        deadline = time.monotonic() + 300
        while True:
            with context.sessions() as db:
                status = db.get(TrainedModel, model.id).status  # type: ignore[union-attr]
            if status in (ModelStatus.READY.value, ModelStatus.FAILED.value) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        if status != ModelStatus.READY.value:
            raise SystemExit(f"training for the abort benchmark ended {status}")
        # The loop streams every motion through its ticks (no blocking moveL): an abort is seen within a tick
        # whether it comes during the approach (which includes the move to the start point) or while scanning.
        for phase in ("approach", "scan"):
            latencies = []
            for _ in range(trials):
                running.clear()
                with context.sessions() as db:
                    scan = context.scans.start(db, user, patient.id, model.id, "sim")
                running.wait(30)
                wait_until = time.monotonic() + 120
                while hubs[-1].phase != phase and time.monotonic() < wait_until:
                    time.sleep(0.002)
                with context.sessions() as db:
                    start = time.perf_counter()
                    context.scans.abort(db, user, scan.id)
                context.scans.wait(scan.id, 60)
                if seen[-1].seen_at is not None:
                    latencies.append(seen[-1].seen_at - start)
            print(
                f"abort in the {phase} phase -> loop sees it (simulator, n={len(latencies)}): "
                f"median {statistics.median(latencies) * 1e3:.2f} ms, max {max(latencies) * 1e3:.2f} ms "
                "(goal < 100 ms)"
            )
    finally:
        context.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--requests", type=int, default=20, help="requests per client and endpoint")
    parser.add_argument("--uploads", type=int, default=5)
    parser.add_argument("--aborts", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        server, base = start_server(folder / "server")
        try:
            with httpx.Client(base_url=base, timeout=60) as client:
                token = client.post("/auth/token", data={"username": "bench", "password": PASSWORD}).json()
                client.headers["Authorization"] = f"Bearer {token['access_token']}"
                for i in range(30):
                    client.post("/patients", json={"code": f"BENCH-{i:03d}", "bmi": 25.0}).raise_for_status()
                patient = client.get("/patients?limit=1").json()["data"][0]["id"]
                demo_ids = upload_rate(client, patient, args.uploads)
                paths = [
                    "/patients?limit=50",
                    f"/patients/{patient}",
                    f"/patients/{patient}/demonstrations",
                    f"/demonstrations/{demo_ids[0]}",
                    "/health",
                ]
                read_latency(base, token["access_token"], paths[1:2], 1, 200)  # service time, no queueing
                read_latency(base, token["access_token"], paths, args.clients, args.requests)
        finally:
            server.terminate()
            server.wait(30)
        if args.aborts > 0:
            abort_latency(folder, args.aborts)


if __name__ == "__main__":
    main()
