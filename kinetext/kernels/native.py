"""The optional fused C++ gate steps (kinetext/kernels/gates.cpp), selected by `KINETEXT_KERNELS=native`.

Used by the training kernels (recurrent.py, decoder.py) for float32 on CPU when the switch (kinetext/kernels/
__init__.py) says `native`: explicitly (`KINETEXT_KERNELS=native`, which builds the extension on first use, ~15-30 s,
needs a C++ compiler), or by default once it has been built on this machine (`python -m kinetext.kernels.native`
builds it). Nothing builds it silently. When it cannot be built, `gates()` is None (the reason logged once) and
the kernels run the same steps as PyTorch operations (`python`, equal to float32 rounding).

Built by `torch.utils.cpp_extension` with `-march=native` into `$KINETEXT_NATIVE_CACHE` (default
~/.cache/kinetext/native), one folder per source, torch version and CPU feature set.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import sys
import time
from pathlib import Path

import torch

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("gates.cpp")
FLAGS = ["-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math"]
_NAME = "kinetext_gates"
_STALE_LOCK_S = 600.0  # far longer than a build takes: a lock older than this was left by a killed build
_loaded: dict[str, object] = {}


def _cpu_flags() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            return next((line for line in fh if line.startswith("flags")), "")
    except OSError:
        return ""


def build_dir() -> Path:
    root = os.environ.get("KINETEXT_NATIVE_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "kinetext" / "native"
    key = hashlib.sha256(
        b"\0".join(x.encode() for x in (SOURCE.read_text(), torch.__version__, " ".join(FLAGS), _cpu_flags()))
    ).hexdigest()[:16]
    return base / key


def _build() -> object:
    path = build_dir()
    library, lock = path / f"{_NAME}.so", path / "lock"
    try:  # a lock left by a build that was killed would make every later build wait for ever
        if time.time() - lock.stat().st_mtime > _STALE_LOCK_S:
            lock.unlink()
    except FileNotFoundError:
        pass
    if not (library.exists() and not lock.exists()):
        from torch.utils.cpp_extension import load

        if shutil.which("ninja") is None:  # the `ninja` wheel's binary sits beside the interpreter
            os.environ["PATH"] = str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", "")
        path.mkdir(parents=True, exist_ok=True)
        print(f"kinetext: building the fused gate kernels into {path} (once per machine, ~15-30 s)", file=sys.stderr)
        load(_NAME, sources=[str(SOURCE)], extra_cflags=FLAGS, build_directory=str(path), is_python_module=False)
    else:
        torch.ops.load_library(str(library))
    return torch.ops.kinetext_gates


def built() -> bool:
    """Whether this machine already holds a finished build (loading it then takes milliseconds)."""
    path = build_dir()
    return (path / f"{_NAME}.so").exists() and not (path / "lock").exists()


def gates() -> object | None:
    """`torch.ops.kinetext_gates`, built on the first call; None if unbuildable (the reason logged once)."""
    if "gate_kernels" not in _loaded:
        gate_kernels = None
        try:
            gate_kernels = _build()
        except Exception as exc:  # noqa: BLE001 - any build failure means: use the PyTorch operations
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            log.warning("kinetext: fused gate kernels unavailable, using PyTorch operations (%s)", reason)
        _loaded["gate_kernels"] = gate_kernels
    return _loaded["gate_kernels"]


if __name__ == "__main__":  # python -m kinetext.kernels.native: build it now (then the default uses it)
    sys.exit(0 if gates() is not None else 1)
