"""KIT-ML raw motions (`NNNNN_mmm.xml` + `NNNNN_annotations.json`, optional `NNNNN_meta.json`).

Forward kinematics on the MMM reference model (`mmm.xml`, segment translations in mm for a body of height 1),
scaled by the subject height in the motion's `<ModelProcessorConfig>`, so that bones and the root translation
(already at subject scale, mm) agree. Written by hand because no maintained PyPI package reads MMM files;
XML is parsed with defusedxml, rotations use scipy.

Conventions (Simox/MMM): a node's global pose is parent_pose @ Transform @ R(axis, angle); revolute DOFs
not listed in the motion's `<JointOrder>` stay at 0; prismatic and fixed nodes contribute only their Transform.
`<RootRotation>` (roll, pitch, yaw) is R = Rz(yaw) @ Ry(pitch) @ Rx(roll). MMM is z-up with +x the body's
right and +y its forward; kinetext is y-up with +x the left and +z forward: (x, y, z)_kit = (-x, z, y)_mmm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import defusedxml.ElementTree as ET
import numpy as np
from defusedxml import DefusedXmlException
from scipy.spatial.transform import Rotation

from kinetext.io.textfile import read_bytes_limited, read_utf8
from kinetext.motion.types import Motion, MotionFormatError, check_extent
from kinetext.skeleton import JOINT_NAMES
from kinetext.text.words import EmptySentenceError, validate_sentence

MAX_BYTES = 256 * 2**20  # KIT-ML motions are under 10 MB; refusing larger files before parsing bounds memory
MAX_JSON_BYTES = 16 * 2**20
MIN_FPS, MAX_FPS = 1.0, 10_000.0

# canonical joint -> the MMM model node whose origin is that joint
KIT_TO_MMM: dict[str, str] = {
    "root": "root_joint",
    "BP": "BPSegment_joint",
    "BT": "BTSegment_joint",
    "BLN": "BLNsegment_joint",
    "BUN": "BUNsegment_joint",
    "LS": "LSsegment_joint",
    "LE": "LEsegment_joint",
    "LW": "LWsegment_joint",
    "RS": "RSsegment_joint",
    "RE": "REsegment_joint",
    "RW": "RWsegment_joint",
    "LH": "LHsegment_joint",
    "LK": "LKsegment_joint",
    "LA": "LAsegment_joint",
    "LMrot": "LMrot_joint",
    "LF": "LFx_joint",
    "RH": "RHsegment_joint",
    "RK": "RKsegment_joint",
    "RA": "RAsegment_joint",
    "RMrot": "RMrot_joint",
    "RF": "RFx_joint",
}
MMM_TO_KIT_AXES = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # rows: kit x, y, z in MMM axes


@dataclass
class MMMNode:
    name: str
    transform: np.ndarray  # (4, 4), translation in mm for a body of height 1
    axis: np.ndarray | None  # unit rotation axis of a revolute DOF, else None
    children: list[str]


@dataclass
class MMMModel:
    nodes: dict[str, MMMNode]
    root: str
    path: str = ""

    @staticmethod
    def load(path: str | Path) -> MMMModel:
        path = str(path)
        root = _parse_xml(path, "MMM reference model")
        nodes: dict[str, MMMNode] = {}
        for el in root.iter("RobotNode"):
            name = el.get("name")
            if not name:
                raise MotionFormatError(f"{path}: a RobotNode lacks its 'name'")
            t = np.eye(4)
            tr = el.find("Transform")
            if tr is not None:
                t = _matrix(tr, f"{path}: RobotNode {name!r}")
            axis = None
            joint = el.find("Joint")
            if joint is not None and joint.get("type") == "revolute":
                ax = joint.find("axis")
                if ax is None:
                    raise MotionFormatError(f"{path}: revolute RobotNode {name!r} lacks <axis>")
                a = np.array([_num(ax.get(k), f"{path}: RobotNode {name!r} axis {k}") for k in "xyz"])
                if np.linalg.norm(a) == 0:
                    raise MotionFormatError(f"{path}: RobotNode {name!r} has a zero rotation axis")
                axis = a / np.linalg.norm(a)
            children = [c.get("name", "") for c in el.findall("Child")]
            nodes[name] = MMMNode(name, t, axis, children)
        root_name = root.get("RootNode", "")
        if root_name not in nodes:
            raise MotionFormatError(f"{path}: RootNode {root_name!r} is not a RobotNode")
        for n in nodes.values():
            for c in n.children:
                if c not in nodes:
                    raise MotionFormatError(f"{path}: RobotNode {n.name!r} has unknown child {c!r}")
        missing = [v for v in KIT_TO_MMM.values() if v not in nodes]
        if missing:
            raise MotionFormatError(f"{path}: model lacks nodes {missing} needed for the 21 KIT joints")
        # the nodes must form a tree below the root: no cycles, no node with two parents
        seen = {root_name}
        stack = [root_name]
        while stack:
            n = stack.pop()
            for c in nodes[n].children:
                if c in seen:
                    raise MotionFormatError(
                        f"{path}: RobotNode {c!r} is reached twice (child of {n!r}): the hierarchy has a cycle "
                        "or a node with two parents"
                    )
                seen.add(c)
                stack.append(c)
        unreachable = [v for v in KIT_TO_MMM.values() if v not in seen]
        if unreachable:
            raise MotionFormatError(f"{path}: nodes {unreachable} are not below RootNode {root_name!r}")
        return MMMModel(nodes, root_name, path)

    def chain(self, targets: list[str]) -> list[tuple[str, str | None]]:
        """(node, parent) in depth-first chain order, restricted to the ancestors of `targets`."""
        parent: dict[str, str | None] = {self.root: None}
        order: list[str] = []
        stack = [self.root]
        while stack:
            n = stack.pop()
            order.append(n)
            for c in reversed(self.nodes[n].children):
                parent[c] = n
                stack.append(c)
        needed: set[str] = set()
        for t in targets:
            x: str | None = t
            while x is not None and x not in needed:
                needed.add(x)
                x = parent[x]
        return [(n, parent[n]) for n in order if n in needed]


def _parse_xml(path: str, what: str):
    """The root element of an untrusted XML file; entity declarations, external references and files over
    MAX_BYTES are refused (defusedxml), every failure is one MotionFormatError naming the file."""
    try:
        return ET.fromstring(read_bytes_limited(path, what, MAX_BYTES))  # regular files only, at most MAX_BYTES
    except FileNotFoundError:
        raise MotionFormatError(f"{path}: {what} not found") from None
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    except ET.ParseError as e:
        raise MotionFormatError(f"{path}: invalid XML ({e})") from None
    except DefusedXmlException as e:
        raise MotionFormatError(
            f"{path}: refused XML: {e} (entities and external references are not allowed)"
        ) from None


def _num(s: str | None, where: str) -> float:
    try:
        v = float(s)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise MotionFormatError(f"{where}: expected a number, got {_short(s)}") from None
    if not np.isfinite(v):
        raise MotionFormatError(f"{where}: value is not finite ({_short(s)})")
    return v


def _matrix(transform_el, where: str) -> np.ndarray:
    m = transform_el.find("Matrix4x4")
    if m is None:
        raise MotionFormatError(f"{where}: <Transform> lacks <Matrix4x4>")
    out = np.eye(4)
    for i in range(4):
        row = m.find(f"row{i + 1}")
        if row is None:
            raise MotionFormatError(f"{where}: <Matrix4x4> lacks row{i + 1}")
        out[i] = [_num(row.get(f"c{j + 1}"), f"{where} row{i + 1} c{j + 1}") for j in range(4)]
    units = m.get("units", "mm")
    if units == "m":
        out[:3, 3] *= 1000.0
    elif units != "mm":
        raise MotionFormatError(f"{where}: unknown Matrix4x4 units {_short(units)} (expected mm or m)")
    return out


def _short(s: object, n: int = 40) -> str:
    return repr(s if not isinstance(s, str) or len(s) <= n else s[:n] + "...")


def _floats(el, field: str, n: int, where: str) -> np.ndarray:
    x = el.find(field)
    if x is None or x.text is None:
        raise MotionFormatError(f"{where}: lacks <{field}>")
    try:
        v = np.array(x.text.split(), dtype=np.float64)
    except ValueError:
        raise MotionFormatError(f"{where}: <{field}> has a non-numeric value") from None
    if v.size != n:
        raise MotionFormatError(f"{where}: <{field}> has {v.size} values, expected {n}")
    if not np.isfinite(v).all():
        raise MotionFormatError(f"{where}: <{field}> has a non-finite value")
    return v


@dataclass
class MMMMotion:
    """The raw content of an MMM motion file."""

    joint_order: list[str]
    timesteps: np.ndarray  # (T,) s
    root_position: np.ndarray  # (T, 3) mm, subject scale, z-up
    root_rotation: np.ndarray  # (T, 3) rad (roll, pitch, yaw)
    joint_position: np.ndarray  # (T, D) rad, in joint_order
    height: float  # subject height in m
    name: str = ""
    path: str = ""

    @property
    def fps(self) -> float:
        if len(self.timesteps) < 2:
            return 100.0
        return float(1.0 / np.median(np.diff(self.timesteps)))


def parse_mmm_motion(path: str | Path) -> MMMMotion:
    """Parse a KIT-ML `*_mmm.xml` motion (the first <Motion>). Errors name the file, frame and field."""
    path = str(path)
    root = _parse_xml(path, "file")
    motion = root.find("Motion")
    if motion is None:
        raise MotionFormatError(f"{path}: no <Motion> element")
    height_el = motion.find("ModelProcessorConfig/Height")
    if height_el is None:
        raise MotionFormatError(f"{path}: lacks <ModelProcessorConfig><Height> (the subject height)")
    height = _num(height_el.text, f"{path}: <Height>")
    if not 0.5 <= height <= 2.5:
        raise MotionFormatError(f"{path}: <Height> must be a height in metres (0.5..2.5), got {height}")
    order_el = motion.find("JointOrder")
    if order_el is None:
        raise MotionFormatError(f"{path}: lacks <JointOrder>")
    order = [j.get("name", "") for j in order_el.findall("Joint")]
    frames = motion.findall("MotionFrames/MotionFrame")
    if not frames:
        raise MotionFormatError(f"{path}: no <MotionFrame>")
    d = len(order)
    ts = np.empty(len(frames))
    rp = np.empty((len(frames), 3))
    rr = np.empty((len(frames), 3))
    jp = np.empty((len(frames), d))
    for k, f in enumerate(frames):
        where = f"{path}: frame {k}"
        ts[k] = _floats(f, "Timestep", 1, where)[0]
        rp[k] = _floats(f, "RootPosition", 3, where)
        rr[k] = _floats(f, "RootRotation", 3, where)
        jp[k] = _floats(f, "JointPosition", d, where) if d else []
    if len(ts) > 1 and not np.all(np.diff(ts) > 0):
        k = int(np.argmax(np.diff(ts) <= 0)) + 1
        raise MotionFormatError(f"{path}: frame {k}: <Timestep> does not increase")
    if len(ts) > 1:
        fps = 1.0 / np.median(np.diff(ts))
        if not MIN_FPS <= fps <= MAX_FPS:
            raise MotionFormatError(f"{path}: <Timestep>s give {fps:g} fps, expected {MIN_FPS:g}..{MAX_FPS:g}")
    return MMMMotion(order, ts, rp, rr, jp, height, motion.get("name", ""), path)


def mmm_forward_kinematics(model: MMMModel, motion: MMMMotion) -> np.ndarray:
    """(T, 21, 3) positions in mm, MMM axes (z-up), body scaled by the subject height. Vectorised over frames."""
    col = {name: i for i, name in enumerate(motion.joint_order)}
    unknown = [n for n in motion.joint_order if n not in model.nodes]
    if unknown:
        raise MotionFormatError(f"{motion.path}: <JointOrder> names joints the model lacks: {unknown}")
    n = len(motion.timesteps)
    world = np.zeros((n, 4, 4))
    world[:, :3, :3] = Rotation.from_euler("xyz", motion.root_rotation).as_matrix()
    world[:, :3, 3] = motion.root_position
    world[:, 3, 3] = 1.0
    targets = [KIT_TO_MMM[j] for j in JOINT_NAMES]
    pose: dict[str, np.ndarray] = {}
    for name, parent in model.chain(targets):
        node = model.nodes[name]
        t = node.transform.copy()
        t[:3, 3] *= motion.height
        g = (world if parent is None else pose[parent]) @ t
        if node.axis is not None and name in col:
            r = np.zeros((n, 4, 4))
            r[:, :3, :3] = Rotation.from_rotvec(motion.joint_position[:, col[name], None] * node.axis).as_matrix()
            r[:, 3, 3] = 1.0
            g = g @ r
        pose[name] = g
    return np.stack([pose[t][:, :3, 3] for t in targets], axis=1)


def read_mmm(path: str | Path, model: MMMModel | str | Path) -> Motion:
    """Read a KIT-ML motion onto the canonical skeleton: (T, 21, 3) mm, y-up, at the file's rate (100 Hz)."""
    m = model if isinstance(model, MMMModel) else MMMModel.load(model)
    raw = parse_mmm_motion(path)
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is refused just below
        pos = (mmm_forward_kinematics(m, raw) @ MMM_TO_KIT_AXES.T).astype(np.float32)
    if not np.isfinite(pos).all():
        k = int(np.argwhere(~np.isfinite(pos))[0, 0])
        raise MotionFormatError(f"{path}: frame {k}: joint positions overflow (values too large)")
    check_extent(pos, path)
    name = Path(path).name.removesuffix("_mmm.xml").removesuffix(".xml")
    return Motion(pos, fps=raw.fps, name=name, meta={"height_m": raw.height, "subject": raw.name})


def _read_json(path: Path, what: str):
    """Parse an untrusted JSON file: every failure (unreadable, not UTF-8, invalid, too deep, too large) is one
    MotionFormatError naming the file and, where known, the line."""
    text = read_utf8(path, what, MAX_JSON_BYTES)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise MotionFormatError(f"{path}: line {e.lineno}: invalid JSON ({e.msg})") from None
    except RecursionError:
        raise MotionFormatError(f"{path}: JSON nested too deeply") from None
    except ValueError as e:  # e.g. an integer of more than 4,300 digits
        raise MotionFormatError(f"{path}: invalid JSON ({str(e).splitlines()[0]})") from None


def read_annotations(path: str | Path) -> list[str]:
    """`NNNNN_annotations.json`: a JSON list of sentences (possibly empty), cleaned by
    `kinetext.text.words.validate_sentence`. Sentences without words (blank, punctuation only) are dropped; any
    other sentence it refuses (too long, no letters, not text) is a MotionFormatError naming the file and index."""
    path = Path(path)
    data = _read_json(path, "annotations file")
    if not isinstance(data, list) or not all(isinstance(s, str) for s in data):
        raise MotionFormatError(f"{path}: expected a JSON list of sentences")
    out = []
    for i, s in enumerate(data):
        try:
            out.append(validate_sentence(s))
        except EmptySentenceError:
            continue
        except ValueError as e:
            raise MotionFormatError(f"{path}: sentence {i}: {e}") from None
    return out


def read_meta(path: str | Path) -> dict:
    """`NNNNN_meta.json` (optional): returned as a dict; {} when the file is absent."""
    p = Path(path)
    if not p.exists():
        return {}
    data = _read_json(p, "meta file")
    if not isinstance(data, dict):
        raise MotionFormatError(f"{p}: expected a JSON object")
    return data
