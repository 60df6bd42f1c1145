"""Schemathesis generates requests from the OpenAPI document; none may produce a server error."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from ..conftest import Server, database, make_settings, start_server


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder: Path = tmp_path_factory.mktemp("fuzz")
    with database("sqlite", folder) as url:
        yield from start_server(make_settings(folder / "data", url))


def _fuzz(operation, headers: dict[str, str], statuses: list[int], failures: list[str]) -> None:
    @given(case=operation.as_strategy())
    @settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    def run(case) -> None:
        response = case.call(headers=headers)
        statuses.append(response.status_code)
        if response.status_code >= 500:
            failures.append(f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:200]}")

    run()


def test_no_server_error(fuzzed: Server) -> None:
    api = schemathesis.openapi.from_asgi("/api/v1/openapi.json", fuzzed.client.app)
    failures: list[str] = []
    statuses: list[int] = []
    operations = [result.ok() for result in api.get_all_operations()]
    assert len(operations) > 30
    for operation in operations:
        if operation.path.endswith("/auth/logout"):
            continue  # it would revoke the token the other cases use; covered in test_auth.py
        # Users and audit need an admin; everything else is tried as a clinician, the widest clinical role.
        role = "admin" if operation.tags and operation.tags[0] in ("users", "audit") else "clinician"
        _fuzz(operation, fuzzed.auth(role), statuses, failures)
    assert failures == []
    # The generated requests reached the handlers (not only the validation and auth layers).
    assert sum(200 <= status < 300 for status in statuses) > 20, sorted(set(statuses))
