"""Alembic migrations, applied programmatically (the server runs :func:`upgrade` at start)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine


def migrations_dir() -> Path:
    """The ``migrations`` folder: the repository's in a source checkout, the packaged copy in a wheel."""
    source_tree = Path(__file__).resolve().parents[3] / "migrations"
    if (source_tree / "env.py").is_file():
        return source_tree
    packaged = Path(str(resources.files("sonorepro") / "_migrations"))
    if (packaged / "env.py").is_file():
        return packaged
    raise FileNotFoundError(f"no Alembic migrations found at {source_tree} or {packaged}")


def alembic_config(engine: Engine) -> Config:
    """An Alembic configuration that runs on ``engine`` (env.py reads it from ``config.attributes``)."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    config.attributes["engine"] = engine
    return config


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Bring the database behind ``engine`` to ``revision``."""
    command.upgrade(alembic_config(engine), revision)
