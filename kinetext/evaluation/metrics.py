"""The paper's metrics (Section 4.3): APE, AVE, CEE and SEE, and the appendix-table rows built from them.

All functions are pure numpy. Motions are global joint positions in millimetres, y-up, `(frames, 21, 3)`; a
test set is a list of them (lengths may differ between sequences, but a generated sequence has the length of
its ground truth). Averaging follows the formulas: first over the frames of a sequence, then over sequences.
Written by hand: these are the paper's own definitions, which no library implements.

- APE[j] = 1/(NT) sum_n sum_t ||P_t[j] - P^_t[j]||_2                         (mm)
- sigma[j] = 1/(T-1) sum_t (P_t[j] - mean_t P[j])^2, a per-axis (x, y, z) variance vector (mm^2)
- AVE[j] = 1/N sum_n ||sigma[j] - sigma^[j]||_2                              (mm^2)
- Trajectory row: the same two formulas on the root's ground-plane position (x, z) (2-vectors).
- CEE = 1/(MN) sum_n sum_m |Z^s_m - Z^p_m|          (Z: the M-dim code, [upper, lower] concatenated)
- SEE = 1/(MN) sum_n sum_m ||G_s[m] - G_p[m]||_2    (G = Z Z^T, the per-sample M x M outer product; G[m] its row m)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinetext.skeleton import NUM_JOINTS, TABLE_ROWS

TRAJECTORY_ROW = "Trajectory"
MEAN_NO_TRAJECTORY_ROW = "Mean w/o trajectory"
MEAN_ROW = "Mean"
NOT_AVAILABLE = "n/a"


def table_row_names(rows: dict[str, tuple[int, ...]] = TABLE_ROWS) -> list[str]:
    """The rows of the paper's APE/AVE tables, in the paper's order."""
    return [TRAJECTORY_ROW, *rows, MEAN_NO_TRAJECTORY_ROW, MEAN_ROW]


def _pairs(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    if len(gt) != len(gen):
        raise ValueError(f"got {len(gt)} ground-truth sequences but {len(gen)} generated ones")
    if len(gt) == 0:
        raise ValueError("no sequences to evaluate")
    out = []
    for n, (a, b) in enumerate(zip(gt, gen, strict=True)):
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        if a.ndim != 3 or a.shape[1:] != (NUM_JOINTS, 3):
            raise ValueError(f"sequence {n}: ground truth must be (frames, {NUM_JOINTS}, 3), got {a.shape}")
        if b.shape != a.shape:
            raise ValueError(f"sequence {n}: generated shape {b.shape} differs from ground truth {a.shape}")
        if a.shape[0] < 1:
            raise ValueError(f"sequence {n}: no frames")
        out.append((a, b))
    return out


def _variance(x: np.ndarray) -> np.ndarray:
    """Per-axis variance over time (axis 0) with 1/(T-1); a single frame has variance 0."""
    if x.shape[0] < 2:
        return np.zeros(x.shape[1:])
    return np.var(x, axis=0, ddof=1)


def ape_per_joint(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> np.ndarray:
    """(21,) APE per joint in mm: mean over frames of the L2 distance, then mean over sequences."""
    per_seq = [np.linalg.norm(a - b, axis=-1).mean(axis=0) for a, b in _pairs(gt, gen)]
    return np.mean(per_seq, axis=0)


def ave_per_joint(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> np.ndarray:
    """(21,) AVE per joint in mm^2: ||sigma - sigma^||_2 of the per-axis temporal variances, mean over sequences."""
    per_seq = [np.linalg.norm(_variance(a) - _variance(b), axis=-1) for a, b in _pairs(gt, gen)]
    return np.mean(per_seq, axis=0)


def trajectory_ape(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> float:
    """APE of the root's ground-plane trajectory (x, z) in mm."""
    per_seq = [np.linalg.norm(a[:, 0, [0, 2]] - b[:, 0, [0, 2]], axis=-1).mean() for a, b in _pairs(gt, gen)]
    return float(np.mean(per_seq))


def trajectory_ave(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> float:
    """AVE of the root's ground-plane trajectory (x, z) in mm^2."""
    per_seq = [np.linalg.norm(_variance(a[:, 0, [0, 2]]) - _variance(b[:, 0, [0, 2]])) for a, b in _pairs(gt, gen)]
    return float(np.mean(per_seq))


def table_rows(
    per_joint: np.ndarray, trajectory: float, rows: dict[str, tuple[int, ...]] = TABLE_ROWS
) -> dict[str, float]:
    """Per-joint values -> the paper's table rows.

    A row is the mean of its joints; "Mean w/o trajectory" is the mean of the joint rows and "Mean" the mean of
    all rows including Trajectory (this reproduces the paper's tables: e.g. ours, APE, (110.68 + 1.22) / 11 = 10.17).
    """
    per_joint = np.asarray(per_joint, dtype=np.float64)
    if per_joint.shape != (NUM_JOINTS,):
        raise ValueError(f"per_joint must have shape ({NUM_JOINTS},), got {per_joint.shape}")
    out: dict[str, float] = {TRAJECTORY_ROW: float(trajectory)}
    for name, joints in rows.items():
        out[name] = float(per_joint[list(joints)].mean())
    joint_rows = [out[name] for name in rows]
    out[MEAN_NO_TRAJECTORY_ROW] = float(np.mean(joint_rows))
    out[MEAN_ROW] = float(np.mean([out[TRAJECTORY_ROW], *joint_rows]))
    return out


def ape_table(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> dict[str, float]:
    """The paper's APE table column (mm) for one method."""
    return table_rows(ape_per_joint(gt, gen), trajectory_ape(gt, gen))


def ave_table(gt: Sequence[np.ndarray], gen: Sequence[np.ndarray]) -> dict[str, float]:
    """The paper's AVE table column (mm^2) for one method."""
    return table_rows(ave_per_joint(gt, gen), trajectory_ave(gt, gen))


def code_arrays(sentence_codes: np.ndarray, pose_codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    zs = np.asarray(sentence_codes, dtype=np.float64)
    zp = np.asarray(pose_codes, dtype=np.float64)
    if zs.ndim != 2 or zs.shape != zp.shape:
        raise ValueError(f"codes must be two (N, M) arrays of one shape, got {zs.shape} and {zp.shape}")
    if zs.shape[0] == 0 or zs.shape[1] == 0:
        raise ValueError(f"codes must be non-empty, got shape {zs.shape}")
    return zs, zp


def gram(codes: np.ndarray) -> np.ndarray:
    """(N, M) codes -> (N, M, M) per-sample Gram matrices G = z z^T (as the official code forms them)."""
    z = np.asarray(codes, dtype=np.float64)
    return z[:, :, None] * z[:, None, :]


def cee(sentence_codes: np.ndarray, pose_codes: np.ndarray) -> float:
    """Content Encoding Error: 1/(MN) sum_n sum_m |Z^s_m - Z^p_m| (the L2 norm of a scalar is its magnitude)."""
    zs, zp = code_arrays(sentence_codes, pose_codes)
    n, m = zs.shape
    return float(np.abs(zs - zp).sum() / (m * n))


def see(sentence_codes: np.ndarray, pose_codes: np.ndarray) -> float:
    """Style Encoding Error: 1/(MN) sum_n sum_m ||G_s[m] - G_p[m]||_2 over the rows m of the M x M Gram matrices."""
    zs, zp = code_arrays(sentence_codes, pose_codes)
    n, m = zs.shape
    total = 0.0
    for i in range(n):  # one sample at a time: N x M x M can be large (M = 1024 -> 8 MB per sample)
        total += float(np.linalg.norm(np.outer(zs[i], zs[i]) - np.outer(zp[i], zp[i]), axis=-1).sum())
    return total / (m * n)


def cee_see(sentence_codes: np.ndarray | None, pose_codes: np.ndarray | None) -> dict[str, float | str]:
    """{"CEE", "SEE"}; "n/a" for a model that has no codes (either side None)."""
    if sentence_codes is None or pose_codes is None:
        return {"CEE": NOT_AVAILABLE, "SEE": NOT_AVAILABLE}
    return {"CEE": cee(sentence_codes, pose_codes), "SEE": see(sentence_codes, pose_codes)}
