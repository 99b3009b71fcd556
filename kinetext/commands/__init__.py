"""The `kinetext` subcommands (kinetext.cli dispatches to them by name): thin argument parsing over the layers
below. Each module exposes `add_arguments(parser)` and `run(args) -> int`; no command imports another (what two
share lives in kinetext.console), and no module below imports a command."""
