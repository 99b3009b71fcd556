"""Physical plausibility of motions: rigid bones, feet that do not skate, the floor, acceleration and jerk.

Pure numpy on `(T, 21, 3)` global positions in mm, y-up, floor at y = 0, with the motion's fps. Every measure is in
units that do not depend on the frame rate (mm, mm/s, m/s², m/s³) except the per-frame slide, which is also given
in mm per frame at the motion's own rate (how the literature states it).

- Bone-length variation: per clip and bone, max - min of the bone's length over the clip (mm); a clip's value is
  its worst bone (`bone_var_max`) and its median bone (`bone_var_median`).
- Foot skating, after GMD (Karunratanakul et al. 2023) and OmniControl (Xie et al. 2024): a toe joint (LF, RF) is
  in contact between frames t and t+1 when its height is below `contact_height_mm` (50 mm) in both frames; it
  skates there when its horizontal speed exceeds `skate_speed_mm_s` (500 mm/s, GMD's 2.5 cm per frame at 20 fps)
  both over that step and averaged over a `skate_window_s` (0.25 s, GMD's 5 frames at 20 fps) centred window.
  `skate_ratio`: the share of steps in which either foot skates (GMD's number); `skate_contact_share`: the share
  of contact steps (both feet pooled) that skate; `slide_mm_frame_median` / `slide_mm_s_mean`: the horizontal
  displacement of a foot in contact, per frame (median) and per second (mean), pooled over both feet.
- Floor: `penetration_mm`, how far the lowest joint of a clip goes below y = 0 (0 if never); `float_mm`, the median
  over frames of the lowest joint's height (a standing or walking body keeps one foot near 0; a floating one does
  not); `float_share`, the share of frames whose lowest joint is above `float_height_mm` (100 mm).
- Acceleration and jerk: second and third finite differences of every joint's position times fps² / fps³, their
  norms in m/s² and m/s³, pooled over joints and frames: mean, median (p50) and p95.
`summarise(motions, fps)` averages the per-clip values over clips (pooled distributions for acceleration and
jerk); `plausibility_table(rows)` lays out a report table, ground truth's row first.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from kinetext.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

TOES = (JOINT_INDEX["LF"], JOINT_INDEX["RF"])


@dataclass(frozen=True)
class PlausibilityConfig:
    contact_height_mm: float = 50.0
    skate_speed_mm_s: float = 500.0
    skate_window_s: float = 0.25
    float_height_mm: float = 100.0


COLUMNS: tuple[tuple[str, str], ...] = (  # (key, column title)
    ("bone_var_max", "bone Δ max (mm)"),
    ("bone_var_median", "bone Δ median (mm)"),
    ("skate_ratio", "skate ratio"),
    ("skate_contact_share", "skating contacts"),
    ("slide_mm_frame_median", "slide (mm/frame)"),
    ("slide_mm_s_mean", "slide mean (mm/s)"),
    ("penetration_mm", "below floor (mm)"),
    ("float_mm", "lowest joint (mm)"),
    ("float_share", "floating frames"),
    ("accel_mean", "accel mean (m/s²)"),
    ("accel_p95", "accel p95 (m/s²)"),
    ("jerk_mean", "jerk mean (m/s³)"),
    ("jerk_p95", "jerk p95 (m/s³)"),
)


def _check(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"positions must be (frames, {NUM_JOINTS}, 3), got {p.shape}")
    if len(p) < 1 or not np.isfinite(p).all():
        raise ValueError("positions must have at least one frame and be finite")
    return p


def bone_lengths(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T, 20) length of the bone ending at each non-root joint (mm)."""
    p = np.asarray(positions, dtype=np.float64)
    return np.linalg.norm(p[:, 1:] - p[:, list(PARENTS[1:])], axis=-1)


def bone_variation(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (20,) max - min of each bone's length over the clip (mm)."""
    lengths = bone_lengths(_check(positions))
    return lengths.max(axis=0) - lengths.min(axis=0)


def foot_skating(positions: np.ndarray, fps: float, config: PlausibilityConfig = PlausibilityConfig()) -> dict:
    """GMD's skating ratio and the slide of feet in contact (see the module docstring) for one clip.

    Returns {"skate_ratio", "skate_contact_share", "contact_steps", "slides_mm" (per contact step, both feet)}."""
    p = _check(positions)
    if len(p) < 2:
        return {"skate_ratio": 0.0, "skate_contact_share": 0.0, "contact_steps": 0, "slides_mm": np.zeros(0)}
    feet = p[:, list(TOES)]  # (T, 2, 3)
    step = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1)  # (T-1, 2) mm per frame
    speed = step * fps
    window = max(1, int(round(config.skate_window_s * fps)))
    avg = uniform_filter1d(speed, size=window, axis=0, mode="nearest")
    low = feet[..., 1] < config.contact_height_mm
    contact = low[:-1] & low[1:]
    skating = contact & (speed > config.skate_speed_mm_s) & (avg > config.skate_speed_mm_s)
    n_contact = int(contact.sum())
    return {
        "skate_ratio": float(skating.any(axis=1).mean()),
        "skate_contact_share": float(skating.sum() / n_contact) if n_contact else 0.0,
        "contact_steps": n_contact,
        "slides_mm": step[contact],
    }


def body_of_action(positions: np.ndarray, fps: float, config: PlausibilityConfig = PlausibilityConfig()) -> dict:
    """The body figures reported per action beside captured motion (docs/evaluation.md "Body per action"):
    `skate` the share of toe steps within `contact_height_mm` of the floor in both frames that move faster than
    `skate_speed_mm_s` (the field's height-based definition, no window: a foot that slides is still on the floor);
    `float_mm` the median lowest-joint height; `toe_p95_mm` the 95th percentile of the toes' height; `jerk_mean`."""
    p = _check(positions)
    feet = p[:, list(TOES)]
    low = feet[..., 1] < config.contact_height_mm
    contact = low[:-1] & low[1:]
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
    _, jerk = derivatives(p, fps) if len(p) >= 4 else (None, np.zeros(1))
    return {
        "skate": float((speed[contact] > config.skate_speed_mm_s).mean()) if contact.any() else float("nan"),
        "float_mm": float(np.median(p[..., 1].min(axis=1))),
        "toe_p95_mm": float(np.percentile(feet[..., 1], 95)),
        "jerk_mean": float(jerk.mean()),
    }


def floor_contact(positions: np.ndarray, config: PlausibilityConfig = PlausibilityConfig()) -> dict[str, float]:
    """{"penetration_mm", "float_mm", "float_share"} for one clip (see the module docstring)."""
    lowest = _check(positions)[..., 1].min(axis=1)
    return {
        "penetration_mm": float(max(0.0, -lowest.min())),
        "float_mm": float(np.median(lowest)),
        "float_share": float((lowest > config.float_height_mm).mean()),
    }


def derivatives(positions: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration (m/s²) and jerk (m/s³) magnitudes of every joint, (T-2, 21) and (T-3, 21)."""
    p = _check(positions) / 1000.0
    acc = np.diff(p, n=2, axis=0) * fps**2
    jerk = np.diff(p, n=3, axis=0) * fps**3
    return np.linalg.norm(acc, axis=-1), np.linalg.norm(jerk, axis=-1)


def clip_measures(positions: np.ndarray, fps: float, config: PlausibilityConfig = PlausibilityConfig()) -> dict:
    """Every per-clip number, plus the raw slides, accelerations and jerks for pooling."""
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    var = bone_variation(positions)
    skate = foot_skating(positions, fps, config)
    acc, jerk = derivatives(positions, fps)
    return {
        "bone_var_max": float(var.max()),
        "bone_var_median": float(np.median(var)),
        "skate_ratio": skate["skate_ratio"],
        "skate_contact_share": skate["skate_contact_share"],
        **floor_contact(positions, config),
        "_slides": skate["slides_mm"],
        "_accel": acc.ravel(),
        "_jerk": jerk.ravel(),
    }


def _stats(x: np.ndarray, prefix: str) -> dict[str, float]:
    if x.size == 0:
        return {f"{prefix}_mean": float("nan"), f"{prefix}_p50": float("nan"), f"{prefix}_p95": float("nan")}
    return {
        f"{prefix}_mean": float(x.mean()),
        f"{prefix}_p50": float(np.median(x)),
        f"{prefix}_p95": float(np.percentile(x, 95)),
    }


def summarise(
    motions: Sequence[np.ndarray], fps: float, config: PlausibilityConfig = PlausibilityConfig()
) -> dict[str, float]:
    """Per-clip measures averaged over clips; slides, accelerations and jerks pooled over clips. The function to
    call on a list of generated motions (and on their ground truth, for the reference row)."""
    if len(motions) == 0:
        raise ValueError("no motions to measure")
    per = [clip_measures(m, fps, config) for m in motions]
    out = {k: float(np.mean([c[k] for c in per])) for k in per[0] if not k.startswith("_")}
    out["bone_var_worst"] = float(max(c["bone_var_max"] for c in per))
    out["penetration_worst_mm"] = float(max(c["penetration_mm"] for c in per))
    slides = np.concatenate([c["_slides"] for c in per])
    out["slide_mm_frame_median"] = float(np.median(slides)) if slides.size else 0.0
    out["slide_mm_s_mean"] = float(slides.mean() * fps) if slides.size else 0.0
    out |= _stats(np.concatenate([c["_accel"] for c in per]), "accel")
    out |= _stats(np.concatenate([c["_jerk"] for c in per]), "jerk")
    out["clips"] = float(len(per))
    return out


def plausibility_table(name: str, title: str, rows: Mapping[str, Mapping[str, float]], notes: Sequence[str] = ()):
    """A report table: one row per motion set (ground truth's first, as given), the COLUMNS as columns."""
    from kinetext.evaluation.report import Table

    body = [[method, *[float(vals.get(k, float("nan"))) for k, _ in COLUMNS]] for method, vals in rows.items()]
    return Table(name, title, ["Method", *[t for _, t in COLUMNS]], body, notes=list(notes))


TABLE_NOTE = (
    "bone Δ: max - min of a bone's length within a clip (worst bone / median bone), averaged over clips. Skate "
    "ratio: GMD's share of frames in which a toe below 50 mm slides faster than 0.5 m/s; skating contacts: the "
    "same, as a share of the contact steps; slide: a toe's horizontal step while below 50 mm. Below floor: the "
    "lowest joint's depth under y = 0; lowest joint: its median height; floating: frames with every joint above "
    "100 mm. Acceleration / jerk: per joint and frame, pooled. docs/evaluation.md gives the definitions."
)
