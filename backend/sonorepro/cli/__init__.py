"""The ``sonorepro`` command. Each module in this package that defines ``register(subparsers)`` adds a subcommand."""
