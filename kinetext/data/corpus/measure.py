"""What a clip's motion actually does: displacement, heading change, which hand moves, standing or moving.

Pure functions of global joint positions ((T, 21, 3) float mm, y-up, +z forward, +x the character's left at rest).
Angles are about +y; a positive heading change is a turn towards the character's left. Written by hand because
these are a few lines of numpy on the canonical skeleton that no library exposes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from kinetext.skeleton import FEET, HIPS, JOINT_INDEX, SHOULDERS

ROOT = JOINT_INDEX["root"]
CHEST = JOINT_INDEX["BT"]
LEFT_WRIST = JOINT_INDEX["LW"]
RIGHT_WRIST = JOINT_INDEX["RW"]
LEFT_SHOULDER = JOINT_INDEX["LS"]
RIGHT_SHOULDER = JOINT_INDEX["RS"]
HEAD = JOINT_INDEX["BUN"]
LEFT_ANKLE = JOINT_INDEX["LA"]
RIGHT_ANKLE = JOINT_INDEX["RA"]
FOOT_JOINTS = list(FEET)
HEADING_WINDOW_S = 1.0


def _check(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (21, 3) or p.shape[0] < 1:
        raise ValueError(f"positions must be (T>=1, 21, 3), got {p.shape}")
    return p


def forward_vectors(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T, 2) unit facing direction on the ground plane as (x, z), from hips and shoulders."""
    p = _check(positions)
    across = (p[:, HIPS[0]] - p[:, HIPS[1]]) + (p[:, SHOULDERS[0]] - p[:, SHOULDERS[1]])  # character's left
    # forward = across x up: with across = +x and up = +y this is +z.
    fwd = np.stack([-across[:, 2], across[:, 0]], axis=-1)  # (x, z) of cross(across, y)
    norm = np.linalg.norm(fwd, axis=-1, keepdims=True)
    return fwd / np.maximum(norm, 1e-9)


def headings(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T,) unwrapped facing angle in radians (0 = facing +z, positive = turned to the left)."""
    fwd = forward_vectors(positions)
    return np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 1]))


def to_initial_frame(xz: np.ndarray, heading0: float) -> np.ndarray:
    """Ground-plane vectors (..., 2) as (x, z) -> (..., 2) as (left, forward) in a frame facing `heading0`."""
    s, c = np.sin(heading0), np.cos(heading0)
    x, z = xz[..., 0], xz[..., 1]
    forward = s * x + c * z
    left = c * x - s * z
    return np.stack([left, forward], axis=-1)


def local_joints(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T, 21, 3) joints relative to the root's ground point, rotated so each frame faces +z."""
    p = _check(positions)
    h = headings(p)
    rel = p.copy()
    rel[:, :, 0] -= p[:, ROOT : ROOT + 1, 0]
    rel[:, :, 2] -= p[:, ROOT : ROOT + 1, 2]
    s, c = np.sin(h)[:, None], np.cos(h)[:, None]
    x, z = rel[:, :, 0].copy(), rel[:, :, 2].copy()
    rel[:, :, 0] = c * x - s * z
    rel[:, :, 2] = s * x + c * z
    return rel


@dataclass(frozen=True)
class ClipMeasurement:
    """The numbers sentences and exclusions are decided from (mm, degrees, seconds)."""

    seconds: float
    forward_mm: float  # net root displacement along the initial facing
    left_mm: float  # net root displacement to the initial left
    net_mm: float  # straight-line root displacement on the ground
    path_mm: float  # ground-plane length of the root's path
    mean_speed_mm_s: float
    heading_change_deg: float  # end minus start, unwrapped; positive = turned left
    max_abs_heading_deg: float  # largest |heading - start heading| reached
    travel_heading_deg: float  # direction of net displacement relative to the initial facing; +90 = left
    left_hand_mm: float  # path length of the left wrist relative to the chest, in the local frame
    right_hand_mm: float
    left_hand_raise_mm: float  # highest the left wrist gets above the left shoulder (negative: never above)
    right_hand_raise_mm: float
    pose_motion_mm: float  # mean per-joint path length in the local frame: 0 for a frozen pose
    head_lowering_mm: float  # how far the head drops towards the pelvis from its height at the start (a bow)
    # Vertical measurements (the CMU actions: jump, sit, squat, kick, stairs). Not in as_dict() unless full=True,
    # so that the Bandai store's skipped.json keeps its fields.
    standing_root_mm: float = 0.0  # the root's standing height: its 90th-percentile height above the floor
    root_rise_mm: float = 0.0  # highest the root gets above its standing height
    airborne_s: float = 0.0  # longest run of frames with every foot joint above AIRBORNE_MM (both feet off)
    root_drop_mm: float = 0.0  # how far below standing height the root stays for >= HOLD_S (sliding minimum)
    low_s: float = 0.0  # longest run of frames with the root more than LOW_MM below its standing height
    foot_lift_mm: float = 0.0  # highest an ankle gets above the floor
    vertical_travel_mm: float = 0.0  # root height over the floor at the end minus at the start (1 s windows)
    # The root's ground path split by each frame's own facing (so back-and-forth and turning do not cancel out):
    lateral_path_mm: float = 0.0  # sum of |sideways steps|
    forward_path_mm: float = 0.0  # sum of forward steps
    backward_path_mm: float = 0.0  # sum of backward steps

    def as_dict(self, full: bool = False) -> dict[str, float]:
        d = asdict(self)
        if not full:
            d = {k: v for k, v in d.items() if k not in VERTICAL_FIELDS}
        return {k: round(float(v), 2) for k, v in d.items()}


VERTICAL_FIELDS = (
    "standing_root_mm",
    "root_rise_mm",
    "airborne_s",
    "root_drop_mm",
    "low_s",
    "foot_lift_mm",
    "vertical_travel_mm",
    "lateral_path_mm",
    "forward_path_mm",
    "backward_path_mm",
)
AIRBORNE_MM = 60.0  # every foot joint higher than this above the floor: the body is in the air
LOW_MM = 200.0  # the root this far below its standing height: sitting or squatting
HOLD_S = 0.5  # a drop that stays: held at least this long


def _path_by_facing(root_xz: np.ndarray, h: np.ndarray) -> tuple[float, float, float]:
    """(lateral, forward, backward) path lengths of the root's steps, each step in its frame's facing."""
    if len(root_xz) < 2:
        return 0.0, 0.0, 0.0
    d = np.diff(root_xz, axis=0)
    hm = (h[1:] + h[:-1]) / 2
    local = to_initial_frame(d, hm)  # per-step (left, forward)
    fwd = local[:, 1]
    return float(np.abs(local[:, 0]).sum()), float(fwd[fwd > 0].sum()), float(-fwd[fwd < 0].sum())


def _longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for v in mask:
        run = run + 1 if v else 0
        best = max(best, run)
    return best


def end_headings(positions: np.ndarray, fps: float, window_s: float = HEADING_WINDOW_S) -> tuple[float, float]:
    """Facing at the start and at the end (radians, unwrapped), each averaged over `window_s` (at most a quarter
    of the clip) so that the hip and shoulder sway of a gait does not decide it."""
    h = headings(positions)
    n = int(max(1, min(round(window_s * fps), len(h) // 4)))
    return float(h[:n].mean()), float(h[-n:].mean())


def measure(positions: np.ndarray, fps: float) -> ClipMeasurement:
    """Measure one clip; `fps` converts frames to seconds and sizes the heading windows."""
    p = _check(positions)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    T = p.shape[0]
    h = headings(p)
    h0, h1 = end_headings(p, fps)
    root_xz = p[:, ROOT, [0, 2]]
    net = to_initial_frame(root_xz[-1] - root_xz[0], h0)
    steps = np.linalg.norm(np.diff(root_xz, axis=0), axis=-1)
    path = float(steps.sum())
    seconds = T / fps
    local = local_joints(p)
    chest = local[:, CHEST]

    def hand_path(wrist: int) -> float:
        rel = local[:, wrist] - chest
        return float(np.linalg.norm(np.diff(rel, axis=0), axis=-1).sum())

    def raise_height(wrist: int, shoulder: int) -> float:
        return float((p[:, wrist, 1] - p[:, shoulder, 1]).max())

    head_above_root = p[:, HEAD, 1] - p[:, ROOT, 1]
    n_ref = int(round(HEADING_WINDOW_S * fps / 2))
    joint_paths = np.linalg.norm(np.diff(local, axis=0), axis=-1).sum(axis=0)
    net_norm = float(np.hypot(net[0], net[1]))
    floor = float(p[:, FOOT_JOINTS, 1].min())
    root_y = p[:, ROOT, 1] - floor
    standing = float(np.percentile(root_y, 90))
    hold = int(max(1, min(round(HOLD_S * fps), T)))
    held = np.lib.stride_tricks.sliding_window_view(root_y, hold).max(axis=-1)  # the lowest level held `hold` frames
    lowest_foot = p[:, FOOT_JOINTS, 1].min(axis=1) - floor
    n_end = int(max(1, min(round(HEADING_WINDOW_S * fps), T // 4 if T >= 4 else 1)))
    lateral, forward, backward = _path_by_facing(root_xz, h)
    return ClipMeasurement(
        seconds=seconds,
        forward_mm=float(net[1]),
        left_mm=float(net[0]),
        net_mm=net_norm,
        path_mm=path,
        mean_speed_mm_s=path / max(seconds - 1.0 / fps, 1e-9) if T > 1 else 0.0,
        heading_change_deg=float(np.degrees(h1 - h0)),
        max_abs_heading_deg=float(np.degrees(np.abs(h - h0).max())),
        travel_heading_deg=float(np.degrees(np.arctan2(net[0], net[1]))) if net_norm > 1e-6 else 0.0,
        left_hand_mm=hand_path(LEFT_WRIST),
        right_hand_mm=hand_path(RIGHT_WRIST),
        left_hand_raise_mm=raise_height(LEFT_WRIST, LEFT_SHOULDER),
        right_hand_raise_mm=raise_height(RIGHT_WRIST, RIGHT_SHOULDER),
        pose_motion_mm=float(joint_paths.mean()),
        head_lowering_mm=float(head_above_root[: max(1, n_ref)].mean() - head_above_root.min()),
        standing_root_mm=standing,
        root_rise_mm=float(root_y.max() - standing),
        airborne_s=_longest_run(lowest_foot > AIRBORNE_MM) / fps,
        root_drop_mm=float(standing - held.min()),
        low_s=_longest_run(root_y < standing - LOW_MM) / fps,
        foot_lift_mm=float((p[:, [LEFT_ANKLE, RIGHT_ANKLE], 1] - floor).max()),
        vertical_travel_mm=float(root_y[-n_end:].mean() - root_y[:n_end].mean()),
        lateral_path_mm=lateral,
        forward_path_mm=forward,
        backward_path_mm=backward,
    )
