"""BVH reading: any channel order, any rotation order, any rig; vectorised forward kinematics.

The hierarchy parser is hand-written because the only PyPI BVH parsers (e.g. `bvh`) do no forward
kinematics and are per-frame Python; rotations use `scipy.spatial.transform.Rotation`.

Convention: a joint with position channels takes its local translation from them (replacing OFFSET), as
MotionBuilder and Blender do; a joint without them uses OFFSET. Rotation channels are intrinsic rotations
applied in the listed order (the BVH standard), i.e. R = R_c1 @ R_c2 @ R_c3.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kinetext.io.textfile import read_bytes_limited
from kinetext.motion.types import Motion, MotionFormatError, check_extent
from kinetext.skeleton import JOINT_NAMES

MAX_JOINTS = 1024
MAX_FRAMES = 2_000_000
MAX_BYTES = 512 * 2**20  # the largest Bandai file is 0.6 MB; refusing before reading bounds memory
MIN_FRAME_TIME, MAX_FRAME_TIME = 1e-4, 10.0  # 0.1 .. 10,000 fps
RIGS_DIR = Path(__file__).parent / "rigs"
_VALID_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}


@dataclass
class BVHJoint:
    name: str
    parent: int
    offset: np.ndarray  # (3,)
    channels: list[str]
    is_end_site: bool = False


@dataclass
class BVHData:
    """A parsed BVH file: hierarchy plus the raw channel matrix (frames, channels)."""

    joints: list[BVHJoint]
    frame_time: float
    motion: np.ndarray  # (frames, total_channels) float64
    path: str = ""

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    def index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(f"{self.path}: no joint named {name!r} (joints: {', '.join(self.names)})")

    def local_transforms(self) -> tuple[np.ndarray, Rotation]:
        """Per frame and joint: local translations (frames, joints, 3) and local rotations as one Rotation of
        frames * joints elements (frame-major). Joints sharing a rotation order are built in one scipy call."""
        n = self.motion.shape[0]
        nj = len(self.joints)
        local_t = np.empty((n, nj, 3))
        quat = np.zeros((n, nj, 4))
        quat[..., 3] = 1.0
        groups: dict[str, list[tuple[int, list[int]]]] = {}
        col = 0
        for i, joint in enumerate(self.joints):
            local_t[:, i] = joint.offset
            rot_axes = ""
            rot_cols = []
            for c, name in enumerate(joint.channels):
                if name.endswith("position"):
                    # position channels replace the offset on their axes
                    local_t[:, i, "XYZ".index(name[0])] = self.motion[:, col + c]
                else:
                    rot_axes += name[0]
                    rot_cols.append(col + c)
            col += len(joint.channels)
            if rot_axes:
                groups.setdefault(rot_axes, []).append((i, rot_cols))
        for axes, members in groups.items():
            idx = [i for i, _ in members]
            cols = np.array([c for _, c in members])  # (members, k)
            angles = self.motion[:, cols]  # (frames, members, k)
            quat[:, idx] = euler_to_quat(axes, angles)
        return local_t, Rotation.from_quat(quat.reshape(-1, 4))

    def global_transforms(self, fps: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: (frames, joints, 3, 3) global rotations and (frames, joints, 3) positions,
        in the file's units and axes. Vectorised over frames; the loop is over joints only.

        With `fps`, the motion is first resampled to that rate in joint space: every k-th frame when the rate
        ratio is a whole number, else local rotations slerped and translations interpolated linearly, so that
        bones stay rigid (interpolating positions would shorten fast-moving bones)."""
        from kinetext.motion.resample import integer_ratio, sample_points

        local_t, local_rot = self.local_transforms()
        n, nj = local_t.shape[:2]
        local_r = local_rot.as_matrix().reshape(n, nj, 3, 3)
        if fps is not None and abs(fps - self.fps) > 1e-9 * fps:
            k = integer_ratio(self.fps, fps)
            if k is not None:
                local_t, local_r = local_t[::k], local_r[::k]
            else:
                i0, i1, w = sample_points(n, self.fps, fps)
                local_t = local_t[i0] * (1 - w)[:, None, None] + local_t[i1] * w[:, None, None]
                q = local_rot.as_quat().reshape(n, nj, 4)
                local_r = Rotation.from_quat(_slerp(q[i0], q[i1], w).reshape(-1, 4)).as_matrix()
                local_r = local_r.reshape(len(i0), nj, 3, 3)
            n = local_t.shape[0]
        rot = np.empty((n, nj, 3, 3))
        pos = np.empty((n, nj, 3))
        for i, joint in enumerate(self.joints):
            if joint.parent < 0:
                rot[:, i] = local_r[:, i]
                pos[:, i] = local_t[:, i]
            else:
                prot = rot[:, joint.parent]
                rot[:, i] = prot @ local_r[:, i]
                pos[:, i] = pos[:, joint.parent] + np.einsum("nij,nj->ni", prot, local_t[:, i])
        return rot, pos


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions in scipy's (x, y, z, w) order."""
    x1, y1, z1, w1 = np.moveaxis(a, -1, 0)
    x2, y2, z2, w2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def euler_to_quat(axes: str, degrees: np.ndarray) -> np.ndarray:
    """Intrinsic rotations about `axes` (e.g. "ZXY", applied in that order: R = R_Z @ R_X @ R_Y) given as
    (..., len(axes)) angles in degrees -> (..., 4) quaternions (x, y, z, w). Same result as scipy's
    Rotation.from_euler(axes.upper(), ..., degrees=True), which is several times slower per rotation, and
    reading the whole Bandai set needs ~10 M of them (`benchmarks/bench_prepare.py` times that read)."""
    half = np.deg2rad(np.asarray(degrees, dtype=np.float64)) * 0.5
    q = None
    for k, ax in enumerate(axes.upper()):
        e = np.zeros(half.shape[:-1] + (4,))
        e[..., 3] = np.cos(half[..., k])
        e[..., "XYZ".index(ax)] = np.sin(half[..., k])
        q = e if q is None else _qmul(q, e)
    return q


def _slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (M, J, 4) with weights (M,): scipy's Slerp takes a single
    key sequence, this does all joints and frames at once."""
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    w = w[:, None, None]
    small = sin < 1e-6
    a = np.where(small, 1 - w, np.sin((1 - w) * theta) / np.where(small, 1.0, sin))
    b = np.where(small, w, np.sin(w * theta) / np.where(small, 1.0, sin))
    q = a * q0 + b * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _short(tok: str, n: int = 40) -> str:
    """repr of a token from a file, cut so that an error message stays one short line."""
    return repr(tok if len(tok) <= n else tok[:n] + "...")


def _tokens(path: str, text: str):
    for lineno, line in enumerate(text.splitlines(), start=1):
        for tok in line.split():
            yield lineno, tok


def parse_bvh(path: str | Path, max_frames: int = MAX_FRAMES) -> BVHData:
    """Parse a BVH file. Raises MotionFormatError naming the file, line and field on bad input."""
    path = str(path)
    raw = read_bytes_limited(path, "BVH file", MAX_BYTES)  # regular files only, at most MAX_BYTES
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MotionFormatError(f"{path}: not UTF-8 text at byte {e.start}") from None
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise MotionFormatError(f"{path}: no MOTION section")
    joints = parse_hierarchy(path, head)
    n_channels = sum(len(j.channels) for j in joints)
    frame_time, data = parse_motion(path, body, n_channels, max_frames, first_line=head.count("\n") + 1)
    return BVHData(joints=joints, frame_time=frame_time, motion=data, path=path)


class _HierarchyTokens:
    """The HIERARCHY section's tokens with their line numbers, read one at a time."""

    def __init__(self, path: str, head: str) -> None:
        self.path = path
        self.toks = list(_tokens(path, head))
        self.pos = 0

    def more(self) -> bool:
        return self.pos < len(self.toks)

    def need(self, what: str) -> tuple[int, str]:
        if self.pos >= len(self.toks):
            line = self.toks[-1][0] if self.toks else 1
            raise MotionFormatError(f"{self.path}: line {line}: unexpected end of HIERARCHY, expected {what}")
        self.pos += 1
        return self.toks[self.pos - 1]

    def number(self, what: str) -> float:
        line, tok = self.need(what)
        try:
            v = float(tok)
        except ValueError:
            raise MotionFormatError(f"{self.path}: line {line}: {what} must be a number, got {_short(tok)}") from None
        if not np.isfinite(v):
            raise MotionFormatError(f"{self.path}: line {line}: {what} is not finite ({_short(tok)})")
        return v

    def channels(self, line: int) -> list[str]:
        """The count and names after CHANNELS (on line `line`)."""
        n = self.number("CHANNELS count")
        if n != int(n) or not 0 <= n <= 6:
            raise MotionFormatError(f"{self.path}: line {line}: CHANNELS count must be 0..6, got {n}")
        chans = []
        for _ in range(int(n)):
            cl, c = self.need("a channel name")
            if c not in _VALID_CHANNELS:
                raise MotionFormatError(f"{self.path}: line {cl}: unknown channel {_short(c)}")
            chans.append(c)
        if len(set(chans)) != len(chans):
            raise MotionFormatError(f"{self.path}: line {line}: repeated channel in {chans}")
        return chans


def parse_hierarchy(path: str, head: str) -> list[BVHJoint]:
    """The joints of a BVH file's HIERARCHY section (the text before MOTION), parents before children; an End
    Site is a joint named after its parent + "_end". `path` names the file in errors."""
    toks = _HierarchyTokens(path, head)
    joints: list[BVHJoint] = []
    stack: list[int] = []  # the open joints, innermost last
    line, tok = toks.need("HIERARCHY")
    if tok != "HIERARCHY":
        raise MotionFormatError(f"{path}: line {line}: expected HIERARCHY, got {_short(tok)}")
    pending_parent = -1  # the joint a following '{' opens
    while toks.more():
        line, tok = toks.need("a joint")
        if tok in ("ROOT", "JOINT"):
            if tok == "ROOT" and (stack or joints) and stack:
                raise MotionFormatError(f"{path}: line {line}: ROOT inside another joint")
            _, name = toks.need("joint name")
            joints.append(BVHJoint(name, stack[-1] if stack else -1, np.zeros(3), []))
            pending_parent = len(joints) - 1
        elif tok == "End":
            _, site = toks.need("Site")
            if site != "Site":
                raise MotionFormatError(f"{path}: line {line}: expected 'End Site', got 'End' {_short(site)}")
            if not stack:
                raise MotionFormatError(f"{path}: line {line}: End Site outside a joint")
            parent_name = joints[stack[-1]].name
            joints.append(BVHJoint(f"{parent_name}_end", stack[-1], np.zeros(3), [], is_end_site=True))
            pending_parent = len(joints) - 1
        elif tok == "{":
            if pending_parent < 0:
                raise MotionFormatError(f"{path}: line {line}: '{{' without a joint")
            stack.append(pending_parent)
            pending_parent = -1
        elif tok == "}":
            if not stack:
                raise MotionFormatError(f"{path}: line {line}: unbalanced '}}'")
            stack.pop()
        elif tok == "OFFSET":
            if not stack:
                raise MotionFormatError(f"{path}: line {line}: OFFSET outside a joint")
            joints[stack[-1]].offset = np.array(
                [toks.number("OFFSET x"), toks.number("OFFSET y"), toks.number("OFFSET z")]
            )
        elif tok == "CHANNELS":
            if not stack:
                raise MotionFormatError(f"{path}: line {line}: CHANNELS outside a joint")
            joints[stack[-1]].channels = toks.channels(line)
        else:
            raise MotionFormatError(f"{path}: line {line}: unexpected token {_short(tok)} in HIERARCHY")
        if len(joints) > MAX_JOINTS:
            raise MotionFormatError(f"{path}: line {line}: more than {MAX_JOINTS} joints")
    if stack:
        raise MotionFormatError(f"{path}: HIERARCHY ends with {len(stack)} unclosed '{{'")
    if not joints:
        raise MotionFormatError(f"{path}: HIERARCHY has no joints")
    return joints


def parse_motion(
    path: str, body: str, n_channels: int, max_frames: int = MAX_FRAMES, first_line: int = 1
) -> tuple[float, np.ndarray]:
    """The MOTION section (the text after the word MOTION): its 'Frames:' and 'Frame Time:' lines and the
    (frames, n_channels) float64 values. `first_line` is the file line `body` starts on (for errors)."""
    lines = body.splitlines()
    n_frames, frame_time, i = _motion_header(path, lines, max_frames, first_line)
    rows = [ln for ln in lines[i:] if ln.strip()]
    if len(rows) < n_frames:
        raise MotionFormatError(f"{path}: header says {n_frames} frames but the file has {len(rows)}")
    return frame_time, _motion_values(path, rows[:n_frames], n_channels)


def _motion_header(path: str, lines: list[str], max_frames: int, first_line: int) -> tuple[int, float, int]:
    """'Frames:' and 'Frame Time:' (either order, blank lines skipped) -> (frames, frame time, index of the
    first line after them)."""
    meta: dict[str, str] = {}
    i = 0
    while i < len(lines) and len(meta) < 2:
        s = lines[i].strip()
        if s:
            key, _, val = s.partition(":")
            if key.strip() not in ("Frames", "Frame Time"):
                raise MotionFormatError(
                    f"{path}: line {first_line + i}: expected 'Frames:' and 'Frame Time:', got {_short(s)}"
                )
            meta[key.strip()] = val.strip()
        i += 1
    try:
        n_frames = int(meta.get("Frames", ""))
    except ValueError:
        raise MotionFormatError(f"{path}: 'Frames' must be an integer, got {_short(meta.get('Frames', ''))}") from None
    try:
        frame_time = float(meta.get("Frame Time", ""))
    except ValueError:
        raise MotionFormatError(
            f"{path}: 'Frame Time' must be a number, got {_short(meta.get('Frame Time', ''))}"
        ) from None
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise MotionFormatError(
            f"{path}: 'Frame Time' must be {MIN_FRAME_TIME:g}..{MAX_FRAME_TIME:g} s (0.1..10,000 fps), got {frame_time}"
        )
    if not 0 < n_frames <= max_frames:
        raise MotionFormatError(f"{path}: 'Frames' must be in 1..{max_frames}, got {n_frames}")
    return n_frames, frame_time, i


def _motion_values(path: str, rows: list[str], n_channels: int) -> np.ndarray:
    """The frames' rows of numbers -> (frames, n_channels); the first bad frame and token named on error."""
    with warnings.catch_warnings():
        # numpy's C text parser (much faster than float() per token, the bulk of reading a file) stops at a bad
        # token with a warning; the count check below then finds the exact frame and token.
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            data = np.fromstring(" ".join(rows), dtype=np.float64, sep=" ")
        except ValueError:  # raised instead of the warning when the very first token is not a number
            data = np.empty(0)
    # a row short of values and another with extra ones would still give the right total: count per row too
    widths = [len(row.split()) for row in rows]
    if data.size != len(rows) * n_channels or any(w != n_channels for w in widths):
        for k, row in enumerate(rows):
            for tok in row.split():
                try:
                    float(tok)
                except ValueError:
                    raise MotionFormatError(f"{path}: frame {k}: non-numeric value {_short(tok)}") from None
        for k, w in enumerate(widths):
            if w != n_channels:
                raise MotionFormatError(f"{path}: frame {k}: {w} values, the hierarchy declares {n_channels} channels")
        # float() reads a token numpy does not (e.g. "1_0")
        raise MotionFormatError(f"{path}: {data.size} numbers read for {len(rows)} frames x {n_channels} channels")
    data = data.reshape(len(rows), n_channels)
    if not np.isfinite(data).all():
        k = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise MotionFormatError(f"{path}: frame {k}: non-finite value")
    return data


@dataclass(frozen=True)
class RigMap:
    """A declarative map from a rig's joints onto the 21 canonical joints (see io/rigs/*.json).

    `joints` maps each canonical name to a source joint name, or to a virtual joint
    `{"from": SOURCE, "offset": [x, y, z]}`: a point fixed in SOURCE's local frame (file units), used for
    places a rig does not have (e.g. a toe tip when the end sites have zero length).
    `scale_to_mm` converts file units to mm; `up` names the file's up axis and `forward` its forward axis,
    both as signed axes like "+y" / "-z", so every rig ends y-up with the character facing +z.
    """

    name: str
    joints: dict
    scale_to_mm: float
    up: str = "+y"
    forward: str = "+z"

    @staticmethod
    def load(name_or_path: str | Path) -> RigMap:
        p = Path(name_or_path)
        if not p.suffix:
            p = RIGS_DIR / f"{name_or_path}.json"
        try:
            spec = json.loads(p.read_text())
        except FileNotFoundError:
            known = ", ".join(sorted(q.stem for q in RIGS_DIR.glob("*.json")))
            raise MotionFormatError(f"{p}: no such rig map (shipped: {known})") from None
        except json.JSONDecodeError as e:
            raise MotionFormatError(f"{p}: line {e.lineno}: invalid JSON ({e.msg})") from None
        for key in ("name", "joints", "scale_to_mm"):
            if key not in spec:
                raise MotionFormatError(f"{p}: rig map lacks field {key!r}")
        missing = [n for n in JOINT_NAMES if n not in spec["joints"]]
        if missing:
            raise MotionFormatError(f"{p}: field 'joints' lacks canonical joints {missing}")
        return RigMap(
            spec["name"], spec["joints"], float(spec["scale_to_mm"]), spec.get("up", "+y"), spec.get("forward", "+z")
        )

    def axes_matrix(self) -> np.ndarray:
        """Rotation taking file axes to kinetext axes (y-up, +z forward)."""

        def vec(s: str) -> np.ndarray:
            v = np.zeros(3)
            v["xyz".index(s[1])] = 1.0 if s[0] == "+" else -1.0
            return v

        up, fwd = vec(self.up), vec(self.forward)
        left = np.cross(up, fwd)
        # rows: where each kinetext axis (x=left, y=up, z=forward) lies in file coordinates
        return np.stack([left, up, fwd])


def bvh_to_motion(data: BVHData, rig: RigMap, fps: float | None = None) -> Motion:
    """Map a parsed BVH onto the canonical 21-joint skeleton: (frames, 21, 3) mm, y-up, at `fps` (default: the
    file's rate; resampled in joint space, see BVHData.global_transforms)."""
    rot, pos = data.global_transforms(fps)
    out = np.empty((pos.shape[0], len(JOINT_NAMES), 3))
    for k, name in enumerate(JOINT_NAMES):
        spec = rig.joints[name]
        if isinstance(spec, str):
            out[:, k] = pos[:, data.index(spec)]
        else:
            j = data.index(spec["from"])
            out[:, k] = pos[:, j] + np.einsum("nij,j->ni", rot[:, j], np.asarray(spec["offset"], float))
    out = (out @ rig.axes_matrix().T * rig.scale_to_mm).astype(np.float32)
    if not np.isfinite(out).all():
        k = int(np.argwhere(~np.isfinite(out))[0, 0])
        raise MotionFormatError(f"{data.path}: frame {k}: joint positions overflow (values too large)")
    check_extent(out, data.path)
    meta = {"rig": rig.name, "source_fps": data.fps}
    return Motion(out, fps=fps or data.fps, name=Path(data.path).stem, meta=meta)


def read_bvh(path: str | Path, rig: str | RigMap = "bandai", fps: float | None = None) -> Motion:
    """Read a BVH file and map it onto the canonical skeleton with the named rig map, optionally at `fps`."""
    rig_map = rig if isinstance(rig, RigMap) else RigMap.load(rig)
    data = parse_bvh(path)
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is refused by bvh_to_motion
            return bvh_to_motion(data, rig_map, fps)
    except KeyError as e:
        raise MotionFormatError(str(e.args[0])) from None
