"""Debian's Blender, headless, for the tests: find it, run a script in it, read the JSON the script wrote.

`run_script` writes the script into a test's folder and runs `blender -b --factory-startup --python SCRIPT --
ARGS... OUT` (one thread, HOME and Blender's user folders inside that folder, so nothing of the user's is read or
written); the script takes its arguments after `--`, the last being OUT, the .json it writes. `bvh_in_blender` is
the BVH check three tests share: Blender's own importer reads the file (updating the scene's rate) and the joints'
world positions at the asked frames come back. Blender is needed: outside CI a missing `blender` skips with the
reason, under CI=true it fails (.ci/run installs Debian's blender).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from kinetext.skeleton import JOINT_NAMES


def need_blender() -> str:
    """The `blender` executable; skips (or, under CI=true, fails) when it is not installed."""
    blender = shutil.which("blender")
    if blender is None:
        if os.environ.get("CI") == "true":
            pytest.fail("blender is not installed, and CI=true: .ci/run installs Debian's blender")
        pytest.skip("blender is not installed (apt-get install blender); CI runs these tests")
    return blender


def run_script(script: str, tmp: Path, *args: str, timeout: float = 300) -> object:
    """Runs `script` in Blender with `args` and the output path after `--`; returns the JSON the script wrote."""
    blender = need_blender()
    tmp.mkdir(parents=True, exist_ok=True)
    path, out, home = tmp / "blender_script.py", tmp / "blender_out.json", tmp / "blender_home"
    path.write_text(script)
    env = dict(
        os.environ, HOME=str(home), BLENDER_USER_SCRIPTS=str(home / "scripts"), BLENDER_USER_CONFIG=str(home / "config")
    )
    cmd = [blender, "-b", "--factory-startup", "-t", "1", "--python-exit-code", "1", "--python", str(path), "--"]
    proc = subprocess.run([*cmd, *args, str(out)], env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0 and out.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text())


IMPORT_BVH = r"""
import builtins, json, sys
import bpy
path, joints, offsets, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
from io_anim_bvh import import_bvh

# Blender 3.4's BVH reader opens with mode 'rU', which Python 3.11 refuses: open without the 'U' during the import
import_bvh.open = lambda file, mode="r", *a, **k: builtins.open(file, mode.replace("U", ""), *a, **k)
try:
    result = bpy.ops.import_anim.bvh(
        filepath=path, global_scale=0.01, rotate_mode="NATIVE", axis_forward="-Z", axis_up="Y",
        update_scene_fps=True, update_scene_duration=True,
    )
finally:
    del import_bvh.open
scene = bpy.context.scene
arm = next(o for o in scene.objects if o.type == "ARMATURE")
heads = []
for t in json.loads(offsets):
    scene.frame_set(scene.frame_start + t)
    heads.append([list(arm.matrix_world @ arm.pose.bones[n].head) for n in json.loads(joints)])
with open(out, "w") as f:
    json.dump({"result": sorted(result), "fps": scene.render.fps / scene.render.fps_base, "heads": heads}, f)
"""


@dataclass(frozen=True)
class ImportedBVH:
    result: list[str]  # the import operator's result, ["FINISHED"]
    fps: float  # the scene's rate after the import
    heads: np.ndarray  # (frames asked, 21, 3) kinetext's joints, Blender's z-up world metres


def bvh_in_blender(bvh: Path, offsets: Sequence[int], tmp: Path) -> ImportedBVH:
    """Blender's BVH importer (scale 0.01, -Z forward, Y up) on `bvh`: the scene's rate and the heads of the bones
    named as kinetext's 21 joints at scene.frame_start + each offset."""
    offsets = [int(t) for t in offsets]  # numpy integers are not JSON
    out = run_script(IMPORT_BVH, tmp, str(bvh), json.dumps(list(JOINT_NAMES)), json.dumps(offsets))
    return ImportedBVH(out["result"], out["fps"], np.asarray(out["heads"], dtype=np.float64))


def y_up_mm(heads: np.ndarray) -> np.ndarray:
    """Blender's z-up world metres -> kinetext's y-up millimetres."""
    return np.stack([heads[..., 0], heads[..., 2], -heads[..., 1]], axis=-1) * 1000.0
