from __future__ import annotations

import uuid

from ..conftest import PASSWORD, Server


def test_admins_manage_users(server: Server) -> None:
    name = f"nurse-{uuid.uuid4().hex[:6]}"
    created = server.client.post(
        "/api/v1/users",
        json={"username": name, "password": PASSWORD, "role": "sonographer"},
        headers=server.auth("admin"),
    )
    assert created.status_code == 201, created.text
    user = created.json()
    assert "password" not in created.text
    assert "hash" not in created.text
    token = server.client.post("/api/v1/auth/token", data={"username": name, "password": PASSWORD}).json()
    headers = {"Authorization": f"Bearer {token['access_token']}"}
    assert server.client.get("/api/v1/auth/me", headers=headers).json()["role"] == "sonographer"

    promoted = server.client.patch(
        f"/api/v1/users/{user['id']}", json={"role": "clinician"}, headers=server.auth("admin")
    )
    assert promoted.json()["role"] == "clinician"
    assert server.client.get("/api/v1/auth/me", headers=headers).json()["role"] == "clinician"  # effective at once

    server.client.patch(f"/api/v1/users/{user['id']}", json={"active": False}, headers=server.auth("admin"))
    assert server.client.get("/api/v1/auth/me", headers=headers).status_code == 401
    login = server.client.post("/api/v1/auth/token", data={"username": name, "password": PASSWORD})
    assert login.status_code == 401


def test_admins_cannot_lock_themselves_out(server: Server) -> None:
    me = server.user_ids["admin"]
    for body in ({"role": "sonographer"}, {"active": False}):
        response = server.client.patch(f"/api/v1/users/{me}", json=body, headers=server.auth("admin"))
        assert response.status_code == 409


def test_weak_passwords_and_bad_names_are_refused(server: Server) -> None:
    weak = server.client.post(
        "/api/v1/users",
        json={"username": "weakling", "password": "short", "role": "admin"},
        headers=server.auth("admin"),
    )
    assert weak.status_code == 422
    assert weak.json()["errors"][0]["field"] == "body.password"
    bad = server.client.post(
        "/api/v1/users",
        json={"username": "Bad Name!", "password": PASSWORD, "role": "admin"},
        headers=server.auth("admin"),
    )
    assert bad.status_code == 422
    assert bad.json()["errors"][0]["field"] == "username"
