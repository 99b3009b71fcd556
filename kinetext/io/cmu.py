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
import math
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


MAX_TABLE_BYTES = 16 * 2**20  # cmu-trials.csv is 0.2 MB, pose_clip.csv a few kB
MAX_ANNOTATIONS_BYTES = 256 * 2**20  # KIT-ML's annotations.json (all 6,018 motions) is ~3 MB
MAX_FRAMES = 1_000_000  # stored frames (one per 10 captured): 23 hours at 12 fps; the longest trial has ~2,300


def _text(path: Path, what: str, max_bytes: int) -> str:
    """A table's text: regular file, at most `max_bytes`, UTF-8 (a BOM dropped); one MotionFormatError else."""
    from kinetext.io.textfile import read_utf8

    return read_utf8(path, what, max_bytes).removeprefix("\ufeff")


def _rows(text: str) -> csv.DictReader:
    return csv.DictReader(text.splitlines())


def _csv_error(path: Path, reader: csv.DictReader, e: csv.Error) -> MotionFormatError:
    # e.g. a field over csv's 131,072-character limit
    return MotionFormatError(f"{path}: line {reader.line_num}: not a readable CSV row ({str(e)[:120]})")


def read_trials(path: str | Path) -> dict[str, CMUTrial]:
    """cmu-trials.csv -> {trial id: CMUTrial}. A malformed row is an error naming the file, line and field."""
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        raise FileNotFoundError(f"{p}: CMU trial table not found")
    reader = _rows(_text(p, "CMU trial table", MAX_TABLE_BYTES))
    need = ("Subject", "Trial #", "Motion Description", "framerate")
    try:
        missing = [k for k in need if k not in (reader.fieldnames or [])]
        if missing:
            raise MotionFormatError(f"{p}: header lacks column(s) {missing} (got {str(reader.fieldnames)[:200]})")
        out: dict[str, CMUTrial] = {}
        for row in reader:
            out_row = _trial_row(p, reader.line_num, row)
            if out_row.id in out:
                raise MotionFormatError(f"{p}: line {reader.line_num}: trial {out_row.id} listed twice")
            out[out_row.id] = out_row
    except csv.Error as e:
        raise _csv_error(p, reader, e) from None
    return out


def _trial_row(p: Path, line: int, row: dict) -> CMUTrial:
    try:
        subject, trial = int(row["Subject"]), int(row["Trial #"])
        if not (0 <= subject < 10_000 and 0 <= trial < 10_000):
            raise ValueError
    except (TypeError, ValueError):
        raise MotionFormatError(
            f"{p}: line {line}: Subject/Trial # must be whole numbers 0..9999, got "
            f"{str(row['Subject'])[:40]!r}/{str(row['Trial #'])[:40]!r}"
        ) from None
    rate_s = (row["framerate"] or "").strip()
    rate: float | None = None
    if rate_s:
        try:
            rate = float(rate_s)
        except ValueError:
            raise MotionFormatError(f"{p}: line {line}: framerate {rate_s[:40]!r} is not a number") from None
        if rate not in CAPTURE_RATES:
            raise MotionFormatError(f"{p}: line {line}: framerate {rate_s[:40]!r} is not one of 60, 120")
    description = " ".join((row["Motion Description"] or "").split())[:1000]
    return CMUTrial(trial_id(subject, trial), subject, trial, description, rate)


def read_pose_classes(path: str | Path) -> dict[str, str]:
    """pose_clip.csv -> {trial id: coarse class} ({} when the file is absent)."""
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return {}
    reader = _rows(_text(p, "CMU pose class table", MAX_TABLE_BYTES))
    out = {}
    try:
        if reader.fieldnames is None or not {"motion", "action_type"} <= set(reader.fieldnames):
            raise MotionFormatError(
                f"{p}: header must have columns motion, action_type (got {str(reader.fieldnames)[:200]})"
            )
        for row in reader:
            m = TRIAL_RE.match((row["motion"] or "").strip())
            if not m:
                raise MotionFormatError(f"{p}: line {reader.line_num}: motion {str(row['motion'])[:40]!r} is not SS_TT")
            out[trial_id(*m.groups())] = (row["action_type"] or "").strip()[:100]
    except csv.Error as e:
        raise _csv_error(p, reader, e) from None
    return out


@dataclass(frozen=True)
class KitSentence:
    kit_id: str
    text: str
    start: float
    end: float
    duration: float  # the KIT-ML motion's duration (s)


MAX_DURATION_S = 24 * 3600.0


def _seconds(v: object, what: str, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise MotionFormatError(f"{where}: {what} must be a number of seconds, got {str(v)[:40]!r}")
    try:
        x = float(v)
    except (ValueError, OverflowError):
        raise MotionFormatError(f"{where}: {what} must be a number of seconds, got {str(v)[:40]!r}") from None
    if not (math.isfinite(x) and 0 <= x <= MAX_DURATION_S):
        raise MotionFormatError(f"{where}: {what} must be finite seconds in 0..{MAX_DURATION_S:g}, got {x}")
    return x


def read_kitml_cmu(path: str | Path) -> dict[str, list[KitSentence]]:
    """KIT-ML annotations.json (TMR layout) -> {CMU trial id: its sentences}; other KIT-ML motions are ignored.
    Sentences are cleaned by `kinetext.text.words.validate_sentence` (one without words is dropped; any other
    refusal, or " | " (the store's separator of KIT-ML sentences), names the file, the id and the sentence);
    durations and times must be finite seconds."""
    from kinetext.io.textfile import read_utf8
    from kinetext.text.words import EmptySentenceError, SentenceError, validate_sentence

    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        raise FileNotFoundError(f"{p}: KIT-ML annotations not found")
    try:
        data = json.loads(read_utf8(p, "KIT-ML annotations file", MAX_ANNOTATIONS_BYTES))
    except json.JSONDecodeError as e:
        raise MotionFormatError(f"{p}: line {e.lineno}: invalid JSON ({e.msg})") from None
    except RecursionError:
        raise MotionFormatError(f"{p}: JSON nested too deeply") from None
    except ValueError as e:  # a 5,000-digit number; MotionFormatError (a ValueError) passes as it is
        if isinstance(e, MotionFormatError):
            raise
        raise MotionFormatError(f"{p}: invalid JSON ({str(e)[:120]})") from None
    if not isinstance(data, dict):
        raise MotionFormatError(f"{p}: expected a JSON object keyed by KIT-ML id, got {type(data).__name__}")
    out: dict[str, list[KitSentence]] = {}
    for kid, v in sorted(data.items()):
        path_s = v.get("path", "") if isinstance(v, dict) else ""
        if not isinstance(path_s, str) or not path_s.startswith("CMU/"):
            continue
        where = f"{p}: id {kid[:40]}"
        name = path_s.rsplit("/", 1)[-1].removesuffix("_poses")
        m = TRIAL_RE.match(name)
        if not m or len(name) > 12:
            raise MotionFormatError(f"{where}: path {path_s[:80]!r} does not name a CMU trial SS_TT")
        if not isinstance(v.get("annotations"), list):
            raise MotionFormatError(f"{where}: field 'annotations' must be a list")
        duration = _seconds(v.get("duration"), "duration", where)
        for k, a in enumerate(v["annotations"]):
            if not isinstance(a, dict):
                raise MotionFormatError(f"{where}: annotation {k} must be an object, got {type(a).__name__}")
            try:
                text = validate_sentence(a.get("text"))
            except EmptySentenceError:
                continue
            except SentenceError as e:
                raise MotionFormatError(f"{where}: annotation {k}: {e}") from None
            if "|" in text:
                raise MotionFormatError(f"{where}: annotation {k}: '|' is not allowed in a sentence: {text[:60]!r}")
            start = _seconds(a.get("start"), f"annotation {k} start", where)
            end = _seconds(a.get("end"), f"annotation {k} end", where)
            out.setdefault(trial_id(*m.groups()), []).append(KitSentence(kid, text, start, end, duration))
    return out


def npy_frames(path: str | Path) -> int:
    """The frame count of a joints .npy from its header alone (nothing else is read); MotionFormatError when the
    file is not a regular file, not a .npy of real numbers shaped (frames, 20, 3), or claims over MAX_FRAMES."""
    from kinetext.io.positions import npy_header

    return npy_header(Path(path), "CMU joints file", (CMU_JOINTS, 3), MAX_FRAMES)[0][0]


def read_joints(path: str | Path) -> np.ndarray:
    """One SS_TT.npy -> (frames, 20, 3) float64 in CMU units, checked (shape, finite values, >= 1 frame).
    The header is checked first (`kinetext.io.positions.npy_header`: regular file, real numbers, shape, at most
    MAX_FRAMES frames, the data all there), then the data read through a memory map; never unpickled."""
    from kinetext.io.positions import read_npy_array

    return read_npy_array(Path(path), "CMU joints file", (CMU_JOINTS, 3), MAX_FRAMES)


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
