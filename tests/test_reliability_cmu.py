"""The CMU reader holds (issue 33, 6-7 and the CMU lines of the lists): every table and array is a regular file
under a byte cap, `.npy` frame counts are read from the header before any data (sparse files claim millions of
frames in 4 kB), and every refusal is one MotionFormatError naming the file. An alarm fails a test that would
otherwise hang on a FIFO."""

from __future__ import annotations

import json
import os
import signal
import time
import tracemalloc
from contextlib import contextmanager

import numpy as np
import pytest

from kinetext.data.prepare import PrepareConfig, _cmu_tables, _load_cmu, discover
from kinetext.io import cmu
from kinetext.motion.types import MotionFormatError

TABLE = "Subject,Trial #,Motion Description,framerate\n1,1,walk,120\n1,2,walk,120\n"


@contextmanager
def bounded(seconds: float = 10, mib: float = 64):
    """The block ends within `seconds` (SIGALRM) and allocates at most `mib` MiB (traced)."""

    def fire(*_):
        raise TimeoutError(f"hung for {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    tracemalloc.start()
    try:
        yield
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert peak < mib * 2**20, f"peak {peak / 2**20:.0f} MiB"


def _refused(fn, path, *match):
    with bounded(), pytest.raises(MotionFormatError) as e:
        fn(path)
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and str(path) in msg, msg
    for m in match:
        assert m in msg, msg
    return msg


READERS = [
    ("cmu-trials.csv", cmu.read_trials),
    ("pose_clip.csv", cmu.read_pose_classes),
    ("annotations.json", cmu.read_kitml_cmu),
    ("01_01.npy", cmu.read_joints),
]


@pytest.mark.parametrize(("name", "reader"), READERS)
def test_a_fifo_or_dev_zero_is_refused_at_once(tmp_path, name, reader):
    os.mkfifo(tmp_path / name)
    _refused(reader, tmp_path / name, "a FIFO")
    zero = tmp_path / f"z-{name}"
    zero.symlink_to("/dev/zero")
    _refused(reader, zero, "character device")


@pytest.mark.parametrize(("name", "reader"), READERS[:3])
def test_tables_have_a_byte_cap(tmp_path, name, reader):
    big = tmp_path / name
    with open(big, "wb") as fh:
        fh.truncate(cmu.MAX_ANNOTATIONS_BYTES + 1)  # sparse: no disk used
    _refused(reader, big, "bytes")


def _npy_header(path, shape, dtype="<f4", size=None):
    """A .npy whose header claims `shape`; the file holds the header only (or is sparse up to `size`)."""
    header = {"descr": dtype, "fortran_order": False, "shape": shape}
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, header)
        if size:
            fh.truncate(size)
    return path


@pytest.mark.parametrize("frames", [1_000_001, 3_000_000, 40_000_000, 10**12])
def test_npy_frame_cap_is_read_from_the_header(tmp_path, frames):
    f = _npy_header(tmp_path / "01_01.npy", (frames, 20, 3))
    t0 = time.perf_counter()
    _refused(cmu.read_joints, f, f"{frames} frames, at most {cmu.MAX_FRAMES}")
    assert time.perf_counter() - t0 < 1.0
    with pytest.raises(MotionFormatError):
        cmu.npy_frames(f)


def test_npy_lying_header_empty_structured_and_pickled(tmp_path):
    _refused(cmu.read_joints, _npy_header(tmp_path / "short.npy", (1000, 20, 3)), "truncated")
    sparse = _npy_header(tmp_path / "sparse.npy", (100, 20, 3), size=4096)
    _refused(cmu.read_joints, sparse, "truncated")
    (tmp_path / "empty.npy").write_bytes(b"")
    _refused(cmu.read_joints, tmp_path / "empty.npy", "not a readable .npy array")
    np.save(tmp_path / "rec.npy", np.zeros((3, 20, 3), dtype=[("a", "<f4")]))
    _refused(cmu.read_joints, tmp_path / "rec.npy", "dtype")
    np.save(tmp_path / "obj.npy", np.array([None] * 3, dtype=object), allow_pickle=True)
    _refused(cmu.read_joints, tmp_path / "obj.npy")
    np.save(tmp_path / "when.npy", np.zeros((3, 20, 3), dtype="datetime64[s]"))
    _refused(cmu.read_joints, tmp_path / "when.npy", "dtype")
    np.save(tmp_path / "ok.npy", np.ones((3, 20, 3), np.float32))
    assert cmu.read_joints(tmp_path / "ok.npy").shape == (3, 20, 3) and cmu.npy_frames(tmp_path / "ok.npy") == 3


def _ann(tmp_path, entry):
    path = tmp_path / "annotations.json"
    path.write_text(json.dumps({"00001": {"path": "CMU/01/01_01_poses", "duration": 2.0, **entry}}))
    return path


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"duration": float("nan")}, "duration must be finite seconds"),
        ({"duration": "soon"}, "duration must be a number of seconds"),
        ({"annotations": [{"text": {"evil": [1, 2]}, "start": 0, "end": 1}]}, "sentence must be a str, got dict"),
        ({"annotations": [{"text": 42, "start": 0, "end": 1}]}, "sentence must be a str, got int"),
        ({"annotations": [{"text": "a person \ud800 walks", "start": 0, "end": 1}]}, "lone surrogate"),
        ({"annotations": [{"text": "a person walks " * 700, "start": 0, "end": 1}]}, "characters long"),
        ({"annotations": [{"text": "12345", "start": 0, "end": 1}]}, "no letters"),
        ({"annotations": [{"text": "walks | then runs", "start": 0, "end": 1}]}, "'|' is not allowed"),
        ({"annotations": [{"text": "walks", "start": float("inf"), "end": 1}]}, "start must be finite"),
        ({"annotations": "walks"}, "'annotations' must be a list"),
    ],
)
def test_kitml_sentences_and_durations_are_validated(tmp_path, entry, message):
    _refused(cmu.read_kitml_cmu, _ann(tmp_path, {"annotations": [], **entry}), message)


def test_kitml_control_characters_are_cleaned(tmp_path):
    path = _ann(tmp_path, {"annotations": [{"text": "a person\x00 walks\x1b", "start": 0, "end": 1}]})
    assert cmu.read_kitml_cmu(path)["01_01"][0].text == "a person walks"


def test_nesting_long_fields_and_encodings_are_one_line(tmp_path):
    (tmp_path / "annotations.json").write_text("[" * 100_000 + "]" * 100_000)
    _refused(cmu.read_kitml_cmu, tmp_path / "annotations.json", "nested too deeply")
    (tmp_path / "cmu-trials.csv").write_text(TABLE + '1,3,"' + "x" * 140_000 + '",120\n')
    _refused(cmu.read_trials, tmp_path / "cmu-trials.csv", "line", "not a readable CSV row")
    (tmp_path / "pose_clip.csv").write_bytes(b"motion,action_type\n01_01,w\xe4lk\n")
    _refused(cmu.read_pose_classes, tmp_path / "pose_clip.csv", "not UTF-8")


def _cmu_folder(tmp_path):
    src = tmp_path / "cmu"
    (src / "mocap_3djoints").mkdir(parents=True)
    (src / "cmu-trials.csv").write_text(TABLE)
    return src


def test_one_bad_annotated_trial_fails_only_itself_and_is_named(tmp_path):
    src = _cmu_folder(tmp_path)
    ann = {f"0000{k}": {"path": f"CMU/01/01_0{k}_poses", "duration": 1.0,
                        "annotations": [{"text": "a person walks", "start": 0, "end": 1}]} for k in (1, 2)}  # fmt: skip
    (src / "annotations.json").write_text(json.dumps(ann))
    bad = src / "mocap_3djoints" / "01_01.npy"
    bad.write_bytes(b"\x93NUMPY truncated")
    rng = np.random.default_rng(0)
    np.save(src / "mocap_3djoints" / "01_02.npy", rng.normal(size=(12, 20, 3)).astype(np.float32))
    (src / "mocap_3djoints" / "01_03.npy").mkdir()  # a folder with a trial's name is not a trial
    cfg = PrepareConfig(source="cmu", input=src, out=tmp_path / "o", progress=False, workers=1)
    _cmu_tables.cache_clear()
    assert [os.path.basename(p) for p in discover(cfg)] == ["01_01.npy", "01_02.npy"]
    _, _, kit, _ = _cmu_tables(str(src), None)
    assert set(kit) == {"01_01", "01_02"}
    broken = _load_cmu(str(bad), cfg)
    assert broken.id == "cmu_01_01" and str(bad) in broken.reason
    other = _load_cmu(str(src / "mocap_3djoints" / "01_02.npy"), cfg)
    assert "01_01.npy" not in getattr(other, "reason", "")  # its own outcome, not the bad file's error
    _cmu_tables.cache_clear()


def test_a_bad_table_is_one_error_before_any_trial_is_read(tmp_path):
    src = _cmu_folder(tmp_path)
    os.mkfifo(src / "pose_clip.csv")
    np.save(src / "mocap_3djoints" / "01_01.npy", np.ones((3, 20, 3), np.float32))
    _cmu_tables.cache_clear()
    with bounded(), pytest.raises(MotionFormatError, match="pose_clip.csv: cannot read .* a FIFO"):
        discover(PrepareConfig(source="cmu", input=src, out=tmp_path / "o", progress=False, workers=1))
    _cmu_tables.cache_clear()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--source", "bandai", "--annotations", "missing.json"], "--annotations is read by --source cmu only"),
        (["--source", "kitml", "--extra-phrasings", "2"], "--extra-phrasings applies to --source bandai and cmu"),
    ],
)
def test_options_a_source_would_ignore_are_refused(tmp_path, capsys, flags, message):
    from kinetext import cli

    assert cli.main(["prepare", *flags, "--input", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
