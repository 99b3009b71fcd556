"""The Blender add-on (kinetext/blender/kinetext_addon), in Debian's Blender run headless.

`kinetext blender-addon -o DIR` writes the zip; one Blender run (a script written here) installs and enables it,
sets the scene to 24 fps and runs the operator blocking (`bpy.ops.kinetext.generate()` from a script) against a fake
`kinetext` executable written here: it records its arguments and copies a BVH made here by kinetext's writer from a
rigid synthetic walk, so the joints Blender shows can be checked against known positions. Cases: a new kinetext
armature, a new mixamo armature, a retarget onto a selected armature with other bone rolls and a "mixamorig1:"
prefix, a missing executable, a failing command. Blender skips only outside CI (CI=true makes it a failure;
.ci/run installs it).
"""

from __future__ import annotations

import json
import stat
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from blender_run import need_blender, run_script
from synthetic_motion import walking_turning

from kinetext.cli import main as cli_main
from kinetext.io.bvh_write import write_bvh
from kinetext.skeleton import JOINT_NAMES

FPS = 24
FRAMES = 60
SENTENCE = "a person walks in a curve and swings the left arm"
MIXAMO = json.loads((Path(__file__).parents[1] / "kinetext" / "io" / "rigs" / "mixamo.json").read_text())["joints"]


def _zip(tmp: Path) -> Path:
    assert cli_main(["blender-addon", "-o", str(tmp)]) == 0
    return tmp / "kinetext_addon.zip"


def test_the_command_writes_an_installable_zip(tmp_path, capsys):
    z = _zip(tmp_path / "a")
    with zipfile.ZipFile(z) as f:
        names = f.namelist()
        source = f.read("kinetext_addon/__init__.py").decode()
    assert names == ["kinetext_addon/__init__.py"]
    assert "bl_info" in source and '"blender": (3, 4, 0)' in source
    assert "import kinetext" not in source and "from kinetext" not in source  # Blender's Python lacks it
    assert _zip(tmp_path / "b").read_bytes() == z.read_bytes()  # reproducible
    before = z.read_bytes()
    assert cli_main(["blender-addon", "-o", str(tmp_path / "a")]) == 1  # an existing zip is kept
    assert "exists" in capsys.readouterr().err and z.read_bytes() == before
    assert cli_main(["blender-addon", "-o", str(tmp_path / "a"), "--overwrite"]) == 0


FAKE = """#!{python}
import json, shutil, sys, time
args = sys.argv[1:]
with open({log!r}, "a") as f:
    f.write(json.dumps(args) + "\\n")
if {fail!r}:
    print("loading the bundled model", file=sys.stderr)
    print("kinetext generate: error: --rig 'mixamo': the model is tired", file=sys.stderr)
    sys.exit(1)
rig = args[args.index("--rig") + 1]
print("generating", flush=True)
if args[-1].startswith("slow"):
    print("step 1 of 3", end="\\r", flush=True)  # a progress bar's carriage return
    time.sleep(60)
shutil.copy({fixtures!r} + "/" + rig + ".bvh", args[args.index("-o") + 1])
"""

BLENDER_SCRIPT = r"""
import json, os, sys, time
import bpy
zip_path, fake, failing, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.preferences.addon_install(filepath=zip_path)
bpy.ops.preferences.addon_enable(module="kinetext_addon")
prefs = bpy.context.preferences.addons["kinetext_addon"].preferences
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = 24, 1.0
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
s = scene.kinetext
s.sentence, s.seconds, s.seed = SENTENCE, 2.5, 7
results = {}

def heads(obj, frames):
    out = {}
    for f in frames:
        scene.frame_set(f)
        out[f] = {b.name: list(obj.matrix_world @ b.head) for b in obj.pose.bones}
    return out

def run(name, exe, rig, target="NEW"):
    prefs.executable, s.rig, s.target = exe, rig, target
    scene.frame_set(1)  # the action starts at the current frame
    r = {}
    try:
        r["ret"] = list(bpy.ops.kinetext.generate())
    except RuntimeError as e:
        r["error"] = str(e)
    r["status"] = s.status
    results[name] = r
    return r

run("new", fake, "kinetext")
arm = bpy.data.objects["kinetext"]
act = arm.animation_data.action
results["new"].update(
    bones=[b.name for b in arm.data.bones], action=act.name, range=list(act.frame_range),
    heads=heads(arm, [1, 13, 60]), end=scene.frame_end,
)
run("mixamo", fake, "mixamo")
mix = bpy.data.objects["kinetext mixamo"]
results["mixamo"].update(bones=[b.name for b in mix.data.bones], heads=heads(mix, [1, 31, 60]))

# an armature of its own: the mixamo rest heads, other bone directions and rolls, a prefix, moved 1 m along +x
rest = {b.name: (mix.matrix_world @ b.head_local, b.parent.name if b.parent else None) for b in mix.data.bones}
data = bpy.data.armatures.new("Character")
char = bpy.data.objects.new("Character", data)
scene.collection.objects.link(char)
for o in scene.objects:
    o.select_set(False)
char.select_set(True)
bpy.context.view_layer.objects.active = char
bpy.ops.object.mode_set(mode="EDIT")
for k, (name, (head, parent)) in enumerate(rest.items()):
    e = data.edit_bones.new(name.replace("mixamorig:", "mixamorig1:"))
    e.head = head
    e.tail = head + __import__("mathutils").Vector((0.02, 0.01 * (k % 3), 0.06))
    e.roll = 0.3 * k
    if parent is not None:
        e.parent = data.edit_bones[parent.replace("mixamorig:", "mixamorig1:")]
bpy.ops.object.mode_set(mode="OBJECT")
char.location = (1.0, 0.0, 0.0)
char.animation_data_create()
old = bpy.data.actions.new("the user's own action")
old.fcurves.new('pose.bones["mixamorig1:Hips"].location', index=0).keyframe_points.insert(1, 0.0)
char.animation_data.action = old
for b in list(char.pose.bones)[::2]:
    b.rotation_mode = "XYZ"  # half in euler, half in quaternions: both channels keyed
bpy.context.view_layer.update()
objects_before = len(bpy.data.objects)
run("selected", fake, "mixamo", "SELECTED")
results["selected"].update(
    heads=heads(char, [1, 31, 60]), action=char.animation_data.action.name,
    old_kept=old.name in bpy.data.actions and old.use_fake_user, objects=len(bpy.data.objects) - objects_before,
)
s.target = "NEW"
run("smpl", fake, "smpl")
results["smpl"]["bones"] = [b.name for b in bpy.data.objects["kinetext smpl"].data.bones]
bpy.context.view_layer.objects.active = bpy.data.objects["kinetext"]
run("wrong_rig", fake, "smpl", "SELECTED")
run("missing", "/nonexistent/bin/kinetext", "kinetext")
path = os.environ["PATH"]
os.environ["PATH"] = os.path.dirname(fake) + os.pathsep + path
run("on_path", "", "kinetext")  # the default preference: kinetext on PATH
without = [p for p in path.split(os.pathsep) if not os.path.exists(os.path.join(p, "kinetext"))]
os.environ["PATH"] = os.pathsep.join(without)
run("not_on_path", "", "kinetext")
os.environ["PATH"] = path

# the panel's way (invoke): the command runs in the background, polled; its progress line, then Esc
addon = sys.modules["kinetext_addon"]
prefs.executable, s.sentence = fake, "slow: " + SENTENCE
job = addon.start_job(bpy.context)
t0 = time.time()
while "step 1 of 3" not in job.progress() and time.time() - t0 < 20:
    time.sleep(0.05)
results["background"] = {"progress": job.progress(), "done_before": job.done(), "tmp": os.path.isdir(job.tmpdir)}
job.cancel()
job.cleanup()
results["background"].update(done=job.done(), tmp_after=os.path.isdir(job.tmpdir), waited=time.time() - t0)
run("fails", failing, "mixamo")
with open(out, "w") as f:
    json.dump(results, f)
"""


@pytest.fixture(scope="module")
def blender_run(tmp_path_factory):
    need_blender()  # before writing the fixtures
    tmp = tmp_path_factory.mktemp("blender")
    motion = walking_turning(FRAMES)
    fixtures = tmp / "fixtures"
    for rig in ("kinetext", "mixamo", "smpl"):
        write_bvh(fixtures / f"{rig}.bvh", motion, FPS, rig)
    fakes = {}
    for name, fail in (("kinetext", False), ("kinetext-failing", True)):
        fake = tmp / "bin" / name
        fake.parent.mkdir(exist_ok=True)
        fake.write_text(
            FAKE.format(python=sys.executable, log=str(tmp / "calls.jsonl"), fail=fail, fixtures=str(fixtures))
        )
        fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
        fakes[name] = fake
    script = BLENDER_SCRIPT.replace("SENTENCE", repr(SENTENCE))
    zip_path = _zip(tmp / "zip")
    results = run_script(script, tmp / "run", str(zip_path), str(fakes["kinetext"]), str(fakes["kinetext-failing"]))
    calls = [json.loads(line) for line in (tmp / "calls.jsonl").read_text().splitlines()]
    return results, calls, motion


def _blender_xyz(p_mm: np.ndarray) -> np.ndarray:
    """kinetext's y-up (facing +z) mm -> Blender's z-up (facing -y) metres, as the add-on imports."""
    return np.stack([p_mm[..., 0], -p_mm[..., 2], p_mm[..., 1]], axis=-1) / 1000.0


def _max_error_mm(heads: dict, motion: np.ndarray, names: dict[str, str], shift=(0.0, 0.0, 0.0)) -> float:
    err = 0.0
    for frame, bones in heads.items():
        want = _blender_xyz(motion[int(frame) - 1]) + np.array(shift)
        for j, kit in enumerate(JOINT_NAMES):
            got = np.array(bones[names[kit]])
            err = max(err, float(np.linalg.norm(got - want[j])) * 1000)
    return err


def test_the_command_gets_the_panel_settings_and_the_scene_rate(blender_run):
    from kinetext.commands.generate_cmd import add_arguments

    results, calls, _ = blender_run
    assert results["new"]["ret"] == ["FINISHED"], results["new"]
    import argparse

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert len(calls) == 7  # new, mixamo, selected, smpl, on_path, failing, background (3 refused before running)
    assert results["on_path"]["ret"] == ["FINISHED"], results["on_path"]  # the default: kinetext on PATH
    for call, rig in zip(calls, ("kinetext", "mixamo", "mixamo", "smpl", "kinetext"), strict=False):
        assert call[0] == "generate"
        args = parser.parse_args(call[1:])  # what the real command reads
        assert (args.text, args.seconds, args.seed, args.fps, args.rig) == (SENTENCE, 2.5, 7, 24.0, rig)
        assert len(args.output) == 1 and args.output[0].endswith(".bvh")


def test_a_new_armature_with_the_rig_bones_an_action_of_the_frames_and_the_joints_where_the_bvh_has_them(
    blender_run,
):
    results, _, motion = blender_run
    new = results["new"]
    assert set(JOINT_NAMES) <= set(new["bones"]) and len(new["bones"]) == 25  # the 21 + 4 helper joints
    assert new["range"] == [1.0, FRAMES] and new["end"] >= FRAMES
    assert new["action"] == f"kinetext: {SENTENCE[:48]}"
    assert "60 frames at 24 fps" in new["status"]
    assert _max_error_mm(new["heads"], motion, {n: n for n in JOINT_NAMES}) < 1.0
    mixamo = results["mixamo"]
    assert len(mixamo["bones"]) == 65 and "mixamorig:LeftHandIndex4" in mixamo["bones"]
    assert _max_error_mm(mixamo["heads"], motion, MIXAMO) < 1.0
    smpl = results["smpl"]["bones"]
    assert len(smpl) == 22 and {"pelvis", "spine3", "left_collar", "right_wrist", "left_foot"} <= set(smpl)


def test_retarget_onto_a_selected_armature_named_after_the_rig(blender_run):
    results, _, motion = blender_run
    sel = results["selected"]
    assert sel["ret"] == ["FINISHED"], sel
    assert "retargeted onto 'Character' (65 bones)" in sel["status"]
    assert sel["old_kept"] and sel["action"].startswith("kinetext: ")
    assert sel["objects"] == 0  # the imported armature is removed again
    names = {k: v.replace("mixamorig:", "mixamorig1:") for k, v in MIXAMO.items()}
    assert _max_error_mm(sel["heads"], motion, names, shift=(1.0, 0.0, 0.0)) < 1.0
    wrong = results["wrong_rig"]
    assert "error" in wrong and "armature 'kinetext' has no 'pelvis' bone (the smpl rig's root)" in wrong["status"]


def test_errors_are_one_line_reports(blender_run):
    results, _, _ = blender_run
    missing, fails, nowhere = results["missing"], results["fails"], results["not_on_path"]
    assert missing["status"].startswith("kinetext not found: /nonexistent/bin/kinetext is not an executable file")
    assert "Preferences > Add-ons > kinetext" in missing["status"]
    assert nowhere["status"].startswith("kinetext not found: no 'kinetext' on PATH; install kinetext")
    assert fails["status"] == "kinetext failed (exit 1): kinetext generate: error: --rig 'mixamo': the model is tired"
    for r in (missing, fails, nowhere):
        assert "\n" not in r["status"] and r["status"] in r["error"]  # the operator's error report


def test_the_panel_run_is_polled_shows_the_progress_line_and_cancels(blender_run):
    results, _, _ = blender_run
    bg = results["background"]
    assert not bg["done_before"] and bg["tmp"]  # still running while Blender polls it
    assert bg["progress"].startswith("kinetext: ") and bg["progress"].endswith("step 1 of 3")
    assert bg["done"] and not bg["tmp_after"] and bg["waited"] < 15  # Esc: stopped at once, its temp folder gone


def test_the_addon_files_are_package_data():
    import tomllib

    data = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert "blender/kinetext_addon/*.py" in data["tool"]["setuptools"]["package-data"]["kinetext"]
