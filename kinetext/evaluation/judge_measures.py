"""What the judge measures on a motion: the quantities that tell one action from its neighbours.

Pure functions of global joint positions ((T, 21, 3) float mm, y-up; the canonical skeleton). Unlike the corpus's
own `ClipMeasurement` (which labelled the clips), every quantity here is robust to what a wrong motion does to fool
a summed or extreme measure: joint trajectories are smoothed before their extent is taken (jitter adds nothing), the
floor is the height the feet rest at most of the time (a body sinking through it does not lower it), and per-frame
quantities are reduced by the share of frames they hold for (one brief event does not make a clip that action).
Written by hand: a few lines of numpy/scipy on the canonical skeleton that no library exposes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from kinetext.data.corpus.measure import end_headings, headings, local_joints, to_initial_frame
from kinetext.skeleton import JOINT_INDEX

ROOT = JOINT_INDEX["root"]
CHEST = JOINT_INDEX["BT"]
HEAD = JOINT_INDEX["BUN"]
WRISTS = {"left": JOINT_INDEX["LW"], "right": JOINT_INDEX["RW"]}
SHOULDERS = {"left": JOINT_INDEX["LS"], "right": JOINT_INDEX["RS"]}
KNEES = {"left": JOINT_INDEX["LK"], "right": JOINT_INDEX["RK"]}
ANKLES = {"left": JOINT_INDEX["LA"], "right": JOINT_INDEX["RA"]}
FOOT = {"left": (JOINT_INDEX["LA"], JOINT_INDEX["LMrot"], JOINT_INDEX["LF"]),
        "right": (JOINT_INDEX["RA"], JOINT_INDEX["RMrot"], JOINT_INDEX["RF"])}  # fmt: skip
ALL_FOOT = FOOT["left"] + FOOT["right"]
SMOOTH_S = 0.3  # joint trajectories are averaged over this window before extents and oscillations are taken
SPEED_WINDOW_S = 1.0  # the root's ground speed over this window (a stride or two: the gait's sway cancels)
MOVING_MM_S = 400.0  # root ground speed above this: the body travels
LIFT_MM = 40.0  # a foot whose lowest joint is this far above the floor is off it (flight, jumps)
STEP_MM = 25.0  # a foot lifted this far and set down again is a step (a shuffling walk lifts its feet this far)
SWING_MM = 60.0  # an oscillation reverses only after moving at least this far back (hysteresis)


@dataclass(frozen=True)
class Measures:
    """The judge's quantities (mm, mm/s, degrees, seconds, counts, shares of frames)."""

    seconds: float
    body_motion_mm: float  # largest extent of a joint's smoothed path relative to the root, in its facing (0: a statue)
    median_speed_mm_s: float  # median root ground speed over SPEED_WINDOW_S windows
    moving_share: float  # share of windows whose speed exceeds MOVING_MM_S
    net_mm: float  # straight-line root displacement on the ground
    travel_heading_deg: float  # net displacement's direction relative to the initial facing; +90 = left
    heading_change_deg: float  # end facing minus start facing, unwrapped; positive = left
    max_abs_heading_deg: float  # largest |facing - start facing| reached
    steps: int  # foot lift-offs and touch-downs (each foot leaving the floor and landing again counts one)
    flight_share: float  # share of moving frames with both feet off the floor
    lateral_path_mm: float  # root path sideways to each frame's facing
    forward_path_mm: float
    backward_path_mm: float
    standing_root_mm: float  # the root's height above the floor when standing (90th percentile)
    root_rise_mm: float  # highest the root gets above standing while both feet are off the floor (0 if never)
    airborne_s: float  # longest run of frames with both feet off the floor
    air_speed_mm_s: float  # the root's ground speed over that run (a running stride's flight is fast, a jump's not)
    root_drop_mm: float  # how far below standing the root stays for >= 0.5 s
    low_feet_mm: float  # while the root is lowest: the lowest foot's distance from the floor (|.|: sinking shows)
    sink_mm: float  # how far the lowest foot ever gets below the floor
    kick_mm: float  # highest an ankle gets above the other leg's knee while it is forward of the root
    kick_forward_mm: float  # how far forward of the root that ankle is then
    head_drop_mm: float  # how far the head drops towards the pelvis from its start (a bow)
    head_forward_mm: float  # how far the head moves forward of the pelvis from its start (a bow leans)
    vertical_travel_mm: float  # root height at the end minus at the start (1 s windows)
    # per hand (left, right): path relative to the chest; wrist above the head held; side-to-side reversals while
    # above the chest; reach forward of the shoulder
    left_hand_mm: float
    right_hand_mm: float
    left_above_head_s: float  # longest run of frames with the wrist above the head joint
    right_above_head_s: float
    left_above_chest_s: float  # longest run of frames with the wrist above the chest joint
    right_above_chest_s: float
    left_reversals: int  # side-to-side reversals of the wrist (in the body's frame) while above the chest
    right_reversals: int
    left_reach_mm: float  # furthest the wrist gets forward of its shoulder, at shoulder height +- 250 mm
    right_reach_mm: float
    left_reach_speed_mm_s: float  # fastest forward speed of the wrist relative to the chest
    right_reach_speed_mm_s: float
    left_over_head_mm: float  # highest the wrist gets above the head joint (negative: never above)
    right_over_head_mm: float

    def as_dict(self) -> dict[str, float]:
        return {k: round(float(v), 3) for k, v in asdict(self).items()}


def _smooth(x: np.ndarray, fps: float) -> np.ndarray:
    n = max(1, int(round(SMOOTH_S * fps)))
    return uniform_filter1d(x, size=n, axis=0, mode="nearest") if n > 1 and len(x) > 1 else x


def _longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for v in mask:
        run = run + 1 if v else 0
        best = max(best, run)
    return best


def _reversals(x: np.ndarray, swing: float = SWING_MM) -> int:
    """Direction reversals of a 1-D signal, each counted once it has moved `swing` back from its last extreme."""
    count, direction = 0, 0
    lo = hi = float(x[0]) if len(x) else 0.0
    for v in map(float, x):
        lo, hi = min(lo, v), max(hi, v)
        if direction >= 0 and hi - v >= swing:  # turned down from a peak
            count += direction == 1
            direction, lo = -1, v
        elif direction <= 0 and v - lo >= swing:  # turned up from a trough
            count += direction == -1
            direction, hi = 1, v
    return count


def _air_speed(mask: np.ndarray, xz: np.ndarray, fps: float) -> float:
    """Ground speed of `xz` over the longest run of `mask` (0 when there is none)."""
    best, start, run = (0, 0), 0, 0
    for k, v in enumerate(mask):
        start, run = (start, run + 1) if v else (k + 1, 0)
        if run > best[1]:
            best = (start, run)
    a, n = best
    if n == 0:
        return 0.0
    lo, hi = max(0, a - 1), min(len(xz) - 1, a + n)  # the frames either side: the take-off and the landing
    return float(np.linalg.norm(xz[hi] - xz[lo]) * fps / max(hi - lo, 1))


def floor_height(p: np.ndarray) -> float:
    """The floor: the median over frames of the lowest foot joint (feet rest on it most of the time; a jump or a
    body sinking through it moves the median little)."""
    return float(np.median(p[:, ALL_FOOT, 1].min(axis=1)))


def measure(positions: np.ndarray, fps: float) -> Measures:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (21, 3) or p.shape[0] < 2:
        raise ValueError(f"positions must be (T>=2, 21, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("positions hold NaN or infinite values")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    T = len(p)
    local = _smooth(local_joints(p), fps)
    pose = local.copy()
    pose[:, :, 1] -= pose[:, ROOT : ROOT + 1, 1]  # the body's own shape: a body moved whole (sinking, lifted) is still
    extent = np.linalg.norm(np.percentile(pose, 97, axis=0) - np.percentile(pose, 3, axis=0), axis=-1)
    h = headings(p)
    h0, h1 = end_headings(p, fps)
    root_xz = p[:, ROOT, [0, 2]]
    net = to_initial_frame(root_xz[-1] - root_xz[0], h0)
    net_mm = float(np.hypot(*net))
    w = max(1, min(int(round(SPEED_WINDOW_S * fps)), T - 1))
    speed = np.linalg.norm(root_xz[w:] - root_xz[:-w], axis=-1) * fps / w
    d = np.diff(root_xz, axis=0)
    step_local = to_initial_frame(d, (h[1:] + h[:-1]) / 2)
    fwd = step_local[:, 1]

    floor = floor_height(p)
    foot_h = {s: p[:, FOOT[s], 1].min(axis=1) - floor for s in FOOT}
    off = {s: foot_h[s] > LIFT_MM for s in FOOT}
    both_off = off["left"] & off["right"]
    lifted = {s: foot_h[s] > STEP_MM for s in FOOT}
    steps = sum(int(np.count_nonzero(np.diff(lifted[s].astype(int)) == -1)) for s in FOOT)  # touch-downs
    moving_frames = np.zeros(T, bool)
    if len(speed):
        moving_frames[: len(speed)] = speed > MOVING_MM_S
    root_y = p[:, ROOT, 1] - floor
    grounded = ~both_off
    standing = float(np.percentile(root_y[grounded] if grounded.any() else root_y, 90))
    hold = int(max(1, min(round(0.5 * fps), T)))
    held = np.lib.stride_tricks.sliding_window_view(root_y, hold).max(axis=-1)
    low_at = int(np.argmin(held))
    lowest_foot = np.minimum(foot_h["left"], foot_h["right"])
    low_feet = float(np.abs(lowest_foot[low_at : low_at + hold]).max())

    kick, kick_fwd = -1e9, 0.0
    for s, o in (("left", "right"), ("right", "left")):
        above = p[:, ANKLES[s], 1] - p[:, KNEES[o], 1]
        forward = local[:, ANKLES[s], 2]
        ok = forward > 150.0
        if ok.any():
            k = int(np.argmax(np.where(ok, above, -1e9)))
            if above[k] > kick:
                kick, kick_fwd = float(above[k]), float(forward[k])
    if kick == -1e9:  # no ankle ever forward of the root: how high it gets anyway
        kick = float(
            max((p[:, ANKLES[s], 1] - p[:, KNEES[o], 1]).max() for s, o in (("left", "right"), ("right", "left")))
        )

    head_rel = p[:, HEAD, 1] - p[:, ROOT, 1]
    n0 = max(1, int(round(0.5 * fps)))
    head_fwd = local[:, HEAD, 2]
    hands = {}
    chest = local[:, CHEST]
    for s in ("left", "right"):
        wr, sh = WRISTS[s], SHOULDERS[s]
        rel = local[:, wr] - chest
        path = float(np.linalg.norm(np.diff(rel, axis=0), axis=-1).sum())
        above_head = p[:, wr, 1] > p[:, HEAD, 1]
        above_chest = p[:, wr, 1] > p[:, CHEST, 1]
        lateral = local[:, wr, 0]
        rev = _reversals(lateral[above_chest]) if above_chest.sum() >= 3 else 0
        at_height = np.abs(p[:, wr, 1] - p[:, sh, 1]) < 250.0
        reach = local[:, wr, 2] - local[:, sh, 2]
        reach_mm = float(reach[at_height].max()) if at_height.any() else -1e3
        rel_fwd_speed = np.diff(rel[:, 2]) * fps
        hands[s] = (path, _longest_run(above_head) / fps, _longest_run(above_chest) / fps, rev, reach_mm,
                    float(rel_fwd_speed.max()) if len(rel_fwd_speed) else 0.0,
                    float((p[:, wr, 1] - p[:, HEAD, 1]).max()))  # fmt: skip
    n_end = int(max(1, min(round(fps), T // 4 if T >= 4 else 1)))
    return Measures(
        seconds=T / fps,
        body_motion_mm=float(extent.max()),
        median_speed_mm_s=float(np.median(speed)) if len(speed) else 0.0,
        moving_share=float(np.mean(speed > MOVING_MM_S)) if len(speed) else 0.0,
        net_mm=net_mm,
        travel_heading_deg=float(np.degrees(np.arctan2(net[0], net[1]))) if net_mm > 1e-6 else 0.0,
        heading_change_deg=float(np.degrees(h1 - h0)),
        max_abs_heading_deg=float(np.degrees(np.abs(h - h0).max())),
        steps=int(steps),
        flight_share=float(both_off[moving_frames].mean()) if moving_frames.any() else 0.0,
        lateral_path_mm=float(np.abs(step_local[:, 0]).sum()),
        forward_path_mm=float(fwd[fwd > 0].sum()),
        backward_path_mm=float(-fwd[fwd < 0].sum()),
        standing_root_mm=standing,
        root_rise_mm=float(max(0.0, (root_y[both_off] - standing).max())) if both_off.any() else 0.0,
        airborne_s=_longest_run(both_off) / fps,
        air_speed_mm_s=_air_speed(both_off, root_xz, fps),
        root_drop_mm=float(standing - held.min()),
        low_feet_mm=low_feet,
        sink_mm=float(max(0.0, -lowest_foot.min())),
        kick_mm=kick,
        kick_forward_mm=kick_fwd,
        head_drop_mm=float(head_rel[:n0].mean() - head_rel.min()),
        head_forward_mm=float(head_fwd.max() - head_fwd[:n0].mean()),
        vertical_travel_mm=float(root_y[-n_end:].mean() - root_y[:n_end].mean()),
        left_hand_mm=hands["left"][0],
        right_hand_mm=hands["right"][0],
        left_above_head_s=hands["left"][1],
        right_above_head_s=hands["right"][1],
        left_above_chest_s=hands["left"][2],
        right_above_chest_s=hands["right"][2],
        left_reversals=hands["left"][3],
        right_reversals=hands["right"][3],
        left_reach_mm=hands["left"][4],
        right_reach_mm=hands["right"][4],
        left_reach_speed_mm_s=hands["left"][5],
        right_reach_speed_mm_s=hands["right"][5],
        left_over_head_mm=hands["left"][6],
        right_over_head_mm=hands["right"][6],
    )
