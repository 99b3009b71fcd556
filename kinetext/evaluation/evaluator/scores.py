"""The metrics on evaluator embeddings: FID, R-precision top-1/2/3, MM-Dist, Diversity, MultiModality, and
the compositional scores (each segment of a sequential composition against its own sub-sentence), each a mean with
a 95 % confidence interval over repeated draws. Written by hand where no library computes these (FID uses
scipy.linalg.sqrtm)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinetext.evaluation.report import Estimate

R_PRECISION_BATCH = 32
NOT_COMPARABLE = (
    "These modern metrics come from kinetext's own text–motion evaluator (trained on this store's training split); "
    "they are comparable across models evaluated here with the same evaluator checkpoint, not with published tables."
)
MODERN_COLUMNS = ("R-precision top-1", "R-precision top-2", "R-precision top-3", "FID", "MM-Dist", "Diversity")
COMPOSITIONAL_COLUMNS = ("Segment R@1", "Segment R@3", "Segment MM-Dist", "Segment own-clause acc.")


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d2 = (a**2).sum(1)[:, None] + (b**2).sum(1)[None, :] - 2 * a @ b.T
    return np.sqrt(np.maximum(d2, 0.0))


def r_precision(text: np.ndarray, motion: np.ndarray, order: np.ndarray, batch: int = R_PRECISION_BATCH):
    """Top-1/2/3 accuracy of finding each sentence's own motion among the `batch` motions of its batch, and the
    mean matched distance (MM-Dist), over the complete batches of `order` (an incomplete last batch is dropped;
    with fewer than `batch` items, one batch of all)."""
    n = len(order)
    size = batch if n >= batch else n
    hits = np.zeros(3)
    mm = []
    count = 0
    for s in range(0, n - size + 1, size):
        idx = order[s : s + size]
        d = _dist(text[idx], motion[idx])
        rank = (d < np.diag(d)[:, None]).sum(1)  # how many motions are strictly closer than the right one
        for k in range(3):
            hits[k] += (rank <= k).sum()
        mm.append(np.diag(d))
        count += size
    return hits / count, float(np.concatenate(mm).mean())


def fid(a: np.ndarray, b: np.ndarray) -> float:
    """Fréchet distance between Gaussians fitted to two embedding sets."""
    from scipy import linalg

    if len(a) < 2 or len(b) < 2:
        return math.nan
    mu1, mu2 = a.mean(0), b.mean(0)
    s1, s2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    covmean = linalg.sqrtm(s1 @ s2)
    if not np.isfinite(covmean).all():  # singular covariances: regularise, as Heusel et al.'s reference code does
        eps = np.eye(len(s1)) * 1e-6
        covmean = linalg.sqrtm((s1 + eps) @ (s2 + eps))
    covmean = np.real(covmean)
    return float(((mu1 - mu2) ** 2).sum() + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))


def diversity(emb: np.ndarray, rng: np.random.Generator, times: int = 300) -> float:
    """Mean distance between two random sets of `times` motions (without replacement; fewer if N is small)."""
    n = min(times, len(emb))
    if n < 2:
        return math.nan
    a = rng.choice(len(emb), n, replace=False)
    b = rng.choice(len(emb), n, replace=False)
    return float(np.linalg.norm(emb[a] - emb[b], axis=1).mean())


def multimodality(groups: np.ndarray, rng: np.random.Generator, times: int = 10) -> float:
    """(M, S, D) embeddings of S generations per sentence: mean distance between random pairs within each."""
    m, s, _ = groups.shape
    if s < 2:
        return math.nan
    n = min(times, s)
    a = np.stack([rng.choice(s, n, replace=False) for _ in range(m)])
    b = np.stack([rng.choice(s, n, replace=False) for _ in range(m)])
    rows = np.arange(m)[:, None]
    return float(np.linalg.norm(groups[rows, a] - groups[rows, b], axis=-1).mean())


def estimate(values: Sequence[float]) -> Estimate:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return Estimate(math.nan, math.nan)
    ci = 1.96 * v.std() / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return Estimate(float(v.mean()), float(ci))


def modern_metrics(
    text: np.ndarray,
    gt_motion: np.ndarray,
    motion: np.ndarray,
    mm_groups: np.ndarray | None = None,
    replications: int = 20,
    seed: int = 0,
) -> dict[str, Estimate]:
    """FID, R-precision top-1/2/3, MM-Dist, Diversity (and MultiModality given `mm_groups`), each over
    `replications` draws: a fresh batching for R-precision/MM-Dist, a bootstrap sample of the generated motions
    (against all ground-truth motions) for FID, fresh random pairs for Diversity and MultiModality.
    For the ground-truth reference row pass `motion = gt_motion`."""
    n = len(text)
    if not (len(gt_motion) == len(motion) == n) or n < 2:
        raise ValueError(f"need N >= 2 sentences with their motions, got {n}, {len(gt_motion)}, {len(motion)}")
    rng = np.random.default_rng(seed)
    vals: dict[str, list[float]] = {c: [] for c in (*MODERN_COLUMNS, "MultiModality")}
    for _ in range(replications):
        hits, mm = r_precision(text, motion, rng.permutation(n))
        for k in range(3):
            vals[f"R-precision top-{k + 1}"].append(float(hits[k]))
        vals["MM-Dist"].append(mm)
        vals["FID"].append(fid(gt_motion, motion[rng.integers(0, n, n)]))
        vals["Diversity"].append(diversity(motion, rng))
        if mm_groups is not None:
            vals["MultiModality"].append(multimodality(mm_groups, rng))
    out = {k: estimate(v) for k, v in vals.items() if v}
    return out


@dataclass
class Segment:
    """One segment of a sequential composition: which composition (group), its sub-sentence, its frames."""

    group: int
    sentence: str
    start: int
    end: int


def compositional_scores(
    seg_text: np.ndarray,
    seg_motion: np.ndarray,
    groups: np.ndarray,
    replications: int = 20,
    seed: int = 0,
) -> dict[str, Estimate]:
    """Each segment against its own sub-sentence: R-precision top-1/top-3 in batches of 32 segments, the matched
    distance, and the own-clause accuracy (the segment is closer to its own sub-sentence than to every other
    sub-sentence of the same composition; deterministic, so its CI is 0)."""
    n = len(seg_text)
    if n < 2:
        raise ValueError(f"need at least 2 segments, got {n}")
    rng = np.random.default_rng(seed)
    r1, r3, mmd = [], [], []
    for _ in range(replications):
        hits, mm = r_precision(seg_text, seg_motion, rng.permutation(n))
        r1.append(float(hits[0]))
        r3.append(float(hits[2]))
        mmd.append(mm)
    own = []
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        if len(idx) < 2:
            continue
        d = _dist(seg_motion[idx], seg_text[idx])  # rows: segments, columns: the composition's clauses
        own.extend((np.argmin(d, axis=1) == np.arange(len(idx))).astype(float))
    return {
        "Segment R@1": estimate(r1),
        "Segment R@3": estimate(r3),
        "Segment MM-Dist": estimate(mmd),
        "Segment own-clause acc.": Estimate(float(np.mean(own)), 0.0) if own else Estimate(math.nan, math.nan),
    }
