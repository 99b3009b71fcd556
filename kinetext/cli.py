"""The `kinetext` command: thin argument parsing; each subcommand is a module of kinetext/commands/.

A subcommand is a module exposing `add_arguments(parser)` and `run(args) -> int`. Modules are imported only
when their subcommand runs, so `kinetext generate` never pays for the trainer's imports.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "prepare": (
        "kinetext.commands.prepare_cmd",
        "motion files -> dataset store (bandai, kitml, kitml-h3d, cmu; several: bandai,cmu)",
    ),
    "features": ("kinetext.commands.features_cmd", "precompute the word-feature cache for a store"),
    "train": ("kinetext.commands.train_cmd", "train a model (ours, an ablation, or a baseline)"),
    "train-tokenizer": ("kinetext.commands.tokenizer_cmd", "train the motion tokenizer (residual VQ-VAE) on a store"),
    "train-masked": ("kinetext.commands.masked_cmd", "train the text-conditioned masked token generator"),
    "sentence-bank": (
        "kinetext.commands.bank_cmd",
        "the bank of a store's training sentences that generation snaps onto",
    ),
    "evaluate": ("kinetext.commands.evaluate_cmd", "the paper's metrics and tables for checkpoints"),
    "judge": ("kinetext.commands.judge_cmd", "does a motion file do what an action label says?"),
    "generate": ("kinetext.commands.generate_cmd", "sentence(s) -> animation files"),
    "render": ("kinetext.commands.render_cmd", "render a dataset item beside its generation"),
    "demo": ("kinetext.commands.demo_cmd", "start the web demo"),
    "blender-addon": ("kinetext.commands.blender_addon_cmd", "write the Blender add-on's installable zip"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kinetext", description="English sentences to 3D human animations.")
    parser.add_argument("--version", action="version", version=f"kinetext {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        if importlib.util.find_spec(module) is None:
            continue
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def _version() -> str:
    from kinetext import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] not in COMMANDS:
        parser.parse_args(argv)  # prints help / version / the error for an unknown command
        parser.print_help()
        return 2
    name = argv[0]
    module = importlib.import_module(COMMANDS[name][0])
    sub = argparse.ArgumentParser(prog=f"kinetext {name}", description=COMMANDS[name][1])
    module.add_arguments(sub)
    args = sub.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, PermissionError, OSError) as e:
        # user-facing errors carry a one-line message naming the file, field or value
        print(f"kinetext {name}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
