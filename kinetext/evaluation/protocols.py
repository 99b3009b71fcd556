"""The two ways of computing the paper's tables: "paper" (the formulas) and "ghosh2021-code" (the official code).

"paper" is `kinetext.evaluation.metrics` on global joint positions in mm. "ghosh2021-code" reproduces what the
official evaluation scripts compute (eval_APE.py, eval_AVE.py, eval_CEE_SEE.py of Complextext2animation), so
that numbers can be put next to the paper's:
- inputs are z-normalised feature vectors (the 64-channel representation), not positions;
- each sequence is cut into WHOLE windows of 64 frames (the code's `time = 64`; its loader makes
  `(frames - 1) // 64` windows per motion and drops the remainder); a sequence shorter than one window contributes
  nothing but still counts in the divisor, as in the code (`x / len(test)`);
- generation (`kinetext.evaluation.pipeline.generate_windows`): the decoder is restarted at every window, with a
  fresh hidden state (the sentence code) and, from the second window on, the previous window's last generated frame
  as its start pose (`start = y_cap[:, -1, :]`); the first window starts from the ground truth's first frame;
- a joint's APE is the SUM over its three channels of the per-channel RMSE over the window's frames;
- the "Root" row is the three root-velocity channels (61-63); the "Trajectory" APE is the RMSE over ALL channels
  of the window's FIRST frame (the code's `mse_loss(y_cap[:, 0], y[:, 0])` on (batch, frames, channels) arrays);
  the "Trajectory" AVE is the variance of root height (channel 0) over the window's frames (`y[..., 0]`);
- AVE sums a joint's three channels into one signal before taking its variance (1/(T-1)), then |var - var^|;
- CEE/SEE: per window, the RMSE between the sentence code and the pose code of the window's ground truth, and
  between their outer products (`z * z.T` of one sample);
- every per-window value is SUMMED over a sequence's windows and the total divided by the number of sequences
  (so long sequences weigh more, as in the code).
Remaining differences (named, not reproduced):
1. the Trajectory APE's mean runs over our 64 channels; the code's arrays have 68 (4 foot-contact channels, which its
   generator fills with zeros): where the normalised ground-truth contacts are 0 (the contact thresholds are in the
   wrong units, so they nearly always are) the code's value is sqrt(64/68) = 0.970 times ours;
2. the lower-neck APE slip (generated channel 7 against ground-truth channel 8) is not copied: 7 against 7;
3. the code has no APE for the balls of the feet (LMrot/RMrot); here they belong to the feet rows of TABLE_ROWS;
4. the code swaps the sentence code's halves between the decoder and L_E; here codes are compared as the model
   returns them ([upper, lower] against [upper, lower]);
5. a window here is 64 frames of the store (12.5 Hz by default); the code's are 64 frames at 8.33 Hz.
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


def code_windows(n_frames: int, window: int = CODE_WINDOW) -> int:
    """How many whole windows the official loader cuts from a sequence (the remainder is dropped)."""
    return int(n_frames) // int(window)


def _windows(n_frames: int, window: int) -> list[slice]:
    return [slice(k * window, (k + 1) * window) for k in range(code_windows(n_frames, window))]


def _window_ape(a: np.ndarray, b: np.ndarray, channels: list[int]) -> float:
    return float(np.sqrt(((a[:, channels] - b[:, channels]) ** 2).mean(axis=0)).sum())


def _window_first_frame_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """eval_APE.py's "trajectory": RMSE over every channel of the window's first frame (`y[:, 0]`)."""
    return float(np.sqrt(((a[0] - b[0]) ** 2).mean()))


def _window_ave(a: np.ndarray, b: np.ndarray, channels: list[int]) -> float:
    va = np.var(a[:, channels].sum(axis=1), ddof=1)
    vb = np.var(b[:, channels].sum(axis=1), ddof=1)
    return float(abs(va - vb))


def code_ape_ave(
    gt_features: Sequence[np.ndarray], gen_features: Sequence[np.ndarray], window: int = CODE_WINDOW
) -> tuple[dict[str, float], dict[str, float], np.ndarray, np.ndarray]:
    """The official code's APE and AVE on z-normalised features -> (ape rows, ave rows, per-joint ape, ave).

    Whole windows only (a sequence's last `frames % window` frames are not scored); the sums are divided by the
    number of sequences, those without a whole window included."""
    if window < 2:
        raise ValueError(f"window must be at least 2 frames, got {window}")
    traj, joints = _code_groups()
    pairs = _feature_pairs(gt_features, gen_features)
    if not any(code_windows(a.shape[0], window) for a, _ in pairs):
        raise ValueError(f"no sequence has a whole window of {window} frames (the official code scores only those)")
    ape = np.zeros(NUM_JOINTS)
    ave = np.zeros(NUM_JOINTS)
    ape_t = ave_t = 0.0
    for a, b in pairs:
        for w in _windows(a.shape[0], window):
            aw, bw = a[w], b[w]
            ape_t += _window_first_frame_rmse(aw, bw)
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


def _divisor(rows: int, n_sequences: int | None) -> int:
    n = rows if n_sequences is None else int(n_sequences)
    if n < 1:
        raise ValueError(f"n_sequences must be at least 1, got {n}")
    return n


def code_cee(sentence_codes: np.ndarray, pose_codes: np.ndarray, n_sequences: int | None = None) -> float:
    """eval_CEE_SEE.py: sum over rows (windows) of RMSE(z^p, z^s), divided by `n_sequences` (default: the rows)."""
    zs, zp = metrics.code_arrays(sentence_codes, pose_codes)
    return float(np.sqrt(((zs - zp) ** 2).mean(axis=1)).sum() / _divisor(len(zs), n_sequences))


def code_see(sentence_codes: np.ndarray, pose_codes: np.ndarray, n_sequences: int | None = None) -> float:
    """eval_CEE_SEE.py: sum over rows (windows) of RMSE(z^p z^p^T, z^s z^s^T), divided by `n_sequences`."""
    zs, zp = metrics.code_arrays(sentence_codes, pose_codes)
    vals = [np.sqrt(((np.outer(s, s) - np.outer(p, p)) ** 2).mean()) for s, p in zip(zs, zp, strict=True)]
    return float(np.sum(vals) / _divisor(len(zs), n_sequences))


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
    """The official code's computation on z-normalised features (see the module docstring).

    `gen_features[n]` is the windowed generation of sequence n (`pipeline.generate_windows`); the codes have one
    row per scored window (`pipeline.encode_window_codes`), and CEE/SEE are divided by the number of sequences."""
    ape, ave, ape_j, ave_j = code_ape_ave(gt_features, gen_features, window)
    n = len(gt_features)
    if sentence_codes is None or pose_codes is None:
        c = s = metrics.NOT_AVAILABLE
    else:
        c, s = code_cee(sentence_codes, pose_codes, n), code_see(sentence_codes, pose_codes, n)
    return PaperMetrics(
        protocol="ghosh2021-code",
        ape=ape,
        ave=ave,
        cee=c,
        see=s,
        per_joint_ape=[float(v) for v in ape_j],
        per_joint_ave=[float(v) for v in ave_j],
    )
