"""The live 3D view wired into the server itself: ``create_app`` starts it, proxies it to clinical users on the
server's origin under its own CSP, refuses everyone else, and shows live takes as well as scans."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser
from starlette.websockets import WebSocketDisconnect

from sonorepro.api.security import CONTENT_SECURITY_POLICY, LIVE_CONTENT_SECURITY_POLICY
from sonorepro.live import LiveView

from ..conftest import BACKENDS, PASSWORD, Server, database, make_settings, start_server

SUBPROTOCOL = f"viser-v{viser.__version__}"
ORIGIN = {"origin": "http://testserver"}


@pytest.fixture(scope="module", params=BACKENDS)
def live_server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("live")
    no_ui = folder / "no-ui"
    no_ui.mkdir()
    with database(str(request.param), folder) as url:
        yield from start_server(make_settings(folder / "data", url, live_view=True, frontend_dist=no_ui))


def login(server: Server, role: str) -> None:
    server.client.cookies.clear()
    response = server.client.post("/api/v1/auth/login", json={"username": f"{role}-user", "password": PASSWORD})
    assert response.status_code == 200, response.text


def test_the_app_starts_its_own_view_on_loopback(live_server: Server) -> None:
    view = live_server.client.app.state.live_view  # type: ignore[attr-defined]
    assert isinstance(view, LiveView)
    assert view.url.startswith("http://127.0.0.1:")
    assert live_server.context.settings.telemetry_image_hz >= 15.0


def test_a_signed_in_user_gets_viser_through_the_server(live_server: Server) -> None:
    login(live_server, "sonographer")
    page = live_server.client.get("/api/v1/live/")
    assert page.status_code == 200
    assert "Viser client" in page.text
    # Only this path gets viser's looser policy, and may be framed by our own UI; the API keeps the strict one.
    assert page.headers["content-security-policy"] == LIVE_CONTENT_SECURITY_POLICY
    assert page.headers["x-frame-options"] == "SAMEORIGIN"
    other = live_server.client.get("/api/v1/auth/me")
    assert other.headers["content-security-policy"] == CONTENT_SECURITY_POLICY
    assert other.headers["x-frame-options"] == "DENY"
    with live_server.client.websocket_connect("/api/v1/live", subprotocols=[SUBPROTOCOL], headers=ORIGIN) as socket:
        assert socket.accepted_subprotocol == SUBPROTOCOL
        assert len(socket.receive_bytes()) > 0  # viser's scene for a new client, relayed from 127.0.0.1
    assert live_server.client.get("/api/v1/live/", headers=live_server.auth("clinician")).status_code == 200


def test_anonymous_users_and_admins_are_refused(live_server: Server) -> None:
    live_server.client.cookies.clear()
    assert live_server.client.get("/api/v1/live/").status_code == 401
    assert live_server.client.get("/api/v1/live/", headers=live_server.auth("admin")).status_code == 403
    for headers in (ORIGIN, {**ORIGIN, **live_server.auth("admin")}):
        with (
            pytest.raises(WebSocketDisconnect) as closed,
            live_server.client.websocket_connect("/api/v1/live", subprotocols=[SUBPROTOCOL], headers=headers) as ws,
        ):
            ws.receive_bytes()
        assert closed.value.code == 1008


def test_without_the_view_the_proxy_says_so(tmp_path_factory: pytest.TempPathFactory) -> None:
    folder = tmp_path_factory.mktemp("nolive")
    for server in start_server(make_settings(folder / "data", f"sqlite:///{folder / 'db.sqlite'}")):
        response = server.client.get("/api/v1/live/", headers=server.auth("clinician"))
        assert response.status_code == 503
        assert "not running" in response.json()["detail"]


def test_a_live_take_is_shown_in_the_3d_view_without_the_arm(live_server: Server) -> None:
    from sonorepro.hardware.simulator import patient_preset
    from sonorepro.live.scene import ARROW_M_PER_N, TISSUE_DEPTH_M

    view = live_server.client.app.state.live_view  # type: ignore[attr-defined]
    scene = view._scene
    patient = patient_preset("phantom-b")  # the standard scenario's patient
    before = view.stats
    started = live_server.client.post(
        f"/api/v1/patients/{live_server.new_patient('sonographer')}/recordings",
        json={"robot": "sim", "scenario": "standard", "seed": 2},
        headers=live_server.auth("sonographer"),
    ).json()
    try:
        # Until the simulated sonographer presses on the skin (the take runs in simulated time, unpaced).
        deadline = time.monotonic() + 60

        def drawn() -> tuple[np.ndarray, np.ndarray, bool, np.ndarray, str]:
            probe, arrow = np.array(scene.probe.position), np.array(scene.arrow.points)[0]
            return probe, arrow, scene.robot_root.visible, np.array(scene.tissue.position), scene.status.content

        while True:
            first, (probe, arrow, robot_shown, tissue, status) = drawn(), drawn()
            # The render thread may redraw between two reads: a drawing is taken when two reads in a row agree.
            consistent = np.array_equal(first[0], probe) and np.array_equal(first[1], arrow)
            pressing = np.linalg.norm(arrow[1] - arrow[0]) > 2.0 * ARROW_M_PER_N  # not force noise in the air
            if consistent and pressing and "hand-held probe" in status:
                break
            assert time.monotonic() < deadline, "the 3D view showed no hand-held probe pressing within 60 s"
            time.sleep(0.02)
        assert not robot_shown  # nobody holds the probe with the arm during a take
        # The tissue block's top is the patient's surface, under the sweep; the probe is on it, near the scan line.
        assert tissue[2] + TISSUE_DEPTH_M / 2 == pytest.approx(patient.surface_z)
        assert abs(probe[1] - patient.scan_start[1]) < 0.01
        assert abs(probe[2] - patient.surface_z) < 0.02
        # The arrow starts at the probe tip and points into the patient, its length the force.
        np.testing.assert_allclose(arrow[0], probe, atol=1e-9)
        assert arrow[1][2] < arrow[0][2]
        assert np.linalg.norm(arrow[1] - arrow[0]) < 40.0 * ARROW_M_PER_N
        deadline = time.monotonic() + 60
        while view.stats.frames_shown == before.frames_shown:
            assert time.monotonic() < deadline, "no ultrasound frame of the take reached the 3D view within 60 s"
            time.sleep(0.02)
    finally:
        live_server.client.post(f"/api/v1/recordings/{started['id']}/stop", headers=live_server.auth("sonographer"))
