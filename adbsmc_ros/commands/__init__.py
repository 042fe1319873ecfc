"""The ``adbsmc`` subcommands' arguments: one module per subcommand, each only ``register(subparsers)``
(argparse); the work is the job module's ``command(args)`` (docs/architecture.md)."""
