"""One module per ``berth`` subcommand: each has ``register(subparsers)`` and keeps heavy imports inside its handler."""
