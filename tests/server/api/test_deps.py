"""The request dependencies: the SQL an authenticated read costs, that each request hands its connection back, and
that a revoked credential stops at the very next request (nothing of it is cached)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import Engine, event

from sonorepro.api.app import create_app
from sonorepro.api.deps import PageDep, PageParams, Router
from sonorepro.api.schemas.common import Message
from sonorepro.services import auth, models, patients, users
from sonorepro.services.context import ServerContext
from sonorepro.store.models import TokenKind

from ..conftest import PASSWORD, approved_demonstrations


@pytest.fixture
def app_client(context: ServerContext) -> Iterator[tuple[TestClient, dict[str, str]]]:
    """The app on a context without a job worker (nothing queries behind the requests' back), and a
    clinician's bearer header."""
    with context.sessions() as db:
        user = users.create_user(db, None, "reader", PASSWORD, "clinician")
        token = auth.issue_token(db, context.signing_key, user, kind=TokenKind.API).token
    with TestClient(create_app(context.settings, context=context)) as client:
        yield client, {"Authorization": f"Bearer {token}"}


@contextmanager
def statements(engine: Engine) -> Iterator[list[str]]:
    """The SQL statements run on ``engine`` inside the block, by any thread but this test's own."""
    seen: list[str] = []
    test_thread = threading.get_ident()

    def note(_conn: object, _cursor: object, statement: str, *_args: object) -> None:
        if threading.get_ident() != test_thread:
            seen.append(statement)

    event.listen(engine, "before_cursor_execute", note)
    try:
        yield seen
    finally:
        event.remove(engine, "before_cursor_execute", note)


def test_an_authenticated_read_is_two_statements(
    context: ServerContext, app_client: tuple[TestClient, dict[str, str]]
) -> None:
    client, headers = app_client
    patient = client.post("/api/v1/patients", json={"code": "READ-1"}, headers=headers).json()["id"]
    with statements(context.engine) as seen:
        answer = client.get(f"/api/v1/patients/{patient}", headers=headers)
    assert answer.status_code == 200, answer.text
    assert len(seen) == 2, seen  # the token with its user (one join), then the patient
    assert "JOIN users" in seen[0]


def test_lists_cost_the_same_statements_however_long(
    context: ServerContext, app_client: tuple[TestClient, dict[str, str]]
) -> None:
    client, headers = app_client
    with context.sessions() as db:
        actor, _ = auth.resolve_token(db, context.signing_key, headers["Authorization"][7:], kind=TokenKind.API)
        patient = patients.create_patient(db, actor, "LIST-1")
        approved_demonstrations(db, context, actor, patient.id, 3)
        for _ in range(3):  # queued, not trained: no worker runs here
            models.request_training(db, context.queue, actor, patient.id)
    seen = {}
    for kind in ("demonstrations", "models"):
        with statements(context.engine) as run:
            answer = client.get(f"/api/v1/patients/{patient.id}/{kind}", headers=headers)
        assert answer.status_code == 200, answer.text
        seen[kind] = (len(run), answer.json())
    assert seen["demonstrations"][1]["count"] == 3
    assert seen["demonstrations"][0] == 3  # token, count, page
    assert seen["models"][1]["count"] == 3
    assert seen["models"][0] == 4  # token, count, page, then every listed model's demonstrations at once
    assert all(len(model["demonstration_ids"]) == 3 for model in seen["models"][1]["data"])


def test_lists_of_an_unknown_patient_are_404(app_client: tuple[TestClient, dict[str, str]]) -> None:
    client, headers = app_client
    unknown = "00000000-0000-4000-8000-000000000000"
    for path in ("demonstrations", "models"):
        answer = client.get(f"/api/v1/patients/{unknown}/{path}", headers=headers)
        assert answer.status_code == 404, answer.text
        assert unknown in answer.json()["detail"]


def test_every_request_returns_its_connection(
    context: ServerContext, app_client: tuple[TestClient, dict[str, str]]
) -> None:
    client, headers = app_client
    for path in ("/api/v1/patients", "/api/v1/health", "/api/v1/patients/00000000-0000-4000-8000-000000000000"):
        client.get(path, headers=headers)
        client.get(path)  # refused (401) or public
    client.post("/api/v1/patients", json={"code": "CONN-1"}, headers=headers)
    client.post("/api/v1/patients", json={"code": "CONN-1"}, headers=headers)  # 409 after a query
    assert context.engine.pool.checkedout() == 0  # type: ignore[attr-defined]


def test_a_revoked_token_stops_at_the_next_request(
    context: ServerContext, app_client: tuple[TestClient, dict[str, str]]
) -> None:
    client, headers = app_client
    assert client.get("/api/v1/patients", headers=headers).status_code == 200
    with context.sessions() as db:  # as another process would: straight in the database
        _, record = auth.resolve_token(db, context.signing_key, headers["Authorization"][7:], kind=TokenKind.API)
        auth.revoke_token(db, record.user, record.id)
    refused = client.get("/api/v1/patients", headers=headers)
    assert refused.status_code == 401
    assert "revoked" in refused.json()["detail"]


def test_a_router_runs_plain_endpoints_in_a_worker_thread_with_their_dependencies() -> None:
    router = Router()
    ran_in: list[str] = []

    @router.get("/echo/{item}", response_model=Message)
    def echo(item: int, page: PageDep) -> Message:  # blocking work must never run on the event loop
        ran_in.append(threading.current_thread().name)
        return Message(message=f"{item} {page.offset} {page.limit}")

    app = FastAPI()
    app.include_router(router)
    with TestClient(app) as client:
        loop_thread = client.portal.call(lambda: threading.current_thread().name)  # type: ignore[union-attr]
        assert client.get("/echo/7?offset=3&limit=9").json() == {"message": "7 3 9"}
        assert client.get("/echo/seven").status_code == 422  # parameters are still checked
    assert len(ran_in) == 1
    assert ran_in[0] != loop_thread
    assert echo(1, PageParams(offset=0, limit=1)).message == "1 0 1"  # the function itself stays plain
