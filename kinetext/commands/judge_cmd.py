"""`kinetext judge FILE --action NAME [--json]`: does a motion file do what an action label says?

    kinetext judge walk.npy --action walk            # a verdict, and the measured quantities behind it
    kinetext judge clip.bvh --action jump --json     # {"action", "passed", "reason", "measures"}
    kinetext judge --list                            # every action's rule, and the labels not judged (why)

FILE is any motion `kinetext render --input` reads (.npy at --fps, default 12.5; kinetext .json; .bvh, captured
Bandai-Namco BVH included with --rig bandai). The motion is judged at 12.5 Hz, the rate the rules were set at
(kinetext.evaluation.judge); the exit status is 0 when it passes, 1 when it fails, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", nargs="?", type=Path, help="a motion file (.npy, .json, .bvh)")
    p.add_argument("--action", help="the action label to judge it as (see --list)")
    p.add_argument("--fps", type=float, default=None, help="frame rate of an .npy file (default 12.5)")
    p.add_argument("--rig", default="kinetext", help="rig map of a .bvh file (kinetext, bandai, ...)")
    p.add_argument("--json", action="store_true", help="print the verdict as JSON")
    p.add_argument("--list", action="store_true", help="list the judged actions, what each rule checks, and why the "
                   "others are not judged")  # fmt: skip


def _list() -> str:
    from kinetext.evaluation.judge import NOT_JUDGED, RULES

    lines = ["judged actions:"] + [f"  {a:20s} {r.checks}" for a, r in RULES.items()]
    lines += ["not judged:"] + [f"  {a:20s} {why}" for a, why in NOT_JUDGED.items()]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.list:
        print(_list())
        return 0
    from kinetext.evaluation.judge import NOT_JUDGED, RULES, judge
    from kinetext.motion.resample import resample
    from kinetext.render.export import read_motion_file

    if args.file is None or not args.action:
        print("kinetext judge: error: give FILE and --action NAME (or --list)", file=sys.stderr)
        return 2
    if args.action not in RULES:
        why = f" ({NOT_JUDGED[args.action]})" if args.action in NOT_JUDGED else ""
        print(f"kinetext judge: error: --action {args.action!r} is not a judged action{why}; see --list",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        motion = resample(read_motion_file(args.file, fps=args.fps or 12.5, rig=args.rig), 12.5)
        v = judge(args.action, motion.positions, motion.fps)
    except (ValueError, OSError) as e:
        print(f"kinetext judge: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(v.as_dict()))
    else:
        print(f"{args.file}: {args.action}: {'PASS' if v.passed else 'FAIL'}" + (f" ({v.reason})" if v.reason else ""))
        for k, x in v.measures.as_dict().items():
            print(f"  {k:24s} {x:g}")
    return 0 if v.passed else 1
