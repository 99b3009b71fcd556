"""kinetext for Blender: type a sentence in the 3D view's sidebar (N panel, tab "kinetext"), press Generate, get an
action on a new armature or on the selected one, at the scene's frame rate.

The add-on runs the user's installed `kinetext` executable (its path is an add-on preference; empty: `kinetext` on
PATH), never imports the kinetext package (Blender's Python is not the user's environment):

    kinetext generate --seconds S --seed N --fps SCENE_FPS --rig RIG -o TMP/motion.bvh -- SENTENCE

and imports the BVH with Blender's own importer (io_anim_bvh; Debian's Blender 3.4 with Python 3.11 fails there on
`open(path, 'rU')`, so the import runs with that mode fixed). BVH rather than .glb: Blender 3.4's glTF importer needs
numpy, which Debian's Blender does not bring (and with Debian's numpy 1.24 it stops on `np.bool`).

Started from the panel (invoke), the command runs in the background: a timer polls it, the panel and the status
bar show its time and last output line, Esc cancels. `bpy.ops.kinetext.generate()` from a script (execute) blocks
until the action is made; a failure is an operator error report (a RuntimeError in a script) of one line: the
executable not found, or the command's exit status and the last line of its stderr.

"Selected armature" retargets onto the active armature when its bone names are the chosen rig's (exact, or equal
after a "prefix:" such as "mixamorig1:"): each matched bone turns in world space as the kinetext bone turns away
from its rest pose (both rests a T-pose facing -Y), the root follows the motion's path scaled by the ratio of the
two rests' heights (lowest to highest joint), the armature's origin taken as the floor point; bones without a
partner keep their rest pose. The armature's previous action is kept (fake user), the new one assigned. The action
starts at the current frame; the scene's end frame is moved out when the action is longer.
"""

import contextlib
import os
import shutil
import subprocess
import tempfile
import threading
import time

import bpy
from mathutils import Matrix

bl_info = {
    "name": "kinetext: text to motion",
    "author": "kinetext",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > kinetext",
    "description": "Type a sentence, get an animation (runs the kinetext command)",
    "category": "Animation",
}

RIGS = (
    ("kinetext", "kinetext", "kinetext's 21 joints (+4 helpers), centimetres"),
    ("mixamo", "Mixamo", "Mixamo's 65 mixamorig: joints, centimetres"),
    ("smpl", "SMPL", "the 22 SMPL joints in HumanML3D's order, metres"),
)
RIG_ROOT = {"kinetext": "root", "mixamo": "mixamorig:Hips", "smpl": "pelvis"}  # each rig's root joint
RIG_SCALE = {"kinetext": 0.01, "mixamo": 0.01, "smpl": 1.0}  # BVH file unit -> metres (kinetext.io.target_rigs)
POLL_S = 0.2
PREFS_PATH = "Edit > Preferences > Add-ons > kinetext"


class KinetextError(Exception):
    """A one-line message for the user."""


# -- preferences and panel settings --------------------------------------------------------------------------------


class KinetextPreferences(bpy.types.AddonPreferences):
    bl_idname = __name__

    executable: bpy.props.StringProperty(
        name="kinetext executable",
        description="Path of the kinetext command (empty: kinetext on PATH)",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "executable")
        found = find_executable(self.executable, raise_error=False)
        self.layout.label(text=f"uses: {found}" if found else "not found: install kinetext or set its path")


class KinetextSettings(bpy.types.PropertyGroup):
    sentence: bpy.props.StringProperty(name="Sentence", default="a person walks forward and waves")
    seconds: bpy.props.FloatProperty(
        name="Seconds", description="Length (0: predicted from the sentence)", default=4.0, min=0.0, max=120.0
    )
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    rig: bpy.props.EnumProperty(name="Rig", items=RIGS, default="kinetext")
    target: bpy.props.EnumProperty(
        name="Target",
        items=(
            ("NEW", "New armature", "Import onto a new armature of the chosen rig"),
            ("SELECTED", "Selected armature", "Retarget onto the active armature (bone names of the chosen rig)"),
        ),
        default="NEW",
    )
    status: bpy.props.StringProperty(name="Status", default="", options={"SKIP_SAVE"})


# -- the command -------------------------------------------------------------------------------------------------


def find_executable(setting: str, raise_error: bool = True):
    """The kinetext executable of the preference (a path, or a name looked up on PATH; empty: kinetext)."""
    value = (setting or "").strip() or "kinetext"
    if os.sep in value or (os.altsep and os.altsep in value) or value.startswith("//"):
        path = os.path.expanduser(bpy.path.abspath(value))
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        if raise_error:
            raise KinetextError(f"kinetext not found: {path} is not an executable file; set its path in {PREFS_PATH}")
        return None
    found = shutil.which(value)
    if found is None and raise_error:
        raise KinetextError(
            f"kinetext not found: no {value!r} on PATH; install kinetext (pip install kinetext) or set its path "
            f"in {PREFS_PATH}"
        )
    return found


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def build_command(executable: str, settings, fps: float, output: str) -> list:
    sentence = settings.sentence.strip()
    if not sentence:
        raise KinetextError("kinetext: type a sentence first")
    cmd = [executable, "generate"]
    if settings.seconds > 0:
        cmd += ["--seconds", f"{settings.seconds:g}"]
    cmd += ["--seed", str(settings.seed), "--fps", f"{fps:.6g}", "--rig", settings.rig, "-o", output, "--", sentence]
    return cmd


class Job:
    """A running `kinetext generate`: its output lines are read by two threads, so polling never blocks."""

    def __init__(self, cmd: list, tmpdir: str, output: str):
        self.cmd, self.tmpdir, self.output = cmd, tmpdir, output
        self.started = time.monotonic()
        self.lines: dict = {"stdout": [], "stderr": []}
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        try:
            self.proc = subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=env
            )
        except OSError as e:
            self.cleanup()
            raise KinetextError(f"kinetext could not start: {cmd[0]}: {e.strerror or e}") from None
        self.readers = [
            threading.Thread(target=self._read, args=(self.proc.stdout, "stdout"), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stderr, "stderr"), daemon=True),
        ]
        for t in self.readers:
            t.start()

    def _read(self, stream, key: str) -> None:
        pending = b""
        for chunk in iter(lambda: stream.read1(4096), b""):
            pending += chunk
            parts = pending.replace(b"\r", b"\n").split(b"\n")
            pending = parts.pop()
            self.lines[key] += [p.decode("utf-8", "replace").strip() for p in parts if p.strip()]
        if pending.strip():
            self.lines[key].append(pending.decode("utf-8", "replace").strip())

    def last_line(self) -> str:
        for key in ("stderr", "stdout"):
            if self.lines[key]:
                return self.lines[key][-1]
        return ""

    def progress(self) -> str:
        line = self.last_line()
        return f"kinetext: {time.monotonic() - self.started:.0f} s" + (f"  {line[:80]}" if line else "")

    def done(self) -> bool:
        return self.proc.poll() is not None

    def wait(self) -> None:
        self.proc.wait()

    def result(self) -> str:
        """The BVH written, or KinetextError with the command's last stderr line."""
        for t in self.readers:
            t.join(timeout=5)
        rc = self.proc.returncode
        if rc != 0:
            last = next((ln for ln in reversed(self.lines["stderr"]) if ln), "") or self.last_line() or "no output"
            raise KinetextError(f"kinetext failed (exit {rc}): {last[:300]}")
        if not os.path.isfile(self.output):
            raise KinetextError(f"kinetext wrote no {os.path.basename(self.output)} (last output: {self.last_line()})")
        return self.output

    def cancel(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def cleanup(self) -> None:
        shutil.rmtree(self.tmpdir, ignore_errors=True)  # the folder this job made, nothing else


def start_job(context) -> Job:
    settings = context.scene.kinetext
    prefs = context.preferences.addons[__name__].preferences
    exe = find_executable(prefs.executable)
    if settings.target == "SELECTED":  # refuse before running anything
        check_root(target_armature(context), settings.rig)
    tmpdir = tempfile.mkdtemp(prefix="kinetext-blender-")
    output = os.path.join(tmpdir, "motion.bvh")
    try:
        cmd = build_command(exe, settings, scene_fps(context.scene), output)
    except KinetextError:
        shutil.rmtree(tmpdir, ignore_errors=True)
        raise
    return Job(cmd, tmpdir, output)


# -- import and retarget -----------------------------------------------------------------------------------------


@contextlib.contextmanager
def _bvh_open_mode_fix(module):
    """Blender 3.4's BVH reader opens with mode 'rU', which Python 3.11 refuses: open without the 'U' meanwhile."""
    import builtins

    had = "open" in vars(module)
    if not had:

        def open_without_u(file, mode="r", *args, **kwargs):
            return builtins.open(file, mode.replace("U", ""), *args, **kwargs)  # noqa: SIM115 (the reader closes it)

        module.open = open_without_u
    try:
        yield
    finally:
        if not had:
            del module.open


def import_bvh(context, path: str, rig: str, frame_start: int):
    """Blender's BVH importer at the file's own rate (the command wrote it at the scene's): the new armature."""
    from bpy_extras.io_utils import axis_conversion
    from io_anim_bvh import import_bvh as bvh

    if context.object is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    before = set(bpy.data.objects)
    with _bvh_open_mode_fix(bvh):
        bvh.load(
            context,
            path,
            rotate_mode="NATIVE",
            global_scale=RIG_SCALE[rig],
            frame_start=frame_start,
            global_matrix=axis_conversion(from_forward="-Z", from_up="Y").to_4x4(),
            use_fps_scale=False,
            update_scene_fps=False,
            update_scene_duration=False,
        )
    new = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"]
    if not new:
        raise KinetextError("kinetext: the BVH import made no armature")
    return new[0]


def target_armature(context):
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        raise KinetextError("kinetext: select an armature (or choose New armature)")
    return obj


def _short(name: str) -> str:
    return name.rsplit(":", 1)[-1]


def check_root(obj, rig: str) -> None:
    root = RIG_ROOT[rig]
    if not any(b.name == root or _short(b.name) == _short(root) for b in obj.data.bones):
        raise KinetextError(
            f"kinetext: armature {obj.name!r} has no {root!r} bone (the {rig} rig's root); pick the rig its bones "
            "are named after, or New armature"
        )


def match_bones(src, dst, rig: str) -> dict:
    """dst bone name -> src bone name; KinetextError when the target is not named after `rig`."""
    by_name = {b.name: b.name for b in src.data.bones}
    by_short = {_short(b.name): b.name for b in src.data.bones}
    pairs = {}
    for b in dst.data.bones:
        s = by_name.get(b.name) or by_short.get(_short(b.name))
        if s is not None and s not in pairs.values():
            pairs[b.name] = s
    root = next(b.name for b in src.data.bones if b.parent is None)
    n = len(src.data.bones)
    if root not in pairs.values() or len(pairs) < n / 2:
        raise KinetextError(
            f"kinetext: armature {dst.name!r} has {len(pairs)} of the {n} {rig} bone names"
            f" ({root!r} {'found' if root in pairs.values() else 'missing'}); pick the rig it is named after, "
            "or New armature"
        )
    return pairs


def _rot(m):
    return m.to_3x3().normalized().to_quaternion()


def _height(obj) -> float:
    zs = [(obj.matrix_world @ b.head_local).z for b in obj.data.bones]  # joints only: tails follow conventions
    return max(zs) - min(zs)


def _depth(bone) -> int:
    return len(bone.parent_recursive)


def retarget(context, src, dst, rig: str, name: str):
    """Bake src's action onto dst (module docstring): a new action on dst, its previous one kept."""
    pairs = match_bones(src, dst, rig)
    scene = context.scene
    frame_start, frame_end = (int(round(f)) for f in src.animation_data.action.frame_range)
    src_root = next(b for b in src.data.bones if b.parent is None)
    dst_root = next(d for d, s in pairs.items() if s == src_root.name)
    ws, wt = src.matrix_world.copy(), dst.matrix_world.copy()
    wt_inv, qt, qs = wt.inverted(), _rot(wt), _rot(ws)
    k = _height(dst) / max(_height(src), 1e-9)
    rest_src = {b.name: qs @ _rot(b.matrix_local) for b in src.data.bones}
    bones = sorted(dst.data.bones, key=_depth)
    rest_dst = {b.name: qt @ _rot(b.matrix_local) for b in bones}
    local = {b.name: (b.parent.matrix_local.inverted() @ b.matrix_local if b.parent else b.matrix_local) for b in bones}
    dst.animation_data_create()
    old = dst.animation_data.action
    if old is not None:
        old.use_fake_user = True  # not lost on save: the user's animation stays
    action = bpy.data.actions.new(name)
    dst.animation_data.action = action
    prev = {}
    frame_orig = scene.frame_current
    for f in range(frame_start, frame_end + 1):
        scene.frame_set(f)
        posed = {}
        for b in bones:
            base = posed[b.parent.name] @ local[b.name] if b.parent else local[b.name].copy()
            s = pairs.get(b.name)
            if s is None:
                posed[b.name] = base
                continue
            ms = src.pose.bones[s].matrix
            turn = (qs @ _rot(ms)) @ rest_src[s].inverted()
            r = qt.inverted() @ (turn @ rest_dst[b.name])
            if b.name == dst_root:
                loc = wt_inv @ (wt.translation + k * ((ws @ ms.translation) - ws.translation))
            else:
                loc = base.translation
            m = Matrix.Translation(loc) @ r.to_matrix().to_4x4()
            posed[b.name] = m
            pb = dst.pose.bones[b.name]
            basis = base.inverted() @ m
            if pb.rotation_mode == "QUATERNION":
                q = basis.to_quaternion()
                if b.name in prev and prev[b.name].dot(q) < 0:
                    q.negate()
                prev[b.name] = pb.rotation_quaternion = q
                pb.keyframe_insert("rotation_quaternion", frame=f, group=b.name)
            elif pb.rotation_mode == "AXIS_ANGLE":
                axis, angle = basis.to_quaternion().to_axis_angle()
                pb.rotation_axis_angle = (angle, *axis)
                pb.keyframe_insert("rotation_axis_angle", frame=f, group=b.name)
            else:
                e = basis.to_euler(pb.rotation_mode, *([prev[b.name]] if b.name in prev else []))
                prev[b.name] = pb.rotation_euler = e
                pb.keyframe_insert("rotation_euler", frame=f, group=b.name)
            if b.name == dst_root:
                pb.location = basis.translation
                pb.keyframe_insert("location", frame=f, group=b.name)
    scene.frame_set(frame_orig)
    return action, len(pairs)


def _remove_armature(obj) -> None:
    """Remove an armature this add-on imported (object, armature data, action)."""
    data = obj.data
    action = obj.animation_data.action if obj.animation_data else None
    bpy.data.objects.remove(obj)
    if data is not None and data.users == 0:
        bpy.data.armatures.remove(data)
    if action is not None and action.users == 0:
        bpy.data.actions.remove(action)


def apply_result(context, settings, path: str) -> str:
    """Import the BVH as the panel says (new or selected armature); the line to report."""
    scene = context.scene
    rig, sentence = settings.rig, settings.sentence.strip()
    name = f"kinetext: {sentence[:48]}"
    dst = target_armature(context) if settings.target == "SELECTED" else None
    src = import_bvh(context, path, rig, scene.frame_current)
    action = src.animation_data.action
    frames = int(round(action.frame_range[1] - action.frame_range[0])) + 1
    end = int(round(action.frame_range[1]))
    if scene.frame_end < end:
        scene.frame_end = end
    if dst is None:
        src.name = src.data.name = "kinetext" if rig == "kinetext" else f"kinetext {rig}"
        action.name = name
        return f"kinetext: {frames} frames at {scene_fps(scene):g} fps on a new {rig} armature {src.name!r}"
    try:
        action, matched = retarget(context, src, dst, rig, name)
    finally:
        _remove_armature(src)
        for o in scene.objects:
            o.select_set(False)
        dst.select_set(True)
        context.view_layer.objects.active = dst
    return f"kinetext: {frames} frames at {scene_fps(scene):g} fps retargeted onto {dst.name!r} ({matched} bones)"


# -- operators and panel -----------------------------------------------------------------------------------------

_RUNNING: dict = {}  # the one job in flight: {"job": Job}


def _redraw(context) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class KINETEXT_OT_generate(bpy.types.Operator):
    """Run kinetext on the sentence and import the motion"""

    bl_idname = "kinetext.generate"
    bl_label = "Generate"
    bl_options = {"REGISTER", "UNDO"}

    _timer = None

    @classmethod
    def poll(cls, context):
        return "job" not in _RUNNING and context.scene is not None

    def _fail(self, context, message: str):
        context.scene.kinetext.status = message
        self.report({"ERROR"}, message)
        return {"CANCELLED"}

    def _finish(self, context, job: Job):
        settings = context.scene.kinetext
        try:
            line = apply_result(context, settings, job.result())
        except KinetextError as e:
            return self._fail(context, str(e))
        finally:
            job.cleanup()
        settings.status = line
        self.report({"INFO"}, line)
        return {"FINISHED"}

    def execute(self, context):  # scripts and tests: blocks until the action is made
        try:
            job = start_job(context)
        except KinetextError as e:
            return self._fail(context, str(e))
        job.wait()
        return self._finish(context, job)

    def invoke(self, context, event):  # the panel's button: the command runs while Blender stays responsive
        try:
            job = start_job(context)
        except KinetextError as e:
            return self._fail(context, str(e))
        _RUNNING["job"] = job
        context.scene.kinetext.status = job.progress()
        wm = context.window_manager
        self._timer = wm.event_timer_add(POLL_S, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _stop(self, context) -> None:
        context.window_manager.event_timer_remove(self._timer)
        _RUNNING.pop("job", None)
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        _redraw(context)

    def modal(self, context, event):
        job = _RUNNING["job"]
        if event.type == "ESC":
            job.cancel()
            job.cleanup()
            self._stop(context)
            return self._fail(context, "kinetext: cancelled")
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.done():
            text = job.progress()
            context.scene.kinetext.status = text
            if context.workspace is not None:
                context.workspace.status_text_set(f"{text}   (Esc cancels)")
            _redraw(context)
            return {"PASS_THROUGH"}
        self._stop(context)
        return self._finish(context, job)


class KINETEXT_PT_panel(bpy.types.Panel):
    bl_label = "kinetext: text to motion"
    bl_idname = "KINETEXT_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "kinetext"

    def draw(self, context):
        settings = context.scene.kinetext
        layout = self.layout
        layout.prop(settings, "sentence", text="")
        col = layout.column(align=True)
        col.prop(settings, "seconds")
        col.prop(settings, "seed")
        layout.prop(settings, "rig")
        layout.column(align=True).prop(settings, "target", expand=True)
        col = layout.column()
        col.scale_y = 1.4
        running = "job" in _RUNNING
        label = "Generating..." if running else "Generate"
        col.operator(KINETEXT_OT_generate.bl_idname, text=label, icon="ARMATURE_DATA")
        layout.label(text=f"{scene_fps(context.scene):g} fps, from frame {context.scene.frame_current}")
        if settings.status:
            icon = "ERROR" if ("failed" in settings.status or "not found" in settings.status) else "INFO"
            chars = int(context.region.width / (8 * context.preferences.system.ui_scale)) - 4  # ~8 px a character
            for k, chunk in enumerate(_wrap(settings.status, max(chars, 16))):
                layout.label(text=chunk, icon=icon if k == 0 else "BLANK1")


def _wrap(text: str, width: int) -> list:
    out, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            out.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*out, line] if line else out


CLASSES = (KinetextPreferences, KinetextSettings, KINETEXT_OT_generate, KINETEXT_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.kinetext = bpy.props.PointerProperty(type=KinetextSettings)


def unregister():
    job = _RUNNING.pop("job", None)
    if job is not None:
        job.cancel()
        job.cleanup()
    del bpy.types.Scene.kinetext
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
