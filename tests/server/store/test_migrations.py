"""The migrations on an empty database create exactly what the models declare (SQLite and PostgreSQL), and each
revision upgrades and downgrades a database that holds the previous one."""

from __future__ import annotations

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text

from sonorepro.store.engine import make_engine
from sonorepro.store.migrate import alembic_config, migrations_dir, upgrade
from sonorepro.store.models import Base


def test_upgrade_of_an_empty_database_matches_the_models(database_url: str) -> None:
    engine = make_engine(database_url)
    try:
        assert inspect(engine).get_table_names() == []
        upgrade(engine)
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            diff = compare_metadata(context, Base.metadata)
            version = connection.execute(text("SELECT version_num FROM alembic_version")).scalar_one()
        assert diff == []
        assert version == ScriptDirectory(str(migrations_dir())).get_current_head() == "0002"
        assert set(inspect(engine).get_table_names()) == set(Base.metadata.tables) | {"alembic_version"}
    finally:
        engine.dispose()


def test_upgrade_twice_is_a_no_op(database_url: str) -> None:
    engine = make_engine(database_url)
    try:
        upgrade(engine)
        upgrade(engine)  # the server runs it at every start
        with engine.connect() as connection:
            assert connection.execute(text("SELECT count(*) FROM alembic_version")).scalar_one() == 1
    finally:
        engine.dispose()


def test_recording_sessions_revision_upgrades_and_downgrades(database_url: str) -> None:
    engine = make_engine(database_url)
    try:
        upgrade(engine, "0001")
        assert "recording_sessions" not in inspect(engine).get_table_names()
        upgrade(engine)
        assert "recording_sessions" in inspect(engine).get_table_names()
        command.downgrade(alembic_config(engine), "0001")
        assert "recording_sessions" not in inspect(engine).get_table_names()
        assert "scans" in inspect(engine).get_table_names()
    finally:
        engine.dispose()
