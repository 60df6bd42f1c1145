"""Entry point of the ``sonorepro`` command.

Subcommands live one per module in ``sonorepro.cli``; each defines ``register(subparsers)`` which adds its parser
and sets ``handler`` (a callable taking the parsed namespace and returning an exit code). Registration must stay
cheap: heavy imports (numba, the server) happen inside the handler.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

import sonorepro.cli as cli_package


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand found in ``sonorepro.cli``."""
    parser = argparse.ArgumentParser(prog="sonorepro", description="Robotic follow-up ultrasound.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_info in sorted(pkgutil.iter_modules(cli_package.__path__), key=lambda m: m.name):
        if module_info.name == "main" or module_info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{cli_package.__name__}.{module_info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; returns the process exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
