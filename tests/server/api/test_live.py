"""The live 3D view wired into the server itself: ``create_app`` starts it, proxies it to clinical users on the
server's origin under its own CSP, and refuses everyone else."""

from __future__ import annotations

from collections.abc import Iterator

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
