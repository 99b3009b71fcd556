"""Shared benchmark helpers: timing (median / p95 after warm-up), peak RSS, machine information, JSON results.

Every benchmark script prints one JSON object and writes it to benchmarks/results/<name>.json (or --out).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import resource
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
THREAD_ENV = ("OMP_NUM_THREADS", "OMP_WAIT_POLICY", "KMP_BLOCKTIME", "MKL_NUM_THREADS", "KINETEXT_KERNELS")


def timeit(fn: Callable[[], object], repeats: int, warmup: int = 2) -> dict:
    """Run `fn` warmup + repeats times; seconds of the timed runs as median / p95 / min / mean, and the median CPU
    seconds of this process per run (`cpu_median_s`: on a shared machine, the work whatever the wall clock says)."""
    for _ in range(warmup):
        fn()
    times, cpus = [], []
    for _ in range(repeats):
        c = time.process_time()
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return summarise(times) | {"cpu_median_s": statistics.median(cpus)}


def summarise(times: list[float]) -> dict:
    s = sorted(times)
    p95 = s[min(len(s) - 1, max(0, int(round(0.95 * (len(s) - 1)))))]
    return {
        "median_s": statistics.median(s),
        "p95_s": p95,
        "min_s": s[0],
        "mean_s": statistics.fmean(s),
        "repeats": len(s),
    }


def peak_rss_mib(children: bool = False) -> float:
    """Peak resident set size of this process (or of its waited-for children) in MiB (Linux: ru_maxrss in KiB)."""
    who = resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF
    return resource.getrusage(who).ru_maxrss / 1024.0


def cpu_seconds(children: bool = False) -> float:
    """User + system CPU seconds of this process (or of its waited-for children): on a shared machine this is
    what the work costs, whatever the wall clock says."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    import torch

    return {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu_model(),
        "logical_cpus": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "load_average_1m_5m": [round(x, 2) for x in os.getloadavg()[:2]],
        "env": {k: os.environ[k] for k in THREAD_ENV if k in os.environ},  # how the OpenMP threads wait, etc.
    }


def load_now() -> float:
    return round(os.getloadavg()[0], 2)


def write_result(name: str, result: dict, out: str | os.PathLike | None = None) -> Path:
    """Print the JSON and write it atomically to `out` or benchmarks/results/<name>.json."""
    path = Path(out) if out else RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(result, indent=1, default=float)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, path)
    print(text)
    return path


def set_threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)
    os.environ.setdefault("OMP_NUM_THREADS", str(n))
