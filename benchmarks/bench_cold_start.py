"""Cold start: `kinetext generate "..." -o x.npy` in a new process, wall time (target <= 5 s), plus where it goes.

Runs the command `--repeats` times (a different sentence each time, so no cache helps), then times the pieces
in fresh interpreters: `import torch`, `import kinetext.generation.generate`, `import transformers` + BERT, and for
a token generator file `kinetext.generation.masked`. Targets: <= 5 s wall; peak RSS <= 1 GB for the token generator
(issue 31). Results: benchmarks/results/cold_start.json (paper model), cold_start_masked.json (token generator).

    python benchmarks/bench_cold_start.py --checkpoint /tmp/ck.safetensors
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import cpu_seconds, load_now, machine, peak_rss_mib, summarise, write_result  # noqa: E402

SENTENCES = ("a person walks forward", "someone jumps twice", "a man waves the right hand", "a woman bows slowly")
PIECES = {
    "python_startup": "pass",
    "import_torch": "import torch",
    "import_kinetext_generate": "import kinetext.generation.generate",
    "import_transformers_bert": "import transformers.models.bert.modeling_bert",
}


MASKED_PIECES = {"import_kinetext_generation_masked": "import kinetext.generation.masked"}


def is_token_generator(path: str | None) -> bool:
    if not path:
        return False
    from kinetext.models.masked import is_masked_file

    return is_masked_file(path)


def wall(cmd: list[str]) -> float:
    """Seconds of `cmd`, run from a fresh folder (`python -m` puts the working folder first on sys.path: run from a
    checkout, it would time that checkout's kinetext rather than the one installed or on PYTHONPATH)."""
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as cwd:
        subprocess.run(cmd, check=True, capture_output=True, timeout=300, cwd=cwd)
    return time.perf_counter() - t


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None, help="default: the bundled checkpoint")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    masked = is_token_generator(args.checkpoint)
    exe = shutil.which("kinetext")
    base = [exe] if exe else [sys.executable, "-m", "kinetext.cli"]
    times, loads, cpus = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            cmd = [*base, "generate", SENTENCES[i % len(SENTENCES)] + f" {'again ' * (i // len(SENTENCES))}".rstrip()]
            cmd += ["-o", str(Path(tmp) / f"x{i}.npy"), "--quiet"]
            if args.checkpoint:
                cmd += ["--checkpoint", str(Path(args.checkpoint).resolve())]
            loads.append(load_now())
            before = cpu_seconds(children=True)
            times.append(wall(cmd))
            cpus.append(cpu_seconds(children=True) - before)
    res = {
        "benchmark": "cold_start",
        "family": "MaskedGenerator" if masked else "Generator",
        "command": " ".join(base + ["generate", "SENTENCE", "-o", "x.npy"]),
    }
    res["wall"] = summarise(times) | {"all_s": times, "load_1m_before_each": loads, "cpu_s_each": cpus}
    res["peak_rss_mib_children"] = peak_rss_mib(children=True)
    pieces = {**PIECES, **(MASKED_PIECES if masked else {})}
    res["pieces_s"] = {k: wall([sys.executable, "-c", code]) for k, code in pieces.items()}
    res["pieces_load_1m"] = load_now()
    res["target_s"] = 5.0
    if masked:
        res["target_peak_rss_mib"] = 1024
    res["machine"] = machine()
    write_result("cold_start_masked" if masked else "cold_start", res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
