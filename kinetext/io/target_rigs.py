"""The rigs kinetext writes (.bvh, .glb with `--rig NAME`): `kinetext` (its own 21 joints plus four helpers),
`mixamo` (Mixamo's 65 "mixamorig:" joints) and `smpl` (the 22 SMPL joints in HumanML3D's order, joints only).

Each non-kinetext rig is io/rigs/NAME.json: the read map `joints` (canonical KIT joint -> the rig's joint, so the
file reads back with `read_bvh(path, rig=NAME)`), the file units `scale_to_mm`, and the export tree `skeleton`: a
list, parents first, of {"name", "parent" (a name, null for the root), "at"} where "at" is a KIT joint name, a point
[A, B, w] on a KIT bone, or null for a joint kinetext does not have, held at rest at "offset_mm"; optional "rest"
(T-pose direction of the offset), "frame" ([A, B, C, D]: y along A->B, x towards D-C), "aim" / "aim_rest" and
"end_mm" are `kinetext.motion.pose.RigJoint`'s fields. docs/generation.md shows the mapping tables.
All three rigs are y-up, facing +z, +x the character's left, so only the units differ (kinetext and mixamo cm,
smpl m); glTF is metres by its specification whatever the rig.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache

from kinetext.io.bvh import RIGS_DIR
from kinetext.motion.pose import KIT_RIG, Rig, RigJoint
from kinetext.skeleton import JOINT_INDEX

TARGET_RIGS: tuple[str, ...] = ("kinetext", "mixamo", "smpl")


@dataclass(frozen=True)
class TargetRig:
    rig: Rig
    scale_to_mm: float  # one file unit in mm (BVH)

    @property
    def name(self) -> str:
        return self.rig.name


def check_rig_name(name: str) -> str:
    if name not in TARGET_RIGS:
        raise ValueError(f"--rig {name!r}: unknown rig (known: {', '.join(TARGET_RIGS)})")
    return name


@cache
def load_target_rig(name: str) -> TargetRig:
    """The named rig (TARGET_RIGS), or ValueError naming the file and field at fault."""
    check_rig_name(name)
    if name == "kinetext":
        return TargetRig(KIT_RIG, 10.0)
    path = RIGS_DIR / f"{name}.json"
    spec = json.loads(path.read_text(encoding="utf-8"))
    joints: list[RigJoint] = []
    index: dict[str, int] = {}

    def kit(value: object, field: str, joint: str) -> int:
        if not isinstance(value, str) or value not in JOINT_INDEX:
            raise ValueError(f"{path}: joint {joint!r}: field {field!r}: {value!r} is not a KIT joint")
        return JOINT_INDEX[value]

    def vec(value: object, field: str, joint: str) -> tuple[float, float, float]:
        if not (isinstance(value, list) and len(value) == 3 and all(isinstance(x, int | float) for x in value)):
            raise ValueError(f"{path}: joint {joint!r}: field {field!r} must be [x, y, z], got {value!r}")
        return (float(value[0]), float(value[1]), float(value[2]))

    for k, j in enumerate(spec["skeleton"]):
        name_ = j["name"]
        parent = j.get("parent")
        if (parent is None) != (k == 0) or (parent is not None and parent not in index):
            raise ValueError(f"{path}: joint {name_!r}: field 'parent' {parent!r} is not an earlier joint")
        at = j.get("at")
        if isinstance(at, list):
            if len(at) != 3 or not isinstance(at[2], int | float):
                raise ValueError(f"{path}: joint {name_!r}: field 'at' must be a KIT joint or [A, B, w], got {at!r}")
            at_ = (kit(at[0], "at", name_), kit(at[1], "at", name_), float(at[2]))
        else:
            at_ = None if at is None else kit(at, "at", name_)
        frame = j.get("frame")
        index[name_] = len(joints)
        joints.append(
            RigJoint(
                name_,
                -1 if parent is None else index[parent],
                at=at_,
                rest=vec(j["rest"], "rest", name_) if "rest" in j else None,
                frame=None if frame is None else tuple(kit(f, "frame", name_) for f in frame),  # type: ignore[arg-type]
                aim=kit(j["aim"], "aim", name_) if "aim" in j else None,
                aim_rest=vec(j["aim_rest"], "aim_rest", name_) if "aim_rest" in j else None,
                offset_mm=vec(j.get("offset_mm", [0, 0, 0]), "offset_mm", name_),
                end_mm=float(j.get("end_mm", 30.0)),
            )
        )
    if spec.get("up", "+y") != "+y" or spec.get("forward", "+z") != "+z":
        raise ValueError(f"{path}: export rigs are y-up facing +z (fields 'up', 'forward')")
    return TargetRig(Rig(spec["name"], tuple(joints)), float(spec["scale_to_mm"]))
