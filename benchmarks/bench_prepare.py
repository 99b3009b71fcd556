"""`kinetext prepare --source bandai` of the whole Bandai-Namco data set into a temporary store: wall time
(target <= 60 s), clips kept / skipped, peak RSS of the process tree.

    python benchmarks/bench_prepare.py --input ~/.cache/kinetext-data --workers 2
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import cpu_seconds, load_now, machine, peak_rss_mib, write_result  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--input", type=Path, default=Path.home() / ".cache" / "kinetext-data")
    p.add_argument("--workers", type=int, default=None, help="default: all cores")
    p.add_argument("--limit", type=int, default=None, help="only the first N files")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    exe = shutil.which("kinetext")
    base = [exe] if exe else [sys.executable, "-m", "kinetext.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [*base, "prepare", "--source", "bandai", "--input", str(args.input), "--out", str(Path(tmp) / "store")]
        cmd += ["--no-progress", "--json"]
        if args.workers:
            cmd += ["--workers", str(args.workers)]
        if args.limit:
            cmd += ["--limit", str(args.limit)]
        load_before = load_now()
        t = time.perf_counter()
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t
        try:
            summary = json.loads(out.stdout[out.stdout.index("{") :])
        except ValueError:
            summary = {"stdout_tail": out.stdout[-500:]}
    res = {
        "benchmark": "prepare_bandai",
        "wall_s": wall,
        "cpu_s_all_processes": cpu_seconds(children=True),
        "load_1m_before": load_before,
        "load_1m_after": load_now(),
        "workers": args.workers,
        "limit": args.limit,
        "summary": summary,
        "peak_rss_mib_largest_child": peak_rss_mib(children=True),
        "target_s": 60.0,
        "machine": machine(),
    }
    write_result("prepare", res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
