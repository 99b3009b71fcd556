"""Property-based fuzzing of the untrusted-file readers: BVH, MMM XML (model and motion), annotation JSON and
HumanML3D folders (texts, joints .npy, split files).

Every input either reads into a valid, finite Motion (or list of sentences), or raises exactly one
MotionFormatError (a ValueError) whose one-line message names the file, within a time and memory bound. Any other
exception type fails the test. Inputs: byte-level mutations of valid files (truncation, random bytes, inserted
keywords and special numbers, deleted or repeated lines), structured generators (wrong channel counts, declared vs
actual frames, random hierarchies and model graphs, random JSON, random arrays of every dtype and shape) and
hand-made attacks (billion laughs, external entities, deep nesting, absurd frame counts, pickles).

KINETEXT_FUZZ_EXAMPLES sets hypothesis' max_examples per property (default 120); the slow test reruns this module
with 2,000. Run with `-s` to see how many inputs were tried per reader.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import re
import subprocess
import sys
import time
import tracemalloc
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from synthetic_data import write_h3d_folder, write_kit_bvh, write_mmm_model, write_mmm_motion

from kinetext.io.bvh import MAX_FRAMES, RigMap, parse_bvh, read_bvh
from kinetext.io.humanml3d import h3d_clips, read_joints, read_splits, read_texts
from kinetext.io.mmm import KIT_TO_MMM, MMMModel, read_annotations, read_meta, read_mmm
from kinetext.motion.types import Motion, MotionFormatError

N_EXAMPLES = int(os.environ.get("KINETEXT_FUZZ_EXAMPLES", "120"))
FUZZ = settings(
    max_examples=N_EXAMPLES,
    deadline=None,  # time is bounded per call below, with a margin for the 2 shared cores
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
TIME_LIMIT_S = 10.0
MEMORY_LIMIT = 64 * 2**20  # peak traced allocation per call, beyond 100x the file size
TRIED: Counter = Counter()
OUTCOMES: Counter = Counter()
WORST: dict[str, list[float]] = {}  # kind -> [slowest call (s), largest peak allocation (MiB)]


@pytest.fixture(scope="module", autouse=True)
def report_counts():
    yield
    total = sum(TRIED.values())
    lines = [
        f"  {k}: {v} inputs ({OUTCOMES[k, 'ok']} read, {OUTCOMES[k, 'error']} refused; "
        f"slowest {WORST[k][0] * 1000:.0f} ms, peak {WORST[k][1]:.1f} MiB)"
        for k, v in TRIED.items()
    ]
    print(f"\nfuzz inputs tried: {total}\n" + "\n".join(lines))
    out = os.environ.get("KINETEXT_FUZZ_REPORT")
    if out:
        rows = {
            k: {
                "tried": v,
                "read": OUTCOMES[k, "ok"],
                "refused": OUTCOMES[k, "error"],
                "slowest_s": WORST[k][0],
                "peak_mib": WORST[k][1],
            }  # fmt: skip
            for k, v in TRIED.items()
        }
        Path(out).write_text(json.dumps(rows, indent=1))


def attempt(kind: str, fn, path: Path, *args, name_in_message: str | None = None):
    """Call fn(path, *args): its result, or None after checking that it raised one clear MotionFormatError."""
    TRIED[kind] += 1
    size = path.stat().st_size if path.is_file() else 0
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        result = fn(path, *args)
    except MotionFormatError as e:
        result = None
        msg = str(e)
        assert (name_in_message or str(path)) in msg, msg
        assert "\n" not in msg and len(msg) < 600, msg
        assert e.__cause__ is None or isinstance(e.__cause__, MotionFormatError)
    finally:
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert elapsed < TIME_LIMIT_S, f"{kind}: {elapsed:.1f} s"
    assert peak < MEMORY_LIMIT + 100 * size, f"{kind}: {peak / 2**20:.0f} MiB for a {size}-byte file"
    OUTCOMES[kind, "ok" if result is not None else "error"] += 1
    w = WORST.setdefault(kind, [0.0, 0.0])
    w[0], w[1] = max(w[0], elapsed), max(w[1], peak / 2**20)
    return result


def check_motion(m) -> None:
    assert isinstance(m, Motion)
    assert m.frames >= 1 and np.isfinite(m.positions).all() and np.isfinite(m.fps) and m.fps > 0


# ---- byte-level mutations shared by all text formats --------------------------------------------------------

SPECIAL = [
    "nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e400", "1e308", "1e-320", "abc", "0x1A", "1_0", "1,5",
    "", " ", "-", "+", ".", "e5", "99999999999", "-1", "0", "7", "{", "}", "<", ">", "&", "#", '"', "'", "\t",
    "\u00e9", "\u2028", "\U0001f600", "\x00", "\x0b",
]  # fmt: skip
BVH_WORDS = ["HIERARCHY", "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame Time:",
             "Xrotation", "Yposition", "6", "\n"]  # fmt: skip
XML_WORDS = ["<Motion>", "</Motion>", "<MotionFrame>", "</MotionFrame>", "<Timestep>", "<JointPosition>", "<!--",
             "<![CDATA[", "&amp;", "&lt;", "&#0;", "&#xD800;", "<?xml version='1.0' encoding='latin-1'?>"]  # fmt: skip
JSON_WORDS = ["[", "]", "{", "}", ":", ",", '"', "null", "true", "\\u0000", "\\ud800", "1e999", "-0"]


@st.composite
def mutated(draw, base: bytes, words: list[str]) -> bytes:
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "bytes", "insert", "replace_number", "delete_line", "repeat_line"]))
        at = draw(st.integers(0, len(data)))
        if op == "truncate":
            del data[at:]
        elif op == "bytes":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif op == "insert":
            data[at:at] = draw(st.sampled_from(SPECIAL + words)).encode("utf-8", "surrogatepass")
        elif op == "replace_number":
            nums = list(re.finditer(rb"-?\d+(\.\d+)?", bytes(data)))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                data[m.start() : m.end()] = draw(st.sampled_from(SPECIAL)).encode("utf-8", "surrogatepass")
        else:
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            if op == "delete_line":
                del lines[k]
            else:
                lines[k:k] = [lines[k]] * draw(st.integers(1, 3))
            data = bytearray(b"\n".join(lines))
        if not data:
            break
    return bytes(data)


# ---- BVH ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bvh_base(tmp_path_factory):
    d = tmp_path_factory.mktemp("bvh")
    rig_path, _ = write_kit_bvh(d / "base.bvh", frames=3)
    return d, (d / "base.bvh").read_bytes(), RigMap.load(rig_path)


@FUZZ
@given(data=st.data())
def test_bvh_mutations(bvh_base, data):
    d, base, rig = bvh_base
    p = d / "m.bvh"
    p.write_bytes(data.draw(mutated(base, BVH_WORDS)))
    m = attempt("bvh mutated", read_bvh, p, rig)
    if m is not None:
        check_motion(m)


VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(SPECIAL),
)
CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]


@st.composite
def bvh_structure(draw) -> str:
    """A random hierarchy with random faults, each present with probability 1/6 per joint or row: declared counts
    that disagree with the names given, unknown or repeated channel names, non-numeric or non-finite offsets,
    declared frame counts that disagree with the rows (or are absurd), bad frame times, rows of the wrong length,
    special values in the rows; some files have no fault and read."""

    def fault() -> bool:
        return draw(st.integers(0, 5)) == 3  # not an end of the range: hypothesis favours those

    n = draw(st.integers(1, 6))
    parents = [-1] + [draw(st.integers(0, i - 1)) for i in range(1, n)]
    joints = []
    for i in range(n):
        names = draw(st.lists(st.sampled_from(CHANNELS), max_size=6, unique=True))
        if fault():
            names = draw(st.lists(st.sampled_from(CHANNELS + ["Wrotation", "X"]), max_size=7))
        declared = draw(st.integers(-1, 8)) if fault() else len(names)
        joints.append((i, parents[i], names, declared))
    out = ["HIERARCHY"]

    def emit(i: int) -> None:
        _, parent, names, declared = joints[i]
        out.append(("ROOT" if parent < 0 else "JOINT") + f" j{i}")
        out.append("{")
        offset = [draw(VALUE), "1.0", "0"] if fault() else ["0", "1.0", "0"]
        out.append("OFFSET " + " ".join(offset))
        out.append(f"CHANNELS {declared} " + " ".join(names))
        for k in range(n):
            if joints[k][1] == i:
                emit(k)
        if draw(st.booleans()):
            out.extend(["End Site", "{", "OFFSET 0 1 0", "}"])
        if not fault():
            out.append("}")

    emit(0)
    n_ch = sum(len(j[2]) for j in joints)
    rows = draw(st.integers(0, 4)) if fault() else draw(st.integers(1, 4))
    declared = draw(st.one_of(st.integers(-2, 6), st.sampled_from([10**12, MAX_FRAMES + 1]))) if fault() else rows
    frame_time = draw(VALUE) if fault() else "0.0333333"
    out += ["MOTION", f"Frames: {declared}", f"Frame Time: {frame_time}"]
    for _ in range(rows):
        width = max(0, n_ch + draw(st.sampled_from([-1, 1]))) if fault() else n_ch
        values = [f"{v:.3f}" for v in draw(st.lists(st.floats(-360, 360), min_size=width, max_size=width))]
        if values and fault():
            values[draw(st.integers(0, len(values) - 1))] = draw(VALUE)
        out.append(" ".join(values))
    return "\n".join(out) + "\n"


@FUZZ
@given(text=bvh_structure())
def test_bvh_structures(tmp_path_factory, text):
    p = tmp_path_factory.getbasetemp() / "s.bvh"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    b = attempt("bvh structured", parse_bvh, p)
    if b is not None:
        assert b.motion.shape[1] == sum(len(j.channels) for j in b.joints)
        assert np.isfinite(b.motion).all() and 0.1 <= b.fps <= 10_000
        with np.errstate(over="ignore", invalid="ignore"):
            b.global_transforms()


def _chain_bvh(depth: int, frames: int = 2, declared: int | None = None) -> str:
    """A chain of `depth` nested joints, 1 unit apart along y; the root has 3 position and 1 rotation channels."""
    out = ["HIERARCHY"]
    for i in range(depth):
        out += [f"{'JOINT' if i else 'ROOT'} j{i}", "{", "OFFSET 0.000000 1.000000 0.000000"]
        out.append("CHANNELS 1 Zrotation" if i else "CHANNELS 4 Xposition Yposition Zposition Zrotation")
    out += ["}"] * depth
    n_ch = depth + 3
    out += ["MOTION", f"Frames: {frames if declared is None else declared}", "Frame Time: 0.03333333"]
    out += [" ".join(["0.000000"] * n_ch)] * frames
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("depth", [1000, 1025, 20_000])
def test_bvh_deep_hierarchy(tmp_path, depth):
    p = tmp_path / "deep.bvh"
    p.write_text(_chain_bvh(depth))
    b = attempt("bvh deep", parse_bvh, p)
    if depth <= 1024:
        assert b is not None and len(b.joints) == depth
        rot, pos = b.global_transforms()
        assert np.allclose(pos[0, -1], [0, depth - 1, 0])  # root: channels
    else:
        assert b is None
        with pytest.raises(MotionFormatError, match=r"deep.bvh: line \d+: more than 1024 joints"):
            parse_bvh(p)


@pytest.mark.parametrize(
    ("declared", "match"),
    [(10**12, "'Frames' must be in 1..2000000, got 1000000000000"), (MAX_FRAMES, "header says 2000000 frames but"),
     (-1, "'Frames' must be in"), (0, "'Frames' must be in"), (3, "header says 3 frames but the file has 2")],
)  # fmt: skip
def test_bvh_absurd_frame_counts(tmp_path, declared, match):
    p = tmp_path / "f.bvh"
    p.write_text(_chain_bvh(3, frames=2, declared=declared))
    assert attempt("bvh frames", parse_bvh, p) is None
    with pytest.raises(MotionFormatError, match=match):
        parse_bvh(p)


def last_row(text: str, row: str) -> str:
    return text.rstrip("\n").rsplit("\n", 1)[0] + "\n" + row + "\n"


def test_bvh_named_places(tmp_path):
    p = tmp_path / "x.bvh"
    good = _chain_bvh(3, frames=2)
    cases = [
        (good.replace("CHANNELS 1 Zrotation", "CHANNELS 2 Zrotation", 1), r"x.bvh: line 10: unknown channel 'JOINT'"),
        (good.replace("CHANNELS 1 Zrotation", "CHANNELS 9 Zrotation", 1), r"line 9: CHANNELS count must be 0..6"),
        (good.replace("OFFSET 0.000000 1.000000", "OFFSET nan 1.000000", 1), r"line \d+: OFFSET x is not finite"),
        (good.rstrip("\n") + " 0.5\n", r"frame 1: 7 values, the hierarchy declares 6 channels"),
        (last_row(good, "0 abc 0 0 0 0"), r"x.bvh: frame 1: non-numeric value 'abc'"),
        (last_row(good, "0 1_0 0 0 0 0"), r"x.bvh: \d+ numbers read for 2 frames x 6 channels"),
        (last_row(good, "Frame Time: 1"), r"x.bvh: frame 1: non-numeric value 'Frame'"),
        (good.replace("Frame Time: 0.03333333", "Frame Time: 1e-300"), r"'Frame Time' must be 0.0001..10 s"),
        (good[: good.index("MOTION") - 4], r"x.bvh: no MOTION section"),
        (last_row(good, "0 0 1e400 0 0 0"), r"frame 1: non-finite value"),
        ("HIERARCHY\nROOT a\n{\n" + "JOINT b\n{\n" * 2 + "MOTION\n", r"x.bvh: HIERARCHY ends with 3 unclosed"),
        ("HIERARCHY\nROOT a\n{\n" + "ROOT b\n{\n" + "MOTION\n", r"x.bvh: line 4: ROOT inside another joint"),
        ("HIERARCHY ROOT " + "a" * 100_000 + " MOTION", r"x.bvh: 'Frames' must be an integer, got ''"),
        ("HIERARCHY " + "x" * 100_000 + " MOTION", r"unexpected token 'xxxxxxxxxx.*\.\.\.' in HIERARCHY$"),
    ]
    for text, match in cases:
        p.write_text(text)
        assert attempt("bvh named", parse_bvh, p) is None
        with pytest.raises(MotionFormatError, match=match):
            parse_bvh(p)
    p.write_bytes(good.encode().replace(b"j1", b"j\xff\xfe1"))
    with pytest.raises(MotionFormatError, match=r"x.bvh: not UTF-8 text at byte \d+"):
        parse_bvh(p)
    # values that overflow only after forward kinematics and the rig's scale to mm
    huge = good.replace("OFFSET 0.000000 1.000000 0.000000", "OFFSET 0 1e308 0")
    p.write_text(huge)
    rig = RigMap("r", {n: "j2" for n in KIT_TO_MMM}, 1e10)
    with pytest.raises(MotionFormatError, match=r"x.bvh: frame 0: joint positions overflow"):
        read_bvh(p, rig)
    with pytest.raises(MotionFormatError, match=r"missing.bvh: BVH file not found"):
        parse_bvh(tmp_path / "missing.bvh")
    with pytest.raises(MotionFormatError, match=r"cannot read BVH file"):
        parse_bvh(tmp_path)  # a folder


def test_bvh_huge_token_bounded(tmp_path):
    """One 20 MB number in the MOTION rows: refused in bounded memory with a short message."""
    p = tmp_path / "big.bvh"
    good = _chain_bvh(3, frames=1)
    p.write_text(good.rstrip("\n").rsplit("\n", 1)[0] + "\n" + "9" * 20_000_000 + " 0 0 0 0 0\n")
    assert attempt("bvh huge token", parse_bvh, p) is None
    with pytest.raises(MotionFormatError, match=r"big.bvh: frame 0: non-finite value$"):
        parse_bvh(p)


# ---- MMM XML ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mmm_base(tmp_path_factory):
    d = tmp_path_factory.mktemp("mmm")
    model = MMMModel.load(write_mmm_model(d / "mmm.xml"))
    t = np.arange(3)[:, None]
    p = write_mmm_motion(d / "base_mmm.xml", np.hstack([t, t, 1000 + t]), dofs={"LK_dof": np.ones(3) * 0.1})
    # for the random model graphs, whose nodes are the 21 joint nodes themselves
    write_mmm_motion(d / "graph_mmm.xml", np.hstack([t, t, 1000 + t]), dofs={"LKsegment_joint": np.ones(3) * 0.1})
    return d, p.read_bytes(), model, (d / "mmm.xml").read_bytes()


@FUZZ
@given(data=st.data())
def test_mmm_motion_mutations(mmm_base, data):
    d, base, model, _ = mmm_base
    p = d / "m_mmm.xml"
    p.write_bytes(data.draw(mutated(base, XML_WORDS)))
    m = attempt("mmm motion mutated", read_mmm, p, model)
    if m is not None:
        check_motion(m)


@FUZZ
@given(data=st.data())
def test_mmm_model_mutations(mmm_base, data):
    d, _, _, model_xml = mmm_base
    p = d / "model_m.xml"
    p.write_bytes(data.draw(mutated(model_xml, XML_WORDS + ["<Child name='root_joint'/>", "<RobotNode name='x'>"])))
    model = attempt("mmm model mutated", MMMModel.load, p)
    if model is not None:
        m = attempt("mmm model mutated", read_mmm, d / "base_mmm.xml", model, name_in_message="base_mmm.xml")
        if m is not None:
            check_motion(m)


NODES = list(KIT_TO_MMM.values()) + ["extra_a", "extra_b"]


@st.composite
def model_graph(draw) -> str:
    """Random Child edges between the needed nodes (cycles, self-loops, two parents, unreachable nodes, unknown
    children), a random RootNode."""
    children = {n: draw(st.lists(st.sampled_from(NODES + ["unknown"]), max_size=3)) for n in NODES}
    if draw(st.booleans()):  # start from the real tree and add a few random edges: mostly valid, some cyclic
        names = list(KIT_TO_MMM.values())
        from kinetext.skeleton import PARENTS

        children = {n: [names[k] for k in range(21) if PARENTS[k] == i] for i, n in enumerate(names)}
        for _ in range(draw(st.integers(0, 2))):  # often back to the root or pelvis: a cycle
            children[draw(st.sampled_from(names))].append(draw(st.sampled_from(names[:2] * 5 + names)))
    root = draw(st.sampled_from(["root_joint", "root_joint", "BP" + "Segment_joint", "nonexistent"]))
    nodes = "".join(
        f"<RobotNode name='{n}'><Transform><Matrix4x4><row1 c1='1' c2='0' c3='0' c4='0'/>"
        "<row2 c1='0' c2='1' c3='0' c4='10'/><row3 c1='0' c2='0' c3='1' c4='0'/><row4 c1='0' c2='0' c3='0' c4='1'/>"
        "</Matrix4x4></Transform><Joint type='revolute'><axis x='1' y='0' z='0'/></Joint>"
        + "".join(f"<Child name='{c}'/>" for c in kids)
        + "</RobotNode>"
        for n, kids in children.items()
    )
    return f"<Robot RootNode='{root}'>{nodes}</Robot>"


@FUZZ
@given(xml=model_graph())
def test_mmm_model_graphs(mmm_base, xml):
    d = mmm_base[0]
    p = d / "graph.xml"
    p.write_text(xml)
    model = attempt("mmm model graph", MMMModel.load, p)
    if model is not None:
        motion = d / "graph_mmm.xml"
        m = attempt("mmm model graph", read_mmm, motion, model, name_in_message=motion.name)
        if m is not None:
            check_motion(m)


def test_mmm_cycle_and_unreachable_are_named(mmm_base, tmp_path):
    model_xml = mmm_base[3].decode()
    p = tmp_path / "cyc.xml"
    # a cycle (the left wrist back to the pelvis): before the check, read_mmm looped for ever, growing memory
    p.write_text(model_xml.replace("<RobotNode name='LW_dof'>", "<RobotNode name='LW_dof'><Child name='BP_dof'/>"))
    assert attempt("mmm model graph", MMMModel.load, p) is None
    with pytest.raises(MotionFormatError, match=r"cyc.xml: RobotNode 'BP_dof' is reached twice .* cycle"):
        MMMModel.load(p)
    # a second parent (before: a KeyError from forward kinematics)
    p.write_text(model_xml.replace("<RobotNode name='LF_dof'>", "<RobotNode name='LF_dof'><Child name='BP_dof'/>"))
    with pytest.raises(MotionFormatError, match=r"cyc.xml: RobotNode 'BP_dof' is reached twice .* two parents"):
        MMMModel.load(p)
    p.write_text(model_xml.replace("<Child name='BPSegment_joint'/>", ""))
    with pytest.raises(MotionFormatError, match=r"cyc.xml: nodes \['BPSegment_joint'.* are not below RootNode"):
        MMMModel.load(p)


BILLION_LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    + "".join(f'<!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">' for i in range(1, 10))
    + "]><MMM><Motion name='&lol9;'/></MMM>"
)
XML_ATTACKS = {
    "billion_laughs": (BILLION_LAUGHS, r"refused XML: EntitiesForbidden"),
    "quadratic": ('<!DOCTYPE m [<!ENTITY a "' + "a" * 100_000 + '">]><MMM>' + "&a;" * 1000 + "</MMM>",
                  r"refused XML: EntitiesForbidden"),
    "external_file": ('<!DOCTYPE m [<!ENTITY x SYSTEM "file:///etc/passwd">]><MMM><Motion name="&x;"/></MMM>',
                      r"refused XML: EntitiesForbidden"),
    "parameter_entity": ('<!DOCTYPE m [<!ENTITY % p SYSTEM "http://127.0.0.1:9/x.dtd"> %p;]><MMM/>',
                         r"refused XML|invalid XML"),
    "external_dtd": ('<!DOCTYPE MMM SYSTEM "file:///etc/passwd"><MMM/>', r"no <Motion> element|refused XML"),
    "deep_nesting": ("<MMM>" + "<a>" * 200_000 + "</a>" * 200_000 + "</MMM>", r"no <Motion> element"),
    "deep_unclosed": ("<MMM>" + "<a>" * 200_000, r"invalid XML \(no element found"),
    "bad_encoding": (b"<?xml version='1.0' encoding='utf-8'?><MMM name='\xff\xfe'/>", r"invalid XML \(not well-formed"),
    "utf16_bom": ("<MMM/>".encode("utf-16"), r"no <Motion> element"),
    "nul": (b"<MMM>\x00</MMM>", r"invalid XML"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(XML_ATTACKS))
def test_mmm_xml_attacks_refused(mmm_base, tmp_path, name):
    text, match = XML_ATTACKS[name]
    p = tmp_path / f"{name}_mmm.xml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    assert attempt("mmm xml attack", read_mmm, p, mmm_base[2]) is None
    with pytest.raises(MotionFormatError, match=match) as e:
        read_mmm(p, mmm_base[2])
    assert "root:" not in str(e.value)  # nothing of /etc/passwd
    # the model reader refuses the same way
    assert attempt("mmm xml attack", MMMModel.load, p) is None


def test_mmm_named_places(mmm_base, tmp_path):
    base = mmm_base[1].decode()
    p = tmp_path / "n_mmm.xml"
    cases = [
        (base.replace("<Timestep>0.0100</Timestep>", "<Timestep>0.0000</Timestep>"), r"frame 1: <Timestep> does not"),
        (base.replace("<Timestep>0.0100</Timestep>", "<Timestep>1e-9</Timestep>").replace("0.0200", "2e-9"),
         r"<Timestep>s give 1e\+09 fps"),
        (base.replace("<RootPosition>1.00000", "<RootPosition>nan", 1), r"frame 1: <RootPosition> has a non-finite"),
        (base.replace("<RootPosition>1.00000", "<RootPosition>1e308", 1).replace("1001.00000", "1e308"),
         r"frame 1: joint positions overflow"),
        (base.replace("<JointPosition>0.10000000", "<JointPosition>x", 1), r"frame 0: <JointPosition> has a non-num"),
        (base.replace("<Height>1.0</Height>", "<Height>" + "9" * 300 + "</Height>"), r"<Height> must be a height"),
        (base.replace("<Height>1.0</Height>", "<Height>" + "9" * 5000 + "</Height>"), r"<Height>: value is not fin"),
    ]  # fmt: skip
    for text, match in cases:
        p.write_text(text)
        with pytest.raises(MotionFormatError, match=match):
            read_mmm(p, mmm_base[2])
    with pytest.raises(MotionFormatError, match=r"nope_mmm.xml: file not found"):
        read_mmm(tmp_path / "nope_mmm.xml", mmm_base[2])


# ---- annotation JSON --------------------------------------------------------------------------------------------

JSON_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=30),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids, max_size=3),
    max_leaves=12,
)
SENTENCE = st.one_of(
    st.text(max_size=60),
    st.sampled_from(["A person walks.", "", "   ", "...", "\u200b", "\ud800 walks", "🙂🙂", "42", "x" * 1500]),
)


@FUZZ
@given(value=st.one_of(JSON_VALUE, st.lists(SENTENCE, max_size=5)), raw=st.data())
def test_annotation_json(tmp_path_factory, value, raw):
    p = tmp_path_factory.getbasetemp() / "a_annotations.json"
    text = json.dumps(value).encode()
    if raw.draw(st.booleans()):
        text = raw.draw(mutated(text, JSON_WORDS))
    p.write_bytes(text)
    sentences = attempt("annotations json", read_annotations, p)
    if sentences is not None:
        assert isinstance(sentences, list) and all(isinstance(s, str) and s.strip() for s in sentences)
    meta = attempt("meta json", read_meta, p)
    if meta is not None:
        assert isinstance(meta, dict)


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"[" * 100_000 + b"]" * 100_000, "nested too deeply"), (b"[" + b"1" * 5000 + b"]", "invalid JSON"),
     (b'["a \xff person"]', r"not UTF-8 text at byte 4"), (b'["walks", "\\ud800"]', r"sentence 1: .*surrogate"),
     (json.dumps(["x" * 10_000]).encode(), r"sentence 0: sentence is 10000 characters long"),
     (b'["walks",', r"line 1: invalid JSON"), (b'{"a": 1}', "expected a JSON list of sentences")],
)  # fmt: skip
def test_annotation_json_named(tmp_path, content, match):
    p = tmp_path / "00001_annotations.json"
    p.write_bytes(content)
    assert attempt("annotations json", read_annotations, p) is None
    with pytest.raises(MotionFormatError, match=match):
        read_annotations(p)


def test_annotation_documented_handling(tmp_path):
    p = tmp_path / "a.json"
    p.write_text(json.dumps(["  A person\u200b walks.\n", "...", "", "Une personne marche 🙂"]))
    assert read_annotations(p) == ["A person walks.", "Une personne marche 🙂"]


# ---- HumanML3D ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def h3d_root(tmp_path_factory):
    return write_h3d_folder(tmp_path_factory.mktemp("h3d") / "kit", n=3, frames=30)


TEXT_FIELD = st.one_of(st.text(max_size=20), st.sampled_from(SPECIAL), VALUE)


@FUZZ
@given(lines=st.lists(st.lists(TEXT_FIELD, min_size=1, max_size=6).map("#".join), max_size=4), data=st.data())
def test_h3d_texts(h3d_root, lines, data):
    p = h3d_root / "texts" / "000002.txt"
    text = "\n".join(lines).encode("utf-8", "surrogatepass")
    if data.draw(st.booleans()):
        text = data.draw(mutated(b"a man walks#a/DET#0.0#0.0\nhe turns#he#0.5#1.5\n", SPECIAL))
    p.write_bytes(text)
    texts = attempt("h3d texts", read_texts, p)
    if texts is not None:
        clips = attempt("h3d clips", h3d_clips, h3d_root, "000002", "train", name_in_message=str(h3d_root))
        if clips is not None:
            for c in clips:
                check_motion(c.motion)
                assert c.sentences and (c.segment is None or c.motion.frames >= 2)


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=True)
    return buf.getvalue()


def _array(dtype: str, shape: tuple, fill: float) -> np.ndarray:
    if dtype == "O":
        return np.full(shape, None, "O")
    with np.errstate(all="ignore"):
        return np.full(shape, fill).astype(dtype)


ARRAYS = st.builds(
    _array,
    st.sampled_from(["f2", "f4", "f8", "i4", "u1", "b1", "c8", "U3", "O", "V4"]),
    st.one_of(
        st.tuples(st.integers(0, 5), st.just(21), st.just(3)),
        st.tuples(st.integers(0, 5), st.sampled_from([63, 62])),
        st.lists(st.integers(0, 4), max_size=4).map(tuple),
    ),
    st.sampled_from([0.0, 1.0, 500.0, np.nan, np.inf, 1e300, -1e40, 3]),
)


@FUZZ
@given(array=ARRAYS, data=st.data())
def test_h3d_joints(h3d_root, array, data):
    p = h3d_root / "new_joints" / "fuzz.npy"
    with np.errstate(all="ignore"):
        raw = _npy_bytes(array)
    if data.draw(st.booleans()):
        raw = data.draw(mutated(raw, ["{'descr': '<f8', 'fortran_order': True, 'shape': (99999999999, 21, 3), }"]))
    p.write_bytes(raw)
    m = attempt("h3d joints npy", read_joints, p)
    if m is not None:
        check_motion(m)


class _Marker:
    def __reduce__(self):
        return (Path.touch, (Path(os.environ.get("KINETEXT_FUZZ_MARKER", "/nonexistent/marker")),))


def test_h3d_joints_never_unpickle(tmp_path, monkeypatch):
    marker = tmp_path / "executed"
    monkeypatch.setenv("KINETEXT_FUZZ_MARKER", str(marker))
    p = tmp_path / "evil.npy"
    p.write_bytes(_npy_bytes(np.array([_Marker()], dtype=object)))
    with pytest.raises(MotionFormatError, match=r"evil.npy: cannot read as a .npy array"):
        read_joints(p)
    p.write_bytes(pickle.dumps(_Marker()))
    with pytest.raises(MotionFormatError, match=r"evil.npy: cannot read as a .npy array"):
        read_joints(p)
    assert not marker.exists()
    np.savez(tmp_path / "z.npz", a=np.zeros((3, 21, 3)))
    with pytest.raises(MotionFormatError, match=r"z.npz: expected one .npy array, got a NpzFile"):
        read_joints(tmp_path / "z.npz")
    lie = _npy_bytes(np.zeros((2, 21, 3))).replace(b"(2, 21, 3)", b"(9, 21, 3)")  # more frames than the data
    (tmp_path / "lie.npy").write_bytes(lie)
    with pytest.raises(MotionFormatError, match=r"lie.npy: cannot read as a .npy array"):
        read_joints(tmp_path / "lie.npy")
    header = _npy_bytes(np.zeros((2, 21, 3), np.float32)).replace(b"(2, 21, 3)", b"(1000001, 21, 3)")
    header = header[: header.index(b"\n") + 1]
    with open(tmp_path / "big.npy", "wb") as f:  # a sparse file of 1,000,001 frames: read through a memory map
        f.write(header)
        f.truncate(len(header) + 1_000_001 * 63 * 4)
    assert attempt("h3d joints npy", read_joints, tmp_path / "big.npy") is None
    with pytest.raises(MotionFormatError, match=r"big.npy: 1000001 frames, at most 1000000"):
        read_joints(tmp_path / "big.npy")
    (tmp_path / "empty.npy").write_bytes(b"")
    with pytest.raises(MotionFormatError, match=r"empty.npy: cannot read"):
        read_joints(tmp_path / "empty.npy")


ID = st.one_of(st.text(max_size=12), st.sampled_from(["../../etc/passwd", "..", ".", "/abs", "a\\b", "000001"]))


@FUZZ
@given(files=st.dictionaries(st.sampled_from(["train.txt", "val.txt", "test.txt"]), st.lists(ID, max_size=4)))
def test_h3d_splits(tmp_path_factory, files):
    root = tmp_path_factory.getbasetemp() / "splits"
    root.mkdir(exist_ok=True)
    for name in ("train.txt", "val.txt", "test.txt"):
        (root / name).unlink(missing_ok=True)
    for name, ids in files.items():
        (root / name).write_text("\n".join(ids), encoding="utf-8", errors="surrogatepass")
    splits = attempt("h3d splits", read_splits, root, name_in_message=str(root))
    if splits is not None:
        for mid in splits:
            assert "/" not in mid and "\\" not in mid and mid.strip(".")
            assert attempt("h3d clips", h3d_clips, root, mid, "train", name_in_message=str(root)) is None


def test_h3d_named_places(h3d_root, tmp_path):
    t = tmp_path / "t.txt"
    for text, match in [
        ("a man walks#x#inf#1\n", r"t.txt: line 1: start/end must be finite seconds \(at most 80000\), got inf"),
        ("a man walks#x#0#1e308\n", r"t.txt: line 1: start/end must be finite seconds"),  # found by hypothesis
        ("ok#x#0#0\na man walks#x#2#1\n", r"t.txt: line 2: expected 0 <= start < end"),
        ("a man walks#x#-1#1\n", r"line 1: expected 0 <= start < end"),
        ("a man walks#x#a#1\n", r"line 1: start/end must be numbers, got 'a', '1'"),
        ("x" * 2000 + "#x#0#0\n", r"line 1: sentence is 2000 characters long"),
    ]:
        t.write_text(text)
        with pytest.raises(MotionFormatError, match=match):
            read_texts(t)
    t.write_bytes(b"a \xff man#x#0#0")
    with pytest.raises(MotionFormatError, match=r"t.txt: not UTF-8 text at byte 2"):
        read_texts(t)
    t.write_text("...#x#0#0\n\u200b#x#0#0\nA man walks.#x#nan#nan\n")
    assert [(x.sentence, x.whole) for x in read_texts(t)] == [("A man walks.", True)]
    (tmp_path / "train.txt").write_text("000001\n../../etc/passwd\n")
    with pytest.raises(MotionFormatError, match=r"train.txt: line 2: '../../etc/passwd' is not a motion id"):
        read_splits(tmp_path)
    with pytest.raises(MotionFormatError, match=r"'../x' is not a motion id"):
        h3d_clips(h3d_root, "../x", "train")


# ---- the large run --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_fuzz_large_run(tmp_path):
    """This module again with 2,000 examples per property (about 30,000 inputs; several minutes on 2 cores)."""
    env = dict(os.environ, KINETEXT_FUZZ_EXAMPLES="2000", KINETEXT_FUZZ_REPORT=str(tmp_path / "counts.json"))
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-m", "not slow", __file__],
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    assert r.returncode == 0, r.stdout[-3000:]
    counts = json.loads((tmp_path / "counts.json").read_text())
    assert sum(v["tried"] for v in counts.values()) > 20_000
