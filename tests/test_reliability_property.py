"""The property behind issue 33's readers: every reader of a file a user hands kinetext (the CMU tables and
arrays, motion .npy/.json, a dataset store, a checkpoint header), fed files from a generator of hostile inputs
(random bytes, random and deeply nested JSON, .npy headers of every dtype and shape that lie about their size,
sparse files of many GB, FIFOs, /dev/zero, folders, dangling links), ends within a time and memory bound, with a
result or one ValueError (MotionFormatError, StoreFormatError, CheckpointError) whose one-line message names the
file. KINETEXT_FUZZ_EXAMPLES sets the examples per property (default 60)."""

from __future__ import annotations

import json
import os
import signal
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinetext.data.store import DatasetStore
from kinetext.io import cmu
from kinetext.io.positions import read_json_motion, read_npy_positions
from kinetext.models.bundle import read_header
from kinetext.skeleton import JOINT_NAMES

N = int(os.environ.get("KINETEXT_FUZZ_EXAMPLES", "60"))
PROPERTY = settings(max_examples=N, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])  # fmt: skip
TIME_LIMIT_S = 5.0
MEMORY_LIMIT = 64 * 2**20
# readers whose own byte cap is above MEMORY_LIMIT read a hostile file up to that cap before refusing it: bounded by
# the cap (plus its decoded text), not by MEMORY_LIMIT (a hostile .npy of ~70 MB read as annotations.json: 69 MiB)
MEMORY_LIMITS = {"kit-ml annotations": 2 * cmu.MAX_ANNOTATIONS_BYTES, "store": 2 * 256 * 2**20}


def _store(path: Path):
    return DatasetStore.open(path.parent) if path.name == "index.json" else DatasetStore.open(path)


READERS = {
    "cmu trials": cmu.read_trials,
    "cmu pose classes": cmu.read_pose_classes,
    "kit-ml annotations": cmu.read_kitml_cmu,
    "cmu joints": cmu.read_joints,
    "npy motion": read_npy_positions,
    "json motion": lambda p: read_json_motion(p, "kinetext-motion", JOINT_NAMES, 16 * 2**20),
    "store": _store,
    "checkpoint header": read_header,
}


def bounded_call(fn, path: Path, memory_limit: int = MEMORY_LIMIT):
    """fn(path) within TIME_LIMIT_S (SIGALRM: a FIFO read would hang) and MEMORY_LIMIT traced; a refusal must be
    one ValueError line naming the file."""

    def hung(*_):
        raise TimeoutError(f"{path}: hung")

    old = signal.signal(signal.SIGALRM, hung)
    signal.setitimer(signal.ITIMER_REAL, TIME_LIMIT_S)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        fn(path)
    except ValueError as e:
        msg = str(e)
        assert str(path) in msg or str(path.parent) in msg, msg
        assert "\n" not in msg and len(msg) < 600, msg
    except (FileNotFoundError, FileExistsError) as e:  # a missing table is its own error type, and names the file
        assert str(path) in str(e) or str(path.parent) in str(e), str(e)
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.perf_counter() - t0 < TIME_LIMIT_S
    assert peak < memory_limit, f"{peak / 2**20:.0f} MiB"


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=30,
)
DTYPES = ["<f4", "<f8", "<i8", "|u1", "|b1", "<c16", "|O", "<M8[s]", "<U3", "|V8", "[('a', '<f4')]"]
SHAPES = st.tuples(
    st.sampled_from([0, 1, 3, 1_000_001, 3_000_000, 40_000_000, 10**12]),
    st.sampled_from([(20, 3), (21, 3), (63,), (), (21, 3, 1)]),
)


@st.composite
def hostile(draw):
    """(kind, writer(path)) of one hostile input."""
    kind = draw(st.sampled_from(["bytes", "json", "deep", "npy", "sparse", "fifo", "zero", "dir", "dangling"]))
    if kind == "bytes":
        data = draw(st.binary(max_size=400))
        return kind, lambda p: p.write_bytes(data)
    if kind == "json":
        value = draw(JSON)
        return kind, lambda p: p.write_text(json.dumps(value))
    if kind == "deep":
        depth = draw(st.sampled_from([1_000, 100_000]))
        opener = draw(st.sampled_from(["[", '{"a":']))
        return kind, lambda p: p.write_text(opener * depth)
    if kind == "npy":
        frames, rest = draw(SHAPES)
        dtype = draw(st.sampled_from(DTYPES))
        fill = draw(st.sampled_from([0, 4096, None]))  # bytes of data after the header (None: all it claims)

        def npy(p):
            descr = eval(dtype) if dtype.startswith("[") else dtype  # noqa: S307 - a literal from DTYPES
            with open(p, "wb") as fh:
                np.lib.format.write_array_header_1_0(
                    fh, {"descr": descr, "fortran_order": False, "shape": (frames, *rest)}
                )
                n = min(int(np.prod((frames, *rest))) * 8, 2**40)  # what it claims, within the file system's limit
                fh.truncate(fh.tell() + (n if fill is None else fill))  # sparse

        return kind, npy
    if kind == "sparse":
        size = draw(st.sampled_from([2**28 + 1, 2**30 + 1, 17 * 2**30]))  # past every cap
        return kind, lambda p: open(p, "wb").truncate(size)  # noqa: SIM115
    if kind == "fifo":
        return kind, lambda p: os.mkfifo(p)
    if kind == "zero":
        return kind, lambda p: p.symlink_to("/dev/zero")
    if kind == "dir":
        return kind, lambda p: p.mkdir()
    return kind, lambda p: p.symlink_to(p.parent / "nowhere")


NAMES = {"cmu trials": "cmu-trials.csv", "cmu pose classes": "pose_clip.csv", "kit-ml annotations": "annotations.json",
         "cmu joints": "01_01.npy", "npy motion": "m.npy", "json motion": "m.json", "store": "index.json",
         "checkpoint header": "m.safetensors"}  # fmt: skip


@pytest.mark.parametrize("reader", sorted(READERS))
@PROPERTY
@given(case=hostile())
def test_every_reader_ends_bounded_with_a_result_or_one_line(tmp_path_factory, reader, case):
    kind, write = case
    folder = tmp_path_factory.mktemp("h")
    path = folder / NAMES[reader]
    if reader == "store":  # the store's other files, so the hostile index.json is what is read
        for name in ("features.npy", "positions.npy", "contacts.npy"):
            np.save(folder / name, np.zeros((1, 1), np.float32))
    write(path)
    bounded_call(READERS[reader], path, MEMORY_LIMITS.get(reader, MEMORY_LIMIT))
