"""``sonorepro demo``: the server on SQLite with the simulated robot, a demo account per role and a demo patient."""

from __future__ import annotations

import argparse
import os
import secrets

DEMO_ROLES = ("sonographer", "clinician", "admin")
DEMO_PATIENT = "DEMO-0001"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="start a demo server (SQLite, simulated hardware, demo accounts)")
    parser.add_argument("--data-dir", default="data/demo", help="demo data folder (default data/demo)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.set_defaults(handler=run)


def seed(settings: object) -> dict[str, str]:
    """Create (or reset) one demo account per role and the demo patient; returns username -> password.

    Passwords are generated at every start and printed, so no credential lives in the repository.
    """
    from sqlalchemy import select

    from sonorepro.services import patients, users
    from sonorepro.services.auth import configure_password_hashing
    from sonorepro.settings import Settings
    from sonorepro.store.engine import make_engine, make_session_factory
    from sonorepro.store.migrate import upgrade
    from sonorepro.store.models import Patient, User

    assert isinstance(settings, Settings)
    configure_password_hashing(
        time_cost=settings.password_time_cost,
        memory_kib=settings.password_memory_kib,
        parallelism=settings.password_parallelism,
    )
    engine = make_engine(settings.resolved_database_url)
    upgrade(engine)
    credentials: dict[str, str] = {}
    with make_session_factory(engine)() as db:
        for role in DEMO_ROLES:
            username = f"demo-{role}"
            password = secrets.token_urlsafe(12)
            existing = db.scalar(select(User).where(User.username == username))
            if existing is None:
                users.create_user(db, None, username, password, role)
            else:
                users.update_user(db, existing, existing.id, password=password)
            credentials[username] = password
        clinician = db.scalar(select(User).where(User.username == "demo-clinician"))
        assert clinician is not None
        if db.scalar(select(Patient.id).where(Patient.code == DEMO_PATIENT)) is None:
            patients.create_patient(db, clinician, DEMO_PATIENT, bmi=24.0, limb="phantom")
    engine.dispose()
    return credentials


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from sonorepro.api.app import create_app
    from sonorepro.settings import load_settings

    # The demo's robot moves in real time, as the real one does (SONOREPRO_SIM_REALTIME=false: as fast as it can).
    realtime = None if "SONOREPRO_SIM_REALTIME" in os.environ else True
    settings = load_settings(
        data_dir=args.data_dir,
        database_url="",
        hardware="sim",
        queue="embedded",
        environment="development",
        sim_realtime=realtime,
    )
    settings.ensure_data_dir()
    credentials = seed(settings)
    url = f"http://{args.host}:{args.port}/"
    print(f"sonorepro demo at {url}  (API: {url}api/v1, data in {settings.data_dir})")
    print("demo accounts (passwords are new at every start):")
    for username, password in credentials.items():
        print(f"  {username:<18} {password}")
    print(f"demo patient: {DEMO_PATIENT}")
    uvicorn.run(create_app(settings), host=args.host, port=args.port, workers=1, log_level="warning")
    return 0
