"""The CMU Graphics Lab motion capture database as 3D joint positions (the Action2Motion layout).

Layout of the unpacked folder (`DIR/cmu-mocap/` of ../shared/data/cmu-mocap-3djoints.tar.xz):
  mocap_3djoints/SS_TT.npy  (frames, 20, 3) float, y-up, CMU length units, one frame per 10 captured frames
  cmu-trials.csv            CMU's index: Subject, Trial #, Motion Description, framerate (capture fps), ...
  pose_clip.csv             motion (SS_TT), action_type: 8 coarse classes for some trials
KIT-ML's `annotations.json` (TMR layout) names CMU trials as "CMU/SUBJECT/SS_TT_poses".

The 20 CMU joints (0 root, 1 upper spine, 2 neck, 3 head, 4-7 left shoulder/elbow/wrist/hand, 8-11 right arm,
12-15 left hip/knee/ankle/toe, 16-19 right leg) become the 21 canonical joints by `to_canonical`:
  root, BT, BUN, the shoulders, elbows, wrists, hips, knees and ankles are the CMU joints of that name
  (upper spine -> BT, head -> BUN); the hands (7, 11) are dropped;
  BLN (lower neck) is the CMU neck joint's median position in the chest frame (upper spine and shoulders) over
  the trial, so the thorax -> neck and neck -> shoulder distances are rigid; the CMU neck point itself is dropped;
  BP (lower back), absent, lies on the root -> upper-spine line, BP_FRACTION of the way up;
  LF/RF (toe tip) are the CMU toe joints; LMrot/RMrot (ball of foot), absent, lie on the ankle -> toe line,
  BALL_FRACTION of the way.
`rigid_bones` then gives every bone of the tree (except the shoulders', which the check treats as non-rigid) its
median length over the trial, keeping each bone's direction: the CMU spine points (root -> upper spine, chest ->
head) span several captured articulations and the toe joint lies beyond the toe articulation, so their distances
change by a few per cent as the body bends; after `rigid_bones` every bone is exactly rigid (the head then lies
on the captured neck-to-head line, at the trial's median distance).
Units: CMU's ASF files declare `length 0.45` (inches), so one unit is 1/0.45 in = 56.444 mm (CMU_UNIT_MM);
a standing subject's head joint is ~29 units = ~1.65 m above the toes (tested).
Axes: the file is y-up and right-handed with +x on the subject's left when it faces +z (tested on 132_23,
"hop on left foot", whose left foot bears the weight), i.e. already the project's convention.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinetext.motion.types import MotionFormatError
from kinetext.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

CMU_UNIT_MM = 25.4 / 0.45  # 56.444 mm
CMU_JOINTS = 20
STORED_EVERY = 10  # one stored frame per 10 captured frames
BP_FRACTION = 0.4  # BP on the root -> upper-spine line (KIT's lower back sits below the thorax)
BALL_FRACTION = 0.7  # ball of foot on the ankle -> toe-tip line
CAPTURE_RATES = (60.0, 120.0)
TRIAL_RE = re.compile(r"^(\d+)_(\d+)$")
# canonical joint <- CMU joint index
_DIRECT = {
    "root": 0,
    "BT": 1,
    "BUN": 3,
    "LS": 4,
    "LE": 5,
    "LW": 6,
    "RS": 8,
    "RE": 9,
    "RW": 10,
    "LH": 12,
    "LK": 13,
    "LA": 14,
    "LF": 15,
    "RH": 16,
    "RK": 17,
    "RA": 18,
    "RF": 19,
}


def trial_id(subject: int | str, trial: int | str) -> str:
    """'SS_TT' as the archive names its files (two digits at least: 02_01, 132_23)."""
    return f"{int(subject):02d}_{int(trial):02d}"


@dataclass(frozen=True)
class CMUTrial:
    id: str
    subject: int
    trial: int
    description: str
    capture_fps: float | None  # 120 or 60 as listed; None when the row has no rate


def read_trials(path: str | Path) -> dict[str, CMUTrial]:
    """cmu-trials.csv -> {trial id: CMUTrial}. A malformed row is an error naming the file, line and field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: CMU trial table not found") from None
    except UnicodeDecodeError as e:
        raise MotionFormatError(f"{p}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    reader = csv.DictReader(text.splitlines())
    need = ("Subject", "Trial #", "Motion Description", "framerate")
    missing = [k for k in need if k not in (reader.fieldnames or [])]
    if missing:
        raise MotionFormatError(f"{p}: header lacks column(s) {missing} (got {reader.fieldnames})")
    out: dict[str, CMUTrial] = {}
    for row in reader:
        line = reader.line_num
        try:
            subject, trial = int(row["Subject"]), int(row["Trial #"])
        except (TypeError, ValueError):
            raise MotionFormatError(
                f"{p}: line {line}: Subject/Trial # must be integers, got {row['Subject']!r}/{row['Trial #']!r}"
            ) from None
        rate_s = (row["framerate"] or "").strip()
        rate: float | None = None
        if rate_s:
            try:
                rate = float(rate_s)
            except ValueError:
                raise MotionFormatError(f"{p}: line {line}: framerate {rate_s!r} is not a number") from None
            if rate not in CAPTURE_RATES:
                raise MotionFormatError(f"{p}: line {line}: framerate {rate_s!r} is not one of 60, 120")
        tid = trial_id(subject, trial)
        if tid in out:
            raise MotionFormatError(f"{p}: line {line}: trial {tid} listed twice")
        out[tid] = CMUTrial(tid, subject, trial, " ".join((row["Motion Description"] or "").split()), rate)
    return out


def read_pose_classes(path: str | Path) -> dict[str, str]:
    """pose_clip.csv -> {trial id: coarse class} ({} when the file is absent)."""
    p = Path(path)
    if not p.exists():
        return {}
    reader = csv.DictReader(p.read_text(encoding="utf-8-sig").splitlines())
    if reader.fieldnames is None or not {"motion", "action_type"} <= set(reader.fieldnames):
        raise MotionFormatError(f"{p}: header must have columns motion, action_type (got {reader.fieldnames})")
    out = {}
    for row in reader:
        m = TRIAL_RE.match((row["motion"] or "").strip())
        if not m:
            raise MotionFormatError(f"{p}: line {reader.line_num}: motion {row['motion']!r} is not SS_TT")
        out[trial_id(*m.groups())] = (row["action_type"] or "").strip()
    return out


@dataclass(frozen=True)
class KitSentence:
    kit_id: str
    text: str
    start: float
    end: float
    duration: float  # the KIT-ML motion's duration (s)


def read_kitml_cmu(path: str | Path) -> dict[str, list[KitSentence]]:
    """KIT-ML annotations.json (TMR layout) -> {CMU trial id: its sentences}; other KIT-ML motions are ignored."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: KIT-ML annotations not found") from None
    except json.JSONDecodeError as e:
        raise MotionFormatError(f"{p}: line {e.lineno}: invalid JSON ({e.msg})") from None
    if not isinstance(data, dict):
        raise MotionFormatError(f"{p}: expected a JSON object keyed by KIT-ML id, got {type(data).__name__}")
    out: dict[str, list[KitSentence]] = {}
    for kid, v in sorted(data.items()):
        path_s = v.get("path", "") if isinstance(v, dict) else ""
        if not isinstance(path_s, str) or not path_s.startswith("CMU/"):
            continue
        name = path_s.rsplit("/", 1)[-1].removesuffix("_poses")
        m = TRIAL_RE.match(name)
        if not m:
            raise MotionFormatError(f"{p}: id {kid}: path {path_s!r} does not name a CMU trial SS_TT")
        try:
            duration = float(v["duration"])
            for a in v["annotations"]:
                text = " ".join(str(a["text"]).split())
                if text:
                    item = KitSentence(kid, text, float(a["start"]), float(a["end"]), duration)
                    out.setdefault(trial_id(*m.groups()), []).append(item)
        except (KeyError, TypeError, ValueError) as e:
            raise MotionFormatError(f"{p}: id {kid}: malformed entry ({type(e).__name__}: {e})") from None
    return out


def read_joints(path: str | Path) -> np.ndarray:
    """One SS_TT.npy -> (frames, 20, 3) float64 in CMU units, checked (shape, finite values, >= 1 frame)."""
    p = Path(path)
    try:
        a = np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise MotionFormatError(f"{p}: not a readable .npy array ({e})") from None
    if a.ndim != 3 or a.shape[1:] != (CMU_JOINTS, 3) or a.shape[0] < 1:
        raise MotionFormatError(f"{p}: shape {a.shape}, expected (frames, {CMU_JOINTS}, 3)")
    if not np.issubdtype(a.dtype, np.floating):
        raise MotionFormatError(f"{p}: dtype {a.dtype}, expected floating point")
    if not np.isfinite(a).all():
        k = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise MotionFormatError(f"{p}: frame {k}: non-finite value")
    return a.astype(np.float64)


def chest_frames(j: np.ndarray) -> np.ndarray:
    """(T, 20, 3) CMU joints -> (T, 3, 3) rotations (columns x, y, z) of the chest: x from the right to the left
    shoulder, y towards the shoulders' midpoint from the upper spine (made orthogonal to x), z = x cross y."""
    x = j[:, 4] - j[:, 8]
    x /= np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-9)
    v = (j[:, 4] + j[:, 8]) / 2 - j[:, 1]
    y = v - (v * x).sum(-1, keepdims=True) * x
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def to_canonical(joints: np.ndarray) -> np.ndarray:
    """(T, 20, 3) CMU units -> (T, 21, 3) float64 mm on the canonical skeleton (placement rules: module doc)."""
    j = np.asarray(joints, dtype=np.float64)
    out = np.empty((j.shape[0], NUM_JOINTS, 3))
    for name, k in _DIRECT.items():
        out[:, JOINT_INDEX[name]] = j[:, k]
    # BLN: the neck joint's median place in the chest frame, so that the shoulders and the thorax keep their
    # distance to it (CMU's shoulders hang rigidly off the upper spine, its neck point does not).
    r = chest_frames(j)
    local = np.einsum("tji,tj->ti", r, j[:, 2] - j[:, 1])
    out[:, JOINT_INDEX["BLN"]] = j[:, 1] + np.einsum("tij,j->ti", r, np.median(local, axis=0))
    out[:, JOINT_INDEX["BP"]] = j[:, 0] + BP_FRACTION * (j[:, 1] - j[:, 0])
    out[:, JOINT_INDEX["LMrot"]] = j[:, 14] + BALL_FRACTION * (j[:, 15] - j[:, 14])
    out[:, JOINT_INDEX["RMrot"]] = j[:, 18] + BALL_FRACTION * (j[:, 19] - j[:, 18])
    return out * CMU_UNIT_MM


def rigid_bones(positions: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """Give every bone (parent -> joint) its median length over the clip (or `lengths[j]`), keeping its
    direction; walked from the root down, so each joint moves with its re-placed parent. Returns (T, 21, 3)
    float64."""
    p = np.asarray(positions, dtype=np.float64)
    par = np.asarray(PARENTS)
    vec = p[:, 1:] - p[:, par[1:]]
    norm = np.linalg.norm(vec, axis=-1)
    if lengths is None:
        lengths = np.concatenate([[0.0], np.median(norm, axis=0)])
    unit = vec / np.maximum(norm, 1e-9)[..., None]
    out = p.copy()
    for j in range(1, NUM_JOINTS):
        out[:, j] = out[:, par[j]] + lengths[j] * unit[:, j - 1]
    return out


def trial_fps(
    trial: CMUTrial | None, frames: int, kit: list[KitSentence], subject_rate: float | None
) -> tuple[float | None, str]:
    """The stored frame rate of a trial (capture rate / 10) and where it came from:
    "kit-ml duration" when KIT-ML gives this trial's duration and frames / duration is within 15 % of 6 or 12;
    else "subject's kit-ml durations" when `subject_rate` (the rate KIT-ML's durations give every annotated trial
    of this subject, where they all contradict the table) is set; else "table"; (None, why) when none applies."""
    for s in kit:
        if s.duration > 0:
            r = frames / s.duration
            for cand in CAPTURE_RATES:
                if abs(r - cand / STORED_EVERY) <= 0.15 * cand / STORED_EVERY:
                    return cand / STORED_EVERY, "kit-ml duration"
    if subject_rate is not None:
        return subject_rate / STORED_EVERY, "subject's kit-ml durations"
    if trial is None:
        return None, "not listed in cmu-trials.csv (no frame rate, no description)"
    if trial.capture_fps is None:
        return None, "no framerate in cmu-trials.csv"
    return trial.capture_fps / STORED_EVERY, "table"


def subject_rates(
    trials: dict[str, CMUTrial], kit: dict[str, list[KitSentence]], frames: dict[str, int], min_trials: int = 3
) -> dict[int, float]:
    """Subjects whose table rate KIT-ML's durations contradict on every annotated trial (>= min_trials of them):
    {subject: the capture rate the durations give}. KIT-ML's durations come from its own conversion of the
    captures, so they are evidence of the rate independent of the table (docs/data-card.md, CMU)."""
    votes: dict[int, list[tuple[float | None, float]]] = {}
    for tid, sents in kit.items():
        t = trials.get(tid)
        if t is None or tid not in frames or not sents or sents[0].duration <= 0:
            continue
        r = frames[tid] / sents[0].duration * STORED_EVERY
        got = min(CAPTURE_RATES, key=lambda c: abs(r - c))
        if abs(r - got) > 0.15 * got:
            continue
        votes.setdefault(t.subject, []).append((t.capture_fps, got))
    out = {}
    for subject, v in votes.items():
        rates = {g for _, g in v}
        if len(v) >= min_trials and len(rates) == 1 and all(tab != g for tab, g in v):
            out[subject] = rates.pop()
    return out
