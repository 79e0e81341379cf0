"""One module per ``habitbench`` subcommand; each defines ``register(subparsers)``."""
