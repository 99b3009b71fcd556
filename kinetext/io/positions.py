"""The argument check every writer and renderer makes on a motion: (frames > 0, 21, 3) finite positions, fps > 0.

One place for it so that the BVH writer, the exporter and the three renderers reject the same inputs with the
same one-line message, prefixed by who is asking (`where`, e.g. "render") and naming the array (`what`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinetext.skeleton import NUM_JOINTS


def check_positions(positions: np.ndarray, fps: float, where: str, what: str = "positions") -> np.ndarray:
    """`positions` as float64 (no copy when it already is), or ValueError: bad shape, NaN/inf, fps not finite > 0."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3) or len(p) == 0:
        raise ValueError(f"{where}: {what} must be (frames>0, {NUM_JOINTS}, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{where}: NaN or inf in {what}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{where}: fps must be positive, got {fps}")
    return p


def check_motions(motions: np.ndarray | Sequence[np.ndarray], fps: float, where: str) -> list[np.ndarray]:
    """One (T,21,3) motion or several (each its own length) -> a non-empty list of checked float64 arrays."""
    if isinstance(motions, np.ndarray) and motions.ndim == 3:
        motions = [motions]
    checked = [check_positions(m, fps, where, f"motion {k}") for k, m in enumerate(motions)]
    if not checked:
        raise ValueError(f"{where}: no motion given")
    return checked
