"""Resampling a motion: to the store's frame rate (12.5 Hz by default, the paper's rate), and to an output's.

`resample_positions` (datasets): exact decimation where the source rate is an integer multiple of the target
(KIT 100 Hz -> every 8th frame); otherwise linear interpolation at the target instants (Bandai 30 fps -> 12.5 Hz).
Readers that have joint rotations (BVH) resample those instead (slerp, see kinetext.io.bvh), which keeps bones
rigid.

`resample_body` (exports, `--fps`): a rigid body (every bone the same length in every frame, as the generator's fit
makes it) is solved into joint rotations (`kinetext.motion.pose`, rig kinetext), the root position is interpolated
by a cubic spline (scipy CubicSpline) and every joint's rotation by a quaternion spline (scipy RotationSpline:
smooth, and through every source rotation), and forward kinematics gives the positions back, so the bones stay
exactly as long. A foot that stands still between two source frames (it moves under `STILL_MM`) is held still at
the new frames in between too (`hold_feet`: the knee by two-bone IK). A motion
whose bones change length (`--no-fit`) is interpolated joint by joint (CubicSpline). Output frames cover the same
time span from frame 0; where an output instant is a source instant, the output frame is the source frame.
"""

from __future__ import annotations

import numpy as np

from kinetext.motion.types import Motion

DEFAULT_FPS = 12.5
_RATIO_TOL = 1e-6


def integer_ratio(src_fps: float, dst_fps: float) -> int | None:
    """src/dst when it is a whole number (within 1e-6), else None."""
    if not (src_fps > 0 and dst_fps > 0):
        raise ValueError(f"frame rates must be positive, got {src_fps} -> {dst_fps}")
    r = src_fps / dst_fps
    k = round(r)
    return int(k) if k >= 1 and abs(r - k) < _RATIO_TOL * max(1.0, r) else None


def sample_points(n_src: int, src_fps: float, dst_fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each output frame covering the same span from frame 0: the source frames before/after and the weight
    of the one after, so out = src[i0] * (1 - w) + src[i1] * w."""
    if n_src < 1:
        raise ValueError("cannot resample an empty motion")
    duration = (n_src - 1) / src_fps
    n_out = int(np.floor(duration * dst_fps + 1e-9)) + 1
    t = np.arange(n_out) * (src_fps / dst_fps)  # fractional source frame of each output frame
    i0 = np.minimum(np.floor(t + 1e-9).astype(np.int64), n_src - 1)
    i1 = np.minimum(i0 + 1, n_src - 1)
    w = np.clip(t - i0, 0.0, 1.0)
    return i0, i1, w


def resample_positions(positions: np.ndarray, src_fps: float, dst_fps: float = DEFAULT_FPS) -> np.ndarray:
    """(T, ...) samples at src_fps -> (T', ...) at dst_fps, covering the same time span from frame 0."""
    p = np.asarray(positions)
    if p.shape[0] < 1:
        raise ValueError("cannot resample an empty motion")
    k = integer_ratio(src_fps, dst_fps)
    if k is not None:
        return p[::k].copy()
    i0, i1, w = sample_points(p.shape[0], src_fps, dst_fps)
    w = w.reshape((-1,) + (1,) * (p.ndim - 1))
    out = p[i0] * (1.0 - w) + p[i1] * w
    return out.astype(p.dtype, copy=False)


def resample(motion: Motion, fps: float = DEFAULT_FPS) -> Motion:
    """A Motion at `fps` (the same object's data when the rate already matches)."""
    if abs(motion.fps - fps) < _RATIO_TOL * fps:
        return motion
    out = resample_positions(motion.positions, motion.fps, fps)
    return Motion(out, fps=fps, name=motion.name, meta={**motion.meta, "source_fps": motion.fps})


RIGID_MM = 1.0  # a motion whose bones change length by more than this is not a rigid body
STILL_MM = 2.0  # a foot moving less than this between two source frames stands still
HOLD_FADE_S = 0.1  # the held foot's correction fades in and out over this long around a contact


def output_times(n_src: int, src_fps: float, dst_fps: float) -> np.ndarray:
    """The instants (s) of the output frames covering a source of n_src frames from frame 0."""
    if n_src < 1:
        raise ValueError("cannot resample an empty motion")
    duration = (n_src - 1) / src_fps
    return np.arange(int(np.floor(duration * dst_fps + 1e-9)) + 1) / dst_fps


def is_rigid(positions: np.ndarray, tol_mm: float = RIGID_MM) -> bool:
    from kinetext.skeleton import KIT

    lengths = KIT.bone_lengths(np.asarray(positions, dtype=np.float64))
    return bool(np.all(lengths.max(axis=0) - lengths.min(axis=0) <= tol_mm))


def still_feet(positions: np.ndarray, tol_mm: float = STILL_MM) -> np.ndarray:
    """(T, 21, 3) -> (T-1, 2) bool: did the left / right foot move less than tol_mm on the floor from frame t to
    t + 1 (the mean of ball and toe, horizontally: the point `foot_lock` plants)."""
    from kinetext.motion.foot_lock import LEGS

    p = np.asarray(positions, dtype=np.float64)
    out = np.zeros((max(len(p) - 1, 0), 2), dtype=bool)
    for side, (_, _, _, ball, toe) in enumerate(LEGS):
        point = 0.5 * (p[:, ball, [0, 2]] + p[:, toe, [0, 2]])
        out[:, side] = np.linalg.norm(np.diff(point, axis=0), axis=-1) < tol_mm
    return out


def resample_body(positions: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """(T, 21, 3) mm at src_fps -> (T', 21, 3) float32 at dst_fps (module docstring)."""
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline

    from kinetext.motion.pose import KIT_RIG, Pose, solve
    from kinetext.skeleton import KIT

    p = np.asarray(positions, dtype=np.float64)
    if not (np.isfinite(src_fps) and np.isfinite(dst_fps) and src_fps > 0 and dst_fps > 0):
        raise ValueError(f"frame rates must be positive, got {src_fps} -> {dst_fps}")
    t_out = output_times(len(p), src_fps, dst_fps)
    if abs(src_fps - dst_fps) < _RATIO_TOL * dst_fps:
        return p.astype(np.float32)
    if len(p) == 1:
        return p[:1].astype(np.float32)
    t_src = np.arange(len(p)) / src_fps
    t_out = np.minimum(t_out, t_src[-1])
    if not is_rigid(p):
        return CubicSpline(t_src, p, axis=0)(t_out).astype(np.float32)
    pose = solve(KIT_RIG, p)
    local = np.empty((len(t_out),) + pose.local.shape[1:])
    for j in range(pose.local.shape[1]):
        local[:, j] = RotationSpline(t_src, Rotation.from_matrix(pose.local[:, j]))(t_out).as_matrix()
    root = CubicSpline(t_src, pose.root, axis=0)(t_out)
    out = Pose(KIT_RIG, root, local, pose.offsets).kit_positions()
    lengths = np.median(KIT.bone_lengths(p), axis=0)
    return hold_feet(out, p, t_out * src_fps, lengths, round(HOLD_FADE_S * dst_fps)).astype(np.float32)


def hold_feet(out: np.ndarray, src: np.ndarray, at: np.ndarray, lengths: np.ndarray, fade: int) -> np.ndarray:
    """Rigid positions `out` (T', 21, 3) sampled at fractional source frames `at` of `src` (T, 21, 3) -> the same
    with each foot, wherever it stands still in the source (`still_feet`), moved horizontally onto the source's
    foot point (linear between the two source frames) by `pin_feet`."""
    res = np.asarray(out, dtype=np.float64)
    if len(src) < 2:
        return res.copy()
    still = still_feet(src)
    k = np.clip(np.floor(at + 1e-6).astype(np.int64), 0, len(src) - 2)
    on_source = np.abs(at - np.round(at)) < 1e-6
    contacts = still[k] | (on_source[:, None] & still[np.maximum(k - 1, 0)])
    point = foot_points(src)
    targets = np.stack(
        [np.stack([np.interp(at, np.arange(len(src)), point[:, s, c]) for c in range(2)], -1) for s in range(2)], 1
    )
    return pin_feet(res, contacts, targets, lengths, fade)


def foot_points(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T, 2, 2): each foot's point on the floor (x, z of the mean of ball and toe), left then right."""
    from kinetext.motion.foot_lock import LEGS

    p = np.asarray(positions, dtype=np.float64)
    return np.stack([0.5 * (p[:, leg[3], [0, 2]] + p[:, leg[4], [0, 2]]) for leg in LEGS], axis=1)


def pin_feet(out: np.ndarray, contacts: np.ndarray, targets: np.ndarray, lengths: np.ndarray, fade: int) -> np.ndarray:
    """Rigid positions (T, 21, 3) with each foot, where `contacts` (T, 2) says, moved horizontally so that its floor
    point (`foot_points`) is at `targets` (T, 2, 2): the ankle by two-bone IK from the hip (pole: the knee), the ball
    and toe carried along, so bones keep their lengths; the move fades in and out over `fade` frames around each
    contact."""
    from kinetext.motion.foot_lock import LEGS
    from kinetext.motion.skeleton_fit import two_bone_ik

    res = np.asarray(out, dtype=np.float64).copy()
    frames = np.arange(len(res))
    point = foot_points(res)
    for side, (hip, knee, ankle, ball, toe) in enumerate(LEGS):
        hold = np.flatnonzero(contacts[:, side])
        if not hold.size:
            continue
        delta = targets[:, side] - point[:, side]
        pos = np.clip(np.searchsorted(hold, frames), 1, len(hold)) - 1  # nearest held frames before / after
        dist = np.minimum(np.abs(frames - hold[pos]), np.abs(frames - hold[np.minimum(pos + 1, len(hold) - 1)]))
        w = np.clip(1.0 - dist / (fade + 1.0), 0.0, 1.0)
        active = w > 0
        goal = res[active, ankle].copy()
        goal[:, [0, 2]] += w[active, None] * delta[active]
        mid, end = two_bone_ik(res[active, hip], res[active, knee], goal, lengths[knee - 1], lengths[ankle - 1])
        shift = end - res[active, ankle]
        res[active, knee] = mid
        for j in (ankle, ball, toe):
            res[active, j] += shift
    return res
