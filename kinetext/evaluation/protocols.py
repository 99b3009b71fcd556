"""The two ways of computing the paper's tables: "paper" (the formulas) and "ghosh2021-code" (the official code).

"paper" is `kinetext.evaluation.metrics` on global joint positions in mm. "ghosh2021-code" reproduces what the
official evaluation scripts compute (eval_APE.py, eval_AVE.py, eval_CEE_SEE.py), so numbers can be put next to
the paper's with that caveat:
- inputs are z-normalised feature vectors (the 64-channel representation), not positions;
- a joint's APE is the SUM over its three channels of the per-channel RMSE over the frames of a window;
- the "Root" row is the three root-velocity channels (61-63), the "Trajectory" row is root height (channel 0);
- AVE sums a joint's three channels into one signal before taking its variance (1/(T-1)), then |var - var^|;
- sequences are cut into windows of 64 frames; per-window values are SUMMED over a sequence's windows and the
  total divided by the number of sequences (so long sequences weigh more, as in the code);
- CEE/SEE are per-sample RMSEs of the codes and of their outer products, averaged over samples.
Two slips of the code are not reproduced: the lower-neck APE compares generated channel 7 with ground-truth
channel 8 (here: 7 with 7); the code has no APE for the balls of the feet (LMrot/RMrot), which here belong to
the feet rows of TABLE_ROWS as in "paper".
Written by hand: it re-implements that particular code's arithmetic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from kinetext.evaluation import metrics
from kinetext.motion.representation import FEATURE_DIM, ROOT_HEIGHT, TRAJECTORY, from_features, joint_channels
from kinetext.skeleton import NUM_JOINTS, TABLE_ROWS

PROTOCOLS: tuple[str, ...] = ("paper", "ghosh2021-code")
CODE_WINDOW = 64  # eval_APE.py / eval_AVE.py: `time = 64  # fixed timestep`


@dataclass
class PaperMetrics:
    """One method's column in the paper's three tables."""

    protocol: str
    ape: dict[str, float]
    ave: dict[str, float]
    cee: float | str = metrics.NOT_AVAILABLE
    see: float | str = metrics.NOT_AVAILABLE
    per_joint_ape: list[float] = field(default_factory=list)
    per_joint_ave: list[float] = field(default_factory=list)
    # kinetext's addition (protocol "paper" only): the joint rows on poses in the character's own frame
    ape_local: dict[str, float] = field(default_factory=dict)
    ave_local: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "protocol": self.protocol,
            "ape": self.ape,
            "ave": self.ave,
            "cee": self.cee,
            "see": self.see,
            "per_joint_ape": self.per_joint_ape,
            "per_joint_ave": self.per_joint_ave,
            "ape_local": self.ape_local,
            "ave_local": self.ave_local,
        }


def _code_groups() -> tuple[list[int], list[list[int]]]:
    """(trajectory channels, channels per joint) as the official code groups them; joint 0 = root velocities."""
    joints = [list(range(TRAJECTORY.start, TRAJECTORY.stop))]
    joints += [joint_channels(j) for j in range(1, NUM_JOINTS)]
    return [ROOT_HEIGHT], joints


def _feature_pairs(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    if len(gt) != len(gen) or len(gt) == 0:
        raise ValueError(f"need the same non-zero number of sequences, got {len(gt)} and {len(gen)}")
    out = []
    for n, (a, b) in enumerate(zip(gt, gen, strict=True)):
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] < FEATURE_DIM or b.shape != a.shape:
            raise ValueError(
                f"sequence {n}: features must be two (frames, {FEATURE_DIM}) arrays, got {a.shape}, {b.shape}"
            )
        out.append((a[:, :FEATURE_DIM], b[:, :FEATURE_DIM]))
    return out


def _windows(n_frames: int, window: int) -> list[slice]:
    out = [slice(s, min(s + window, n_frames)) for s in range(0, n_frames, window)]
    if len(out) > 1 and out[-1].stop - out[-1].start < 2:
        out.pop()  # a 1-frame remainder has no variance; the code's loader never makes one
    return out


def _window_ape(a: np.ndarray, b: np.ndarray, channels: list[int]) -> float:
    return float(np.sqrt(((a[:, channels] - b[:, channels]) ** 2).mean(axis=0)).sum())


def _window_ave(a: np.ndarray, b: np.ndarray, channels: list[int]) -> float:
    if a.shape[0] < 2:
        return 0.0
    va = np.var(a[:, channels].sum(axis=1), ddof=1)
    vb = np.var(b[:, channels].sum(axis=1), ddof=1)
    return float(abs(va - vb))


def code_ape_ave(
    gt_features: Sequence[np.ndarray], gen_features: Sequence[np.ndarray], window: int = CODE_WINDOW
) -> tuple[dict[str, float], dict[str, float], np.ndarray, np.ndarray]:
    """The official code's APE and AVE on z-normalised features -> (ape rows, ave rows, per-joint ape, ave)."""
    if window < 2:
        raise ValueError(f"window must be at least 2 frames, got {window}")
    traj, joints = _code_groups()
    pairs = _feature_pairs(gt_features, gen_features)
    ape = np.zeros(NUM_JOINTS)
    ave = np.zeros(NUM_JOINTS)
    ape_t = ave_t = 0.0
    for a, b in pairs:
        for w in _windows(a.shape[0], window):
            aw, bw = a[w], b[w]
            ape_t += _window_ape(aw, bw, traj)
            ave_t += _window_ave(aw, bw, traj)
            for j, ch in enumerate(joints):
                ape[j] += _window_ape(aw, bw, ch)
                ave[j] += _window_ave(aw, bw, ch)
    n = len(pairs)
    ape, ave = ape / n, ave / n
    return (
        metrics.table_rows(ape, ape_t / n, TABLE_ROWS),
        metrics.table_rows(ave, ave_t / n, TABLE_ROWS),
        ape,
        ave,
    )


def code_cee(sentence_codes: np.ndarray, pose_codes: np.ndarray) -> float:
    """eval_CEE_SEE.py: mean over samples of RMSE(z^p, z^s)."""
    zs, zp = metrics._codes(sentence_codes, pose_codes)
    return float(np.sqrt(((zs - zp) ** 2).mean(axis=1)).mean())


def code_see(sentence_codes: np.ndarray, pose_codes: np.ndarray) -> float:
    """eval_CEE_SEE.py: mean over samples of RMSE(z^p z^p^T, z^s z^s^T)."""
    zs, zp = metrics._codes(sentence_codes, pose_codes)
    vals = [np.sqrt(((np.outer(s, s) - np.outer(p, p)) ** 2).mean()) for s, p in zip(zs, zp, strict=True)]
    return float(np.mean(vals))


def local_positions(features: np.ndarray) -> np.ndarray:
    """(T, 64) raw features -> (T, 21, 3) positions in the character's own frame: root x/z at the origin, facing
    +z in every frame (the trajectory channels ignored), root height kept."""
    f = np.array(features, dtype=np.float64)
    f[:, TRAJECTORY] = 0.0
    return from_features(f)


def paper_protocol(
    gt_positions: Sequence[np.ndarray],
    gen_positions: Sequence[np.ndarray],
    sentence_codes: np.ndarray | None = None,
    pose_codes: np.ndarray | None = None,
    gt_features: Sequence[np.ndarray] | None = None,
    gen_features: Sequence[np.ndarray] | None = None,
) -> PaperMetrics:
    """The formulas of Section 4.3 on global positions (mm); CEE/SEE "n/a" without codes.

    With the raw features of both, also the pose-only tables (`ape_local`, `ave_local`): the same formulas on
    `local_positions`, the Trajectory row unchanged (the global root trajectory)."""
    ape_j = metrics.ape_per_joint(gt_positions, gen_positions)
    ave_j = metrics.ave_per_joint(gt_positions, gen_positions)
    codes = metrics.cee_see(sentence_codes, pose_codes)
    traj_ape = metrics.trajectory_ape(gt_positions, gen_positions)
    traj_ave = metrics.trajectory_ave(gt_positions, gen_positions)
    ape_local: dict[str, float] = {}
    ave_local: dict[str, float] = {}
    if gt_features is not None and gen_features is not None:
        gl = [local_positions(f) for f in gt_features]
        pl = [local_positions(f) for f in gen_features]
        ape_local = metrics.table_rows(metrics.ape_per_joint(gl, pl), traj_ape)
        ave_local = metrics.table_rows(metrics.ave_per_joint(gl, pl), traj_ave)
    return PaperMetrics(
        protocol="paper",
        ape=metrics.table_rows(ape_j, traj_ape),
        ave=metrics.table_rows(ave_j, traj_ave),
        cee=codes["CEE"],
        see=codes["SEE"],
        per_joint_ape=[float(v) for v in ape_j],
        per_joint_ave=[float(v) for v in ave_j],
        ape_local=ape_local,
        ave_local=ave_local,
    )


def ghosh2021_code_protocol(
    gt_features: Sequence[np.ndarray],
    gen_features: Sequence[np.ndarray],
    sentence_codes: np.ndarray | None = None,
    pose_codes: np.ndarray | None = None,
    window: int = CODE_WINDOW,
) -> PaperMetrics:
    """The official code's computation on z-normalised features (see the module docstring)."""
    ape, ave, ape_j, ave_j = code_ape_ave(gt_features, gen_features, window)
    if sentence_codes is None or pose_codes is None:
        c = s = metrics.NOT_AVAILABLE
    else:
        c, s = code_cee(sentence_codes, pose_codes), code_see(sentence_codes, pose_codes)
    return PaperMetrics(
        protocol="ghosh2021-code",
        ape=ape,
        ave=ave,
        cee=c,
        see=s,
        per_joint_ape=[float(v) for v in ape_j],
        per_joint_ave=[float(v) for v in ave_j],
    )
