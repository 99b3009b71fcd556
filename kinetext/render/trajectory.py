"""The paper's Fig. 4 view as a PNG: the root's top-down trajectory, start (orange cross) and end (green), and the
footsteps (black dots) where a foot is in contact with the floor.

A footstep is one run of contact frames of one foot (its ankle or toe low and slow, `kinetext.motion.contacts`),
drawn at the mean ground position of that foot's lowest contacting joint over the run. The floor is taken as
the 2nd percentile of the lowest foot joint's height, so generated motions that float or sink still show steps.
The view is from above with the character's canonical forward (+z) pointing up the page and its left (+x) to
the left, i.e. plotted as (-x, z): what one sees looking down at the floor.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_path
from kinetext.io.positions import check_motions
from kinetext.motion.contacts import ContactConfig, foot_contacts
from kinetext.skeleton import FEET

TOE_JOINTS = (FEET[1], FEET[3])  # LF, RF: the height the floor is estimated from


@dataclass(frozen=True)
class TrajectoryConfig:
    width_in: float = 5.0
    height_in: float = 5.0
    dpi: int = 120
    min_step_frames_s: float = 0.08  # contact runs shorter than this (seconds) are not steps
    margin_mm: float = 300.0


def floor_height(positions: np.ndarray) -> float:
    """The floor's y (mm): 2nd percentile over frames of the lowest foot joint."""
    return float(np.percentile(np.asarray(positions)[:, list(FEET), 1].min(axis=1), 2))


def footsteps(positions: np.ndarray, fps: float, config: TrajectoryConfig = TrajectoryConfig()) -> np.ndarray:
    """(T,21,3) mm -> (S, 4) footsteps: ground x, z (mm), foot (0 left, 1 right), first frame of the contact."""
    p = np.asarray(positions, dtype=np.float64).copy()
    p[..., 1] -= floor_height(p)
    contact = foot_contacts(p, fps, ContactConfig())  # (T, 4): LA, LF, RA, RF
    min_len = max(1, int(round(config.min_step_frames_s * fps)))
    steps = []
    for foot, (ankle_c, toe_c) in enumerate(((0, 1), (2, 3))):
        on = (contact[:, ankle_c] | contact[:, toe_c]).astype(bool)
        edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        joints = [FEET[ankle_c], FEET[toe_c]]
        for s, e in zip(starts, ends, strict=True):
            if e - s < min_len:
                continue
            seg = p[s:e][:, joints]  # (n, 2, 3)
            lowest = np.argmin(seg[..., 1], axis=1)
            ground = seg[np.arange(e - s), lowest][:, [0, 2]].mean(axis=0)
            steps.append((ground[0], ground[1], foot, s))
    steps.sort(key=lambda r: r[3])
    return np.array(steps, dtype=np.float64).reshape(-1, 4)


def render_trajectory(
    motions: np.ndarray | Sequence[np.ndarray],
    fps: float,
    path: str | Path,
    sentence: str = "",
    titles: Sequence[str] = (),
    config: TrajectoryConfig = TrajectoryConfig(),
) -> Path:
    """Write the top-down trajectory PNG of one motion (or several side by side). Returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: a trajectory plot must end in .png")
    motions = check_motions(motions, fps, "render")
    n = len(motions)
    fig = Figure(figsize=(config.width_in * n, config.height_in), dpi=config.dpi)
    FigureCanvasAgg(fig)
    for k, m in enumerate(motions):
        ax = fig.add_subplot(1, n, k + 1)
        root = m[:, 0]
        steps = footsteps(m, fps, config)
        ax.plot(-root[:, 0], root[:, 2], color="#1f77b4", lw=1.6, label="trajectory", zorder=2)
        if len(steps):
            ax.scatter(-steps[:, 0], steps[:, 1], s=12, color="k", label="footsteps", zorder=3)
        ax.scatter(-root[0, 0], root[0, 2], marker="x", s=90, linewidths=2.5, color="#ff7f0e", label="start", zorder=4)
        ax.scatter(-root[-1, 0], root[-1, 2], marker="x", s=90, linewidths=2.5, color="#2ca02c", label="end", zorder=4)
        xs = np.concatenate([-root[:, 0], -steps[:, 0]]) if len(steps) else -root[:, 0]
        zs = np.concatenate([root[:, 2], steps[:, 1]]) if len(steps) else root[:, 2]
        cx, cz = (xs.max() + xs.min()) / 2, (zs.max() + zs.min()) / 2
        half = max(xs.max() - xs.min(), zs.max() - zs.min()) / 2 + config.margin_mm
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cz - half, cz + half)
        ax.set_aspect("equal")
        ax.grid(True, color="#dddddd", lw=0.6)
        ax.set_xlabel("mm (character's right →)", fontsize=8)
        ax.set_ylabel("mm (forward ↑)", fontsize=8)
        ax.tick_params(labelsize=7)
        if k < len(titles):
            ax.set_title(titles[k], fontsize=9, parse_math=False)
        if k == 0:
            ax.legend(fontsize=7, loc="best")
    if sentence:
        fig.suptitle("\n".join(textwrap.wrap(sentence, width=int(60 * n))), fontsize=9, parse_math=False)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    return path
