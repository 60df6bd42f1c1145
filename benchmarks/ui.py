"""UI benchmark: the live view as a browser receives it, and the time from pressing STOP to the robot's stop.

Starts the real server (SQLite in a temporary folder, simulated robot paced to the wall clock, telemetry images at
25 Hz) with the live view beside it on 127.0.0.1, prepares a patient with three simulated demonstrations and a
trained model through the API, then drives headless Chromium through follow-up scans and prints:

- ultrasound frames per second shown in the scan page (decoded <img> updates) and force-plot redraws per second;
- the viser live view's ultrasound frames and scene updates sent per second (server side: viser has no hook in the
  browser), with how many were dropped rather than queued;
- STOP press (browser clock) to the abort event the control loop polls every 2 ms tick (server clock, same
  machine), and to the browser showing "Robot stopped";
- on the model review, a new force cap typed to the resulting profile drawn (request, shaping on the server,
  uPlot redraw; the input is debounced by 250 ms, which is included).

Goals (issue 6): at least 15 fps ultrasound in the browser; the stop reaching the controller well under 100 ms.

    .venv/bin/python benchmarks/ui.py [--window 8] [--stops 3]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

PASSWORD = "correct horse battery staple"
FAST_HASH = {"password_time_cost": 1, "password_memory_kib": 1024, "password_parallelism": 1}
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class AbortClock:
    """Wraps the scan executor: notes the wall time at which each scan's abort event is set."""

    def __init__(self, executor: Any) -> None:
        self.executor = executor
        self.aborted_at: list[float] = []

    def __call__(self, request: Any) -> Any:
        def watch() -> None:
            if request.abort.wait(timeout=600):
                self.aborted_at.append(time.time())

        threading.Thread(target=watch, daemon=True).start()
        return self.executor(request)


def start_server(folder: Path) -> tuple[str, Any, AbortClock, Any]:
    import uvicorn

    from sonorepro.live import LiveView
    from sonorepro.live.server import create_app_with_live_view
    from sonorepro.services import users
    from sonorepro.services.scan_runtime import execute_scan
    from sonorepro.settings import Settings

    settings = Settings(
        data_dir=folder / "data", database_url="", sim_realtime=True, telemetry_image_hz=25.0, **FAST_HASH
    )  # type: ignore[arg-type]
    live = LiveView(port=0)
    live.start()
    clock = AbortClock(execute_scan)
    app = create_app_with_live_view(settings, live, executor=clock)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    with app.state.context.sessions() as db:
        users.create_user(db, None, "bench-clinician", PASSWORD, "clinician")
    return f"http://127.0.0.1:{port}", live, clock, server


def prepare_model(base: str, demos: list[Path]) -> tuple[str, str]:
    """Patient, three approved demonstrations and a trained model, through the REST API."""
    with httpx.Client(base_url=base + "/api/v1", timeout=120) as api:
        token = api.post("/auth/token", data={"username": "bench-clinician", "password": PASSWORD}).json()
        api.headers["Authorization"] = f"Bearer {token['access_token']}"
        patient = api.post("/patients", json={"code": "BENCH-UI"}).json()["id"]
        for path in demos:
            with path.open("rb") as f:
                demo = api.post(f"/patients/{patient}/demonstrations", files={"file": (path.name, f)}).json()
            api.post(f"/demonstrations/{demo['id']}/approve", json={"password": PASSWORD}).raise_for_status()
        model = api.post(f"/patients/{patient}/models", json={}).json()
        deadline = time.monotonic() + 600
        while model["status"] not in ("ready", "failed"):
            if time.monotonic() > deadline:
                raise SystemExit("training did not finish in 10 minutes")
            time.sleep(1.0)
            model = api.get(f"/models/{model['id']}").json()
        if model["status"] != "ready":
            raise SystemExit(f"training failed: {model['error']}")
        return patient, model["id"]


def wait_js(page: Any, expression: str, timeout_s: float = 60.0) -> None:
    """Poll a JavaScript expression (``wait_for_function`` uses eval, which the server's CSP forbids)."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(f"() => Boolean({expression})"):
        if time.monotonic() > deadline:
            raise SystemExit(f"still false after {timeout_s} s: {expression}")
        page.wait_for_timeout(50)


def start_scan(page: Any, model_id: str) -> None:
    page.goto(f"/#/models/{model_id}/scan")
    page.check("#confirm")
    page.click("#start-scan")
    wait_js(page, "window.sonoreproLive && window.sonoreproLive.stats.states > 5")


def profile_redraws(page: Any, model_id: str, caps: list[float]) -> list[float]:
    """Milliseconds from typing each cap to the page showing the profile with that cap (browser clock)."""
    page.goto(f"/#/models/{model_id}")
    page.wait_for_selector("#options-applied")
    took = []
    for cap in caps:
        t0 = page.evaluate("() => performance.now()")
        page.fill("#cap-n", f"{cap:g}")
        page.wait_for_selector(f"#options-applied >> text=force capped at {cap:g} N")
        took.append(page.evaluate("() => performance.now()") - t0)
    return took


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=8.0, help="seconds of live view measured")
    parser.add_argument("--stops", type=int, default=3, help="scans stopped to time the stop")
    args = parser.parse_args()

    from playwright.sync_api import sync_playwright

    from sonorepro.hardware.simulator.patients import patient_preset
    from sonorepro.hardware.simulator.sonographer import record_demonstrations

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        demos = record_demonstrations("standard", patient_preset("phantom-b"), 3, folder / "demos", seed=0)
        base, live, clock, server = start_server(folder)
        try:
            _, model_id = prepare_model(base, demos)
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 800}, base_url=base)
                page.set_default_timeout(60_000)
                page.goto("/#/login")
                page.fill("#username", "bench-clinician")
                page.fill("#password", PASSWORD)
                page.click("button[type=submit]")
                page.wait_for_selector("header.topbar")

                redraws = profile_redraws(page, model_id, [12, 10, 8, 6, 9, 7])
                print(
                    f"model review: cap typed -> profile redrawn median {statistics.median(redraws):.0f} ms, "
                    f"max {max(redraws):.0f} ms over {len(redraws)} changes (includes the 250 ms debounce)"
                )

                start_scan(page, model_id)
                counters = (
                    "() => ({i: sonoreproLive.stats.images, s: sonoreproLive.stats.states, "
                    "r: sonoreproLive.plot.redraws, t: performance.now(), "
                    "running: !document.querySelector('.state-stopped')})"
                )
                # Sample every 0.5 s while the scan runs, for at most --window s: rates over live time only.
                first, before, t0 = page.evaluate(counters), live.stats, time.monotonic()
                last, after = first, before
                while time.monotonic() - t0 < args.window:
                    page.wait_for_timeout(500)
                    now = page.evaluate(counters)
                    if not now["running"]:
                        break
                    last, after = now, live.stats
                seconds = (last["t"] - first["t"]) / 1000
                if seconds < 1.0:
                    raise SystemExit("the scan ended before a second of live view could be measured; run again")
                print(
                    f"scan page: ultrasound {(last['i'] - first['i']) / seconds:.1f} fps shown, "
                    f"force plot {(last['r'] - first['r']) / seconds:.1f} redraws/s, "
                    f"state messages {(last['s'] - first['s']) / seconds:.1f}/s  (over {seconds:.1f} s of scan)"
                )
                print(
                    f"viser live view: ultrasound {(after.frames_shown - before.frames_shown) / seconds:.1f} fps sent "
                    f"({after.frames_dropped - before.frames_dropped} dropped), scene "
                    f"{(after.states_shown - before.states_shown) / seconds:.1f} updates/s sent "
                    f"({after.states_dropped - before.states_dropped} of "
                    f"{after.states_published - before.states_published} control samples not drawn)"
                )
                page.wait_for_selector("#report", timeout=180_000)

                # A wall-clock scan on a loaded machine may end by itself (deadline guard) before STOP is pressed:
                # such a try is skipped, up to three tries per measured stop.
                to_abort, to_screen = [], []
                for _ in range(3 * args.stops):
                    if len(to_abort) == args.stops:
                        break
                    start_scan(page, model_id)
                    page.wait_for_timeout(1500)
                    pressed_ms = page.evaluate(
                        "() => { const b = document.querySelector('#stop'); if (!b || b.disabled) return null; "
                        "const t = Date.now(); b.click(); return t; }"
                    )
                    if pressed_ms is not None:
                        aborts = len(clock.aborted_at)
                        page.wait_for_selector(".robot-state.state-stopped", timeout=60_000)
                        shown_ms = page.evaluate("() => Date.now()")
                        if len(clock.aborted_at) > aborts:
                            to_abort.append(clock.aborted_at[-1] * 1000 - pressed_ms)
                            to_screen.append(shown_ms - pressed_ms)
                    page.wait_for_selector("#report", timeout=120_000)
                if not to_abort:
                    raise SystemExit("no scan ran long enough to be stopped; the machine is too loaded, run again")
                print(
                    f"stop press -> abort event at the controller: median {statistics.median(to_abort):.1f} ms, "
                    f"max {max(to_abort):.1f} ms over {len(to_abort)} stops"
                )
                print(
                    f"stop press -> 'Robot stopped' on screen (after retract): median "
                    f"{statistics.median(to_screen):.0f} ms, max {max(to_screen):.0f} ms"
                )
                browser.close()
        finally:
            server.should_exit = True
            live.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
