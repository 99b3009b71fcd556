"""Writers of small synthetic source folders with known answers: BVH files, MMM models and motions, HumanML3D
folders; and small subsets of the real Bandai folders. Shared by test_bvh, test_mmm, test_humanml3d, test_prepare
and test_cmu."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from synthetic_motion import t_pose, walking_turning

from kinetext.io.mmm import KIT_TO_MMM
from kinetext.skeleton import JOINT_NAMES, PARENTS

# ---- BVH --------------------------------------------------------------------------------------------------------


def bvh_text(joints: list[dict], frames: np.ndarray, frame_time: float = 1 / 30) -> str:
    """joints: [{"name", "parent" (index or -1), "offset", "channels", "end" (offset of an End Site or None)}]."""
    children: dict[int, list[int]] = {}
    for i, j in enumerate(joints):
        children.setdefault(j["parent"], []).append(i)
    out = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        j = joints[i]
        pad = "  " * depth
        out.append(f"{pad}{'ROOT' if j['parent'] < 0 else 'JOINT'} {j['name']}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in j['offset'])}")
        out.append(f"{pad}  CHANNELS {len(j['channels'])} {' '.join(j['channels'])}")
        for c in children.get(i, []):
            emit(c, depth + 1)
        if j.get("end") is not None:
            end = " ".join(map(str, j["end"]))
            out.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {end}", pad + "  }"])
        out.append(pad + "}")

    emit(children[-1][0], 0)
    out += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time:.8f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in np.atleast_2d(frames)]
    return "\n".join(out) + "\n"


def write_kit_bvh(path: Path, up: str = "+y", forward: str = "+z", frames: int = 3) -> tuple[Path, np.ndarray]:
    """A BVH of the 21 KIT joints in the T-pose (cm), translated along the file's forward axis, with a rig map
    whose axes are `up` / `forward`. Returns (rig map path, expected kinetext positions (frames, 21, 3) mm)."""
    from kinetext.io.bvh import RigMap

    rig = RigMap("synthetic", {n: n for n in JOINT_NAMES}, 10.0, up, forward)
    a = rig.axes_matrix()  # rows: kinetext axes in file coordinates; file = a.T @ kit
    pose = t_pose()
    joints = []
    for i, name in enumerate(JOINT_NAMES):
        off = pose[i] - (pose[PARENTS[i]] if PARENTS[i] >= 0 else 0)
        ch = ["Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation"] if i == 0 else []
        joints.append({"name": name, "parent": PARENTS[i], "offset": (a.T @ off) / 10.0, "channels": ch, "end": None})
    step = np.array([0.0, 0.0, 50.0])  # 50 mm forward per frame, in kinetext axes
    rows = np.zeros((frames, 6))
    expected = np.zeros((frames, 21, 3))
    for t in range(frames):
        rows[t, :3] = a.T @ (pose[0] + t * step) / 10.0
        expected[t] = pose + t * step
    path.write_text(bvh_text(joints, rows))
    rig_path = path.with_suffix(".rig.json")
    rig_path.write_text(json.dumps({"name": "synthetic", "joints": rig.joints, "scale_to_mm": 10.0, "up": up,
                                    "forward": forward}))  # fmt: skip
    return rig_path, expected


# ---- MMM --------------------------------------------------------------------------------------------------------

# offsets (MMM axes: x = right, y = forward, z = up; mm for a body of height 1) of each canonical joint from its parent
MMM_OFFSETS: dict[str, tuple[float, float, float]] = {
    "root": (0, 0, 0), "BP": (0, 0, 60), "BT": (0, 0, 110), "BLN": (0, 0, 110), "BUN": (0, 0, 60),
    "LS": (-100, 0, -20), "LE": (0, 0, -170), "LW": (0, 0, -140), "RS": (100, 0, -20), "RE": (0, 0, -170),
    "RW": (0, 0, -140), "LH": (-50, 0, 0), "LK": (0, 0, -245), "LA": (0, 0, -246), "LMrot": (0, 80, -30),
    "LF": (0, 50, 0), "RH": (50, 0, 0), "RK": (0, 0, -245), "RA": (0, 0, -246), "RMrot": (0, 80, -30),
    "RF": (0, 50, 0),
}  # fmt: skip


def _matrix(t) -> str:
    rows = [[1, 0, 0, t[0]], [0, 1, 0, t[1]], [0, 0, 1, t[2]], [0, 0, 0, 1]]
    cells = "".join(
        f"<row{i + 1} " + " ".join(f"c{j + 1}='{v}'" for j, v in enumerate(r)) + "/>" for i, r in enumerate(rows)
    )
    return f"<Transform><Matrix4x4 units='mm'>{cells}</Matrix4x4></Transform>"


def write_mmm_model(path: Path) -> Path:
    """An MMM-style model: each canonical joint is a segment node (Transform = its offset) followed by one
    revolute DOF node `<J>_dof` about the MMM x axis (to the right), whose children are the next segments."""
    nodes = []
    for i, name in enumerate(JOINT_NAMES):
        seg = KIT_TO_MMM[name]
        kids = [KIT_TO_MMM[JOINT_NAMES[k]] for k in range(21) if PARENTS[k] == i]
        transform = _matrix(MMM_OFFSETS[name]) if i else ""
        nodes.append(
            f"<RobotNode name='{seg}'>{transform}<Joint type='prismatic'/><Child name='{name}_dof'/></RobotNode>"
        )
        child_xml = "".join(f"<Child name='{k}'/>" for k in kids)
        nodes.append(
            f"<RobotNode name='{name}_dof'><Joint type='revolute'><axis x='1' y='0' z='0'/></Joint>"
            f"{child_xml}</RobotNode>"
        )
    path.write_text(f"<?xml version='1.0'?><Robot RootNode='root_joint'>{''.join(nodes)}</Robot>")
    return path


def write_mmm_motion(
    path: Path,
    root_positions: np.ndarray,
    root_rotations: np.ndarray | None = None,
    dofs: dict[str, np.ndarray] | None = None,
    height: float = 1.0,
    fps: float = 100.0,
) -> Path:
    n = len(root_positions)
    rr = np.zeros((n, 3)) if root_rotations is None else root_rotations
    dofs = dofs or {"LK_dof": np.zeros(n)}
    names = list(dofs)
    frames = []
    for t in range(n):
        jp = " ".join(f"{dofs[k][t]:.8f}" for k in names)
        frames.append(
            f"<MotionFrame><Timestep>{t / fps:.4f}</Timestep>"
            f"<RootPosition>{' '.join(f'{v:.5f}' for v in root_positions[t])}</RootPosition>"
            f"<RootRotation>{' '.join(f'{v:.8f}' for v in rr[t])}</RootRotation>"
            f"<JointPosition>{jp}</JointPosition></MotionFrame>"
        )
    order = "".join(f"<Joint name='{k}'/>" for k in names)
    path.write_text(
        "<?xml version='1.0'?><MMM><Motion name='synthetic'><Model><File>mmm.xml</File></Model>"
        f"<ModelProcessorConfig type='Winter'><Height>{height}</Height><Mass>70</Mass></ModelProcessorConfig>"
        f"<JointOrder>{order}</JointOrder><MotionFrames>{''.join(frames)}</MotionFrames></Motion></MMM>"
    )
    return path


def mmm_standing_root(height: float = 1.0) -> float:
    """Root height (MMM z, mm) that puts the synthetic model's ankles 60 mm above the floor."""
    return (245 + 246) * height + 60.0


def write_kitml_folder(root: Path, n: int = 6, frames: int = 120) -> Path:
    """A KIT-ML raw folder: mmm.xml + n walking motions (forward along MMM +y at 1 m/s) with annotations."""
    root.mkdir(parents=True, exist_ok=True)
    write_mmm_model(root / "mmm.xml")
    for i in range(n):
        t = np.arange(frames) / 100.0
        pos = np.stack([np.zeros(frames), 1000.0 * t, np.full(frames, mmm_standing_root(1.7))], axis=-1)
        swing = 0.3 * np.sin(2 * np.pi * t)
        write_mmm_motion(root / f"{i + 1:05d}_mmm.xml", pos, dofs={"LH_dof": swing, "RH_dof": -swing}, height=1.7)
        (root / f"{i + 1:05d}_annotations.json").write_text(json.dumps([f"A person walks forward {i}."]))
    return root


# ---- HumanML3D --------------------------------------------------------------------------------------------------


def write_h3d_folder(root: Path, n: int = 6, frames: int = 40) -> Path:
    """new_joints/ (mm, 12.5 fps), texts/ and train/val/test.txt for n motions; motion 0 has a sub-range text."""
    (root / "new_joints").mkdir(parents=True, exist_ok=True)
    (root / "texts").mkdir(exist_ok=True)
    ids = [f"{i:06d}" for i in range(n)]
    for k, mid in enumerate(ids):
        p = walking_turning(frames + k)
        p[..., 1] -= p[..., 1].min()
        np.save(root / "new_joints" / f"{mid}.npy", p.astype(np.float32))
        lines = [f"a person walks in a curve {k}#a/DET person/NOUN walk/VERB#0.0#0.0", f"someone walks {k}#x#0.0#0.0"]
        if k == 0:
            lines.append("a person starts walking#a/DET#0.0#1.6")
        (root / "texts" / f"{mid}.txt").write_text("\n".join(lines) + "\n")
    (root / "train.txt").write_text("\n".join(ids[: n - 2]) + "\n")
    (root / "val.txt").write_text(ids[n - 2] + "\n")
    (root / "test.txt").write_text(ids[n - 1] + "\n")
    return root


def bandai_subset(bandai_dir: Path, out: Path, every: int) -> Path:
    """Every `every`-th clip of both Bandai datasets (BVH and label JSON) and their cfg, copied under `out`."""
    for ds in ("1", "2"):
        src = bandai_dir / f"Bandai-Namco-Research-Motiondataset-{ds}"
        dst = out / src.name
        shutil.copytree(src / "cfg", dst / "cfg")
        (dst / "data").mkdir(parents=True)
        for f in sorted((src / "data").glob("*.bvh"))[::every]:
            shutil.copy(f, dst / "data" / f.name)
            shutil.copy(f.with_suffix(".json"), dst / "data" / f.with_suffix(".json").name)
    return out
