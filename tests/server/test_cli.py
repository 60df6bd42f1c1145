"""The server-side commands: ``users create`` (password from stdin) and the shared ``--data-dir`` flags."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from sqlalchemy import select

from sonorepro.cli.main import main
from sonorepro.services.auth import verify_password
from sonorepro.store.engine import make_engine, make_session_factory
from sonorepro.store.models import User

from .conftest import FAST_HASH, PASSWORD


@pytest.fixture(autouse=True)
def _fast_hashing(monkeypatch: pytest.MonkeyPatch) -> None:
    for key, value in FAST_HASH.items():
        monkeypatch.setenv(f"SONOREPRO_{key.upper()}", str(value))


def test_users_create_reads_the_password_from_stdin(
    tmp_path: Path, database_url: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [
        "users",
        "create",
        "--username",
        "first-admin",
        "--role",
        "admin",
        "--data-dir",
        str(tmp_path / "d"),
        "--database-url",
        database_url,
    ]
    monkeypatch.setattr("sys.stdin", io.StringIO(PASSWORD + "\n"))
    assert main(args) == 0
    assert "created admin first-admin" in capsys.readouterr().out
    engine = make_engine(database_url)
    with make_session_factory(engine)() as db:
        user = db.scalar(select(User).where(User.username == "first-admin"))
        assert user is not None
        assert user.role == "admin"
        assert verify_password(user.password_hash, PASSWORD)
    engine.dispose()
    monkeypatch.setattr("sys.stdin", io.StringIO(PASSWORD + "\n"))
    assert main(args) == 2  # already exists
    assert "already exists" in capsys.readouterr().err


def test_users_create_refuses_a_weak_password(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        [
            "users",
            "create",
            "--username",
            "x1",
            "--role",
            "clinician",
            "--password",
            "short",
            "--data-dir",
            str(tmp_path),
        ]
    )
    assert code == 2
    assert "at least 12 characters" in capsys.readouterr().err
