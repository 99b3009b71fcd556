""".glb export: valid under the Khronos glTF validator, and its joints where the .npy has them (forward kinematics
written here from the glTF specification, reading the file with pygltflib, not kinetext's own code).

The validator is npm's `gltf-validator`, installed by .ci/run with
    npm install --prefix tests/.node gltf-validator
It skips only outside CI when that folder is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation
from synthetic_motion import walking_turning

from kinetext.io.gltf import write_glb
from kinetext.io.target_rigs import TARGET_RIGS
from kinetext.motion.resample import resample_body
from kinetext.render.export import ExportOptions, write_outputs
from kinetext.skeleton import JOINT_INDEX, JOINT_NAMES

NODE_DIR = Path(__file__).parent / ".node"
VALIDATOR = NODE_DIR / "node_modules" / "gltf-validator"
RIGS_DIR = Path(__file__).parents[1] / "kinetext" / "io" / "rigs"
FPS = 12.5

_VALIDATE_JS = """
const v = require(process.argv[1]);
const fs = require('fs');
(async () => {
  const out = [];
  for (const f of process.argv.slice(2)) {
    const r = await v.validateBytes(new Uint8Array(fs.readFileSync(f)), {maxIssues: 100});
    out.push({file: f, errors: r.issues.numErrors, warnings: r.issues.numWarnings, infos: r.issues.numInfos,
              messages: r.issues.messages.map(m => m.code + ' ' + m.pointer + ' ' + m.message)});
  }
  console.log(JSON.stringify(out));
})().catch(e => { console.error(e); process.exit(1); });
"""


def _validate(paths: list[Path]) -> list[dict]:
    node = shutil.which("node")
    if node is None or not VALIDATOR.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"the glTF validator is missing: {VALIDATOR} (and node: {node}); .ci/run installs it")
        pytest.skip("npm install --prefix tests/.node gltf-validator (done by .ci/run)")
    r = subprocess.run(
        [node, "-e", _VALIDATE_JS, str(VALIDATOR), *map(str, paths)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _accessor(gltf: pygltflib.GLTF2, blob: bytes, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_SHORT: np.uint16, pygltflib.UNSIGNED_INT: np.uint32}
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    arr = np.frombuffer(blob, dtype=dtype[acc.componentType], count=acc.count * width, offset=start)
    return arr.reshape(acc.count, width) if width > 1 else arr


def _trs(t: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q_xyzw).as_matrix()
    m[:3, 3] = t
    return m


def glb_world_matrices(path: Path) -> tuple[dict[str, np.ndarray], pygltflib.GLTF2, np.ndarray]:
    """{joint node name: (keys, 4, 4) world matrix, metres} by the spec's rule: world = parent's world @ T @ R,
    each animated node's translation / rotation taken from its channels at every key."""
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()
    anim = gltf.animations[0]
    times = _accessor(gltf, blob, anim.samplers[0].input)
    n = len(times)
    local_t = {
        i: np.tile(np.asarray(node.translation or [0, 0, 0], float), (n, 1)) for i, node in enumerate(gltf.nodes)
    }
    local_q = {
        i: np.tile(np.asarray(node.rotation or [0, 0, 0, 1], float), (n, 1)) for i, node in enumerate(gltf.nodes)
    }
    for ch in anim.channels:
        track = _accessor(gltf, blob, anim.samplers[ch.sampler].output).astype(float)
        (local_t if ch.target.path == "translation" else local_q)[ch.target.node] = track
    parent = {c: i for i, node in enumerate(gltf.nodes) for c in (node.children or [])}
    world: dict[int, np.ndarray] = {}

    def world_of(i: int) -> np.ndarray:
        if i not in world:
            m = np.tile(np.eye(4), (n, 1, 1))
            m[:, :3, :3] = Rotation.from_quat(local_q[i]).as_matrix()
            m[:, :3, 3] = local_t[i]
            world[i] = m if i not in parent else world_of(parent[i]) @ m
        return world[i]

    return {gltf.nodes[i].name: world_of(i) for i in gltf.skins[0].joints}, gltf, times


def glb_joint_positions(path: Path) -> tuple[dict[str, np.ndarray], pygltflib.GLTF2, np.ndarray]:
    """{joint node name: (keys, 3) world position in mm}."""
    world, gltf, times = glb_world_matrices(path)
    return {name: m[:, :3, 3] * 1000.0 for name, m in world.items()}, gltf, times


def _rig_map(rig: str) -> dict[str, str]:
    if rig == "kinetext":
        return {n: n for n in JOINT_NAMES}
    joints = json.loads((RIGS_DIR / f"{rig}.json").read_text())["joints"]
    return {k: v for k, v in joints.items() if isinstance(v, str) and not v.endswith("_end")}


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """A rigid walk with turning and arm swing, resampled to 30 fps, and its .glb on each rig."""
    p = resample_body(walking_turning(40), FPS, 30.0)
    d = tmp_path_factory.mktemp("glb")
    return p, {rig: write_glb(d / f"walk_{rig}.glb", p, 30.0, rig, "a person walks") for rig in TARGET_RIGS}


def test_valid_under_the_khronos_validator(walk):
    _, files = walk
    reports = _validate(list(files.values()))
    for r in reports:
        assert (r["errors"], r["warnings"]) == (0, 0), r["messages"]


@pytest.mark.parametrize("rig", TARGET_RIGS)
def test_forward_kinematics_puts_the_joints_where_the_npy_has_them(walk, rig):
    p, files = walk
    joints, gltf, times = glb_joint_positions(files[rig])
    assert len(times) == len(p) and times[-1] == pytest.approx((len(p) - 1) / 30.0)
    assert gltf.asset.extras["fps"] == 30.0 and gltf.animations[0].extras["rig"] == rig
    names = _rig_map(rig)
    assert len(names) >= 19
    err = max(
        float(np.linalg.norm(joints[node] - p[:, JOINT_INDEX[kit]], axis=-1).max()) for kit, node in names.items()
    )
    assert err < 1.0, (rig, err)


def test_the_skinned_body_follows_the_bones(walk):
    """Every box of the mesh, skinned (joint world @ inverse bind matrix @ vertex), keeps its shape along its
    bone: the thigh's box centre stays on the line hip -> knee, half-way, in every frame."""
    p, files = walk
    world, gltf, times = glb_world_matrices(files["kinetext"])
    blob = gltf.binary_blob()
    prim = gltf.meshes[0].primitives[0]
    verts = _accessor(gltf, blob, prim.attributes.POSITION).astype(float)
    bound = _accessor(gltf, blob, prim.attributes.JOINTS_0)
    weights = _accessor(gltf, blob, prim.attributes.WEIGHTS_0)
    assert np.allclose(weights[:, 0], 1.0) and np.all(weights[:, 1:] == 0)
    ibm = _accessor(gltf, blob, gltf.skins[0].inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    names = [gltf.nodes[i].name for i in gltf.skins[0].joints]
    lh = names.index("LH")
    box = verts[np.flatnonzero(bound[:, 0] == lh)[:24]]  # the first box bound to LH is the thigh, LH -> LK
    skinned = np.einsum("kij,jl,nl->kni", world["LH"], ibm[lh], np.c_[box, np.ones(len(box))])[..., :3] * 1000.0
    centre = skinned.mean(axis=1)
    a, b = p[:, JOINT_INDEX["LH"]], p[:, JOINT_INDEX["LK"]]
    np.testing.assert_allclose(centre, 0.5 * (a + b), atol=1.0)
    assert np.ptp(np.linalg.norm(skinned - a[:, None], axis=-1), axis=0).max() < 1.0  # rigid with the bone


def test_glb_from_the_exporter_at_another_rate(tmp_path):
    p = walking_turning(25)
    (out,) = write_outputs([tmp_path / "m.glb"], p, FPS, ExportOptions(sentence="walks", fps=24, rig="mixamo"))
    joints, gltf, times = glb_joint_positions(out)
    assert gltf.asset.extras["fps"] == 24.0 and gltf.asset.extras["sentence"] == "walks"
    assert len(times) == 47 and np.allclose(np.diff(times), 1 / 24, atol=1e-6)
    assert len(gltf.skins[0].joints) == 65 and gltf.nodes[0].name == "mixamorig:Hips"
