"""BVH reading: any channel order, any rotation order, any rig; vectorised forward kinematics.

The hierarchy parser is hand-written because the only PyPI BVH parsers (e.g. `bvh`) do no forward
kinematics and are per-frame Python; rotations use `scipy.spatial.transform.Rotation`.

Convention: a joint with position channels takes its local translation from them (replacing OFFSET), as
MotionBuilder and Blender do; a joint without them uses OFFSET. Rotation channels are intrinsic rotations
applied in the listed order (the BVH standard), i.e. R = R_c1 @ R_c2 @ R_c3.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kinetext.io.motion import Motion, MotionFormatError
from kinetext.skeleton import JOINT_NAMES

MAX_JOINTS = 1024
MAX_FRAMES = 2_000_000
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

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: (frames, joints, 3, 3) global rotations and (frames, joints, 3) positions,
        in the file's units and axes. Vectorised over frames; the loop is over joints only."""
        n = self.motion.shape[0]
        nj = len(self.joints)
        rot = np.empty((n, nj, 3, 3))
        pos = np.empty((n, nj, 3))
        col = 0
        for i, joint in enumerate(self.joints):
            k = len(joint.channels)
            ch = self.motion[:, col : col + k]
            col += k
            local_t = np.broadcast_to(joint.offset, (n, 3)).copy()
            rot_axes = ""
            rot_cols = []
            for c, name in enumerate(joint.channels):
                if name.endswith("position"):
                    local_t[:, "XYZ".index(name[0])] = ch[:, c]
                else:
                    rot_axes += name[0]
                    rot_cols.append(c)
            # positions replace the offset only when all three are given; partial sets replace their axes
            if rot_axes:
                local_r = Rotation.from_euler(rot_axes, ch[:, rot_cols], degrees=True).as_matrix()
            else:
                local_r = np.broadcast_to(np.eye(3), (n, 3, 3))
            if joint.parent < 0:
                rot[:, i] = local_r
                pos[:, i] = local_t
            else:
                prot = rot[:, joint.parent]
                rot[:, i] = prot @ local_r
                pos[:, i] = pos[:, joint.parent] + np.einsum("nij,nj->ni", prot, local_t)
        return rot, pos


def _tokens(path: str, text: str):
    for lineno, line in enumerate(text.splitlines(), start=1):
        for tok in line.split():
            yield lineno, tok


def parse_bvh(path: str | Path, max_frames: int = MAX_FRAMES) -> BVHData:
    """Parse a BVH file. Raises MotionFormatError naming the file, line and field on bad input."""
    path = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read BVH file ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MotionFormatError(f"{path}: not UTF-8 text at byte {e.start}") from None
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise MotionFormatError(f"{path}: no MOTION section")
    joints: list[BVHJoint] = []
    stack: list[int] = []
    toks = list(_tokens(path, head))
    pos = 0

    def need(what: str) -> tuple[int, str]:
        nonlocal pos
        if pos >= len(toks):
            line = toks[-1][0] if toks else 1
            raise MotionFormatError(f"{path}: line {line}: unexpected end of HIERARCHY, expected {what}")
        pos += 1
        return toks[pos - 1]

    def number(what: str) -> float:
        line, tok = need(what)
        try:
            v = float(tok)
        except ValueError:
            raise MotionFormatError(f"{path}: line {line}: {what} must be a number, got {tok!r}") from None
        if not np.isfinite(v):
            raise MotionFormatError(f"{path}: line {line}: {what} is not finite ({tok})")
        return v

    line, tok = need("HIERARCHY")
    if tok != "HIERARCHY":
        raise MotionFormatError(f"{path}: line {line}: expected HIERARCHY, got {tok!r}")
    pending_parent = -1
    while pos < len(toks):
        line, tok = need("a joint")
        if tok in ("ROOT", "JOINT"):
            if tok == "ROOT" and (stack or joints) and stack:
                raise MotionFormatError(f"{path}: line {line}: ROOT inside another joint")
            _, name = need("joint name")
            joints.append(BVHJoint(name, stack[-1] if stack else -1, np.zeros(3), []))
            pending_parent = len(joints) - 1
        elif tok == "End":
            _, site = need("Site")
            if site != "Site":
                raise MotionFormatError(f"{path}: line {line}: expected 'End Site', got 'End {site}'")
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
            joints[stack[-1]].offset = np.array([number("OFFSET x"), number("OFFSET y"), number("OFFSET z")])
        elif tok == "CHANNELS":
            if not stack:
                raise MotionFormatError(f"{path}: line {line}: CHANNELS outside a joint")
            n = number("CHANNELS count")
            if n != int(n) or not 0 <= n <= 6:
                raise MotionFormatError(f"{path}: line {line}: CHANNELS count must be 0..6, got {n}")
            chans = []
            for _ in range(int(n)):
                cl, c = need("a channel name")
                if c not in _VALID_CHANNELS:
                    raise MotionFormatError(f"{path}: line {cl}: unknown channel {c!r}")
                chans.append(c)
            if len(set(chans)) != len(chans):
                raise MotionFormatError(f"{path}: line {line}: repeated channel in {chans}")
            joints[stack[-1]].channels = chans
        else:
            raise MotionFormatError(f"{path}: line {line}: unexpected token {tok!r} in HIERARCHY")
        if len(joints) > MAX_JOINTS:
            raise MotionFormatError(f"{path}: line {line}: more than {MAX_JOINTS} joints")
    if stack:
        raise MotionFormatError(f"{path}: HIERARCHY ends with {len(stack)} unclosed '{{'")
    if not joints:
        raise MotionFormatError(f"{path}: HIERARCHY has no joints")

    head_lines = head.count("\n") + 1
    lines = body.splitlines()
    meta: dict[str, str] = {}
    i = 0
    while i < len(lines) and len(meta) < 2:
        s = lines[i].strip()
        if s:
            key, _, val = s.partition(":")
            if key.strip() not in ("Frames", "Frame Time"):
                raise MotionFormatError(f"{path}: line {head_lines + i}: expected 'Frames:' and 'Frame Time:'")
            meta[key.strip()] = val.strip()
        i += 1
    try:
        n_frames = int(meta.get("Frames", ""))
    except ValueError:
        raise MotionFormatError(f"{path}: 'Frames' must be an integer, got {meta.get('Frames')!r}") from None
    try:
        frame_time = float(meta.get("Frame Time", ""))
    except ValueError:
        raise MotionFormatError(f"{path}: 'Frame Time' must be a number, got {meta.get('Frame Time')!r}") from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise MotionFormatError(f"{path}: 'Frame Time' must be positive, got {frame_time}")
    if not 0 < n_frames <= max_frames:
        raise MotionFormatError(f"{path}: 'Frames' must be in 1..{max_frames}, got {n_frames}")
    n_ch = sum(len(j.channels) for j in joints)
    rows = [ln for ln in lines[i:] if ln.strip()]
    if len(rows) < n_frames:
        raise MotionFormatError(f"{path}: header says {n_frames} frames but the file has {len(rows)}")
    try:
        data = np.array(" ".join(rows[:n_frames]).split(), dtype=np.float64)
    except ValueError:
        for k, row in enumerate(rows[:n_frames]):
            for tok in row.split():
                try:
                    float(tok)
                except ValueError:
                    raise MotionFormatError(f"{path}: frame {k}: non-numeric value {tok!r}") from None
        raise
    if data.size != n_frames * n_ch:
        for k, row in enumerate(rows[:n_frames]):
            if len(row.split()) != n_ch:
                raise MotionFormatError(
                    f"{path}: frame {k}: {len(row.split())} values, the hierarchy declares {n_ch} channels"
                )
        raise MotionFormatError(f"{path}: {data.size} values for {n_frames} frames x {n_ch} channels")
    data = data.reshape(n_frames, n_ch)
    if not np.isfinite(data).all():
        k = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise MotionFormatError(f"{path}: frame {k}: non-finite value")
    return BVHData(joints=joints, frame_time=frame_time, motion=data, path=path)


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


def bvh_to_motion(data: BVHData, rig: RigMap) -> Motion:
    """Map a parsed BVH onto the canonical 21-joint skeleton: (frames, 21, 3) mm, y-up."""
    rot, pos = data.global_transforms()
    out = np.empty((pos.shape[0], len(JOINT_NAMES), 3))
    for k, name in enumerate(JOINT_NAMES):
        spec = rig.joints[name]
        if isinstance(spec, str):
            out[:, k] = pos[:, data.index(spec)]
        else:
            j = data.index(spec["from"])
            out[:, k] = pos[:, j] + np.einsum("nij,j->ni", rot[:, j], np.asarray(spec["offset"], float))
    out = out @ rig.axes_matrix().T * rig.scale_to_mm
    return Motion(out.astype(np.float32), fps=data.fps, name=Path(data.path).stem, meta={"rig": rig.name})


def read_bvh(path: str | Path, rig: str | RigMap = "bandai") -> Motion:
    """Read a BVH file and map it onto the canonical skeleton with the named rig map."""
    rig_map = rig if isinstance(rig, RigMap) else RigMap.load(rig)
    data = parse_bvh(path)
    try:
        return bvh_to_motion(data, rig_map)
    except KeyError as e:
        raise MotionFormatError(str(e.args[0])) from None
