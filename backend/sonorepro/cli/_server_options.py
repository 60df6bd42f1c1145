"""Options every server-side command takes (``--data-dir``, ``--database-url``), turned into settings."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sonorepro.settings import Settings


def add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", help="data folder (default: $SONOREPRO_DATA_DIR or ./data)")
    parser.add_argument(
        "--database-url",
        help="SQLAlchemy or plain postgresql://user@host:port/db URL (default: $SONOREPRO_DATABASE_URL or SQLite "
        "in the data folder)",
    )


def settings_from(args: argparse.Namespace, **extra: Any) -> Settings:
    """Settings from the environment with the command's flags on top; exits with the message on a bad value."""
    from pydantic import ValidationError

    from sonorepro.settings import SettingsError, load_settings

    try:
        return load_settings(data_dir=args.data_dir, database_url=args.database_url, **extra)
    except (ValidationError, SettingsError) as error:
        raise SystemExit(f"sonorepro: invalid settings: {error}") from error
