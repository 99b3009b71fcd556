"""`kinetext demo`: serve the web demo (kinetext.demo.app) on 127.0.0.1 unless told otherwise."""

from __future__ import annotations

import argparse
import ipaddress
import sys
from pathlib import Path

from kinetext.console import add_trust_argument, check_device


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=7860, help="port (default 7860)")
    parser.add_argument("--checkpoint", default=None, help="a .safetensors checkpoint (default: the bundled one)")
    parser.add_argument("--workdir", default=None, help="folder for the per-request files (default: a temp folder)")
    parser.add_argument("--max-seconds", type=float, default=12.0, help="longest motion a request may ask for")
    parser.add_argument("--max-chars", type=int, default=300, help="longest sentence a request may send")
    parser.add_argument("--concurrency", type=int, default=2, help="requests rendered at once (default 2)")
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    parser.add_argument(
        "--takes", type=int, default=4, help="takes per request of a generative (token) checkpoint (default 4; 1..12)"
    )
    add_trust_argument(parser)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def run(args: argparse.Namespace) -> int:
    from kinetext.demo.app import DemoConfig, launch

    check_device(args.device)
    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    cfg = DemoConfig(
        checkpoint=Path(args.checkpoint) if args.checkpoint else None,
        workdir=Path(args.workdir) if args.workdir else None,
        max_chars=args.max_chars,
        max_seconds=args.max_seconds,
        default_seconds=min(4.0, args.max_seconds),
        concurrency=args.concurrency,
        device=args.device,
        trust_checkpoint=args.trust_checkpoint,
        takes=args.takes,
    ).validate()
    if not _is_loopback(args.host):
        print(f"kinetext demo: warning: serving on {args.host}, reachable from other machines", file=sys.stderr)
    launch(cfg, host=args.host, port=args.port, block=True)
    return 0
