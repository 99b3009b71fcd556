"""A self-contained interactive 3D view (.html): rotate, zoom, play/pause, scrub; opens offline in a browser.

Plotly draws it: one figure with the skeleton (bones as one line trace with gaps, joints as markers), the
root's ground trail and the floor outline, one plotly frame per motion frame, a Play/Pause button pair and a
slider. plotly.js is embedded in the file (include_plotlyjs=True), so it needs no network. The axes are fixed
to the whole motion's extent at equal scale; the user zooms in with the mouse. Plot axes are (-x, z, y) so
the picture is not mirrored (as in `render.stick`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_write_text
from kinetext.io.positions import check_positions
from kinetext.skeleton import NUM_JOINTS, PARENTS

MAX_HTML_FRAMES = 3000  # longer motions are subsampled (the frame duration is stretched to keep real time)


def _bone_xyz(p: np.ndarray) -> tuple[list, list, list]:
    xs, ys, zs = [], [], []
    for j in range(1, NUM_JOINTS):
        a, b = p[PARENTS[j]].tolist(), p[j].tolist()
        xs += [a[0], b[0], None]
        ys += [a[1], b[1], None]
        zs += [a[2], b[2], None]
    return xs, ys, zs


def build_figure(positions: np.ndarray, fps: float, sentence: str = "") -> dict:
    """(T,21,3) mm y-up -> a plotly figure dict with one animation frame per motion frame (up to MAX_HTML_FRAMES).

    Plain dicts, not graph_objects: validating thousands of frame traces costs seconds and they are built here."""
    p = check_positions(positions, fps, "html")
    step = int(np.ceil(len(p) / MAX_HTML_FRAMES))
    idx = np.arange(0, len(p), step)
    q = np.round(np.stack([-p[..., 0], p[..., 2], p[..., 1]], axis=-1), 1)  # plot axes, 0.1 mm precision
    lo, hi = q.reshape(-1, 3).min(0), q.reshape(-1, 3).max(0)
    lo[2], hi[2] = min(lo[2], 0.0), max(hi[2], 1800.0)
    # equal scale on all axes: the ground box spans the travel (at least 2 m), the height the body
    half = np.maximum((hi[:2] - lo[:2]) / 2 + 300.0, 1000.0)
    centre = (lo[:2] + hi[:2]) / 2
    ranges = [[centre[k] - half[k], centre[k] + half[k]] for k in range(2)] + [[lo[2], hi[2] + 100.0]]
    extent = np.array([r[1] - r[0] for r in ranges])
    aspect = extent / extent.max()
    floor = {
        "type": "scatter3d",
        "x": [ranges[0][0], ranges[0][1], ranges[0][1], ranges[0][0], ranges[0][0]],
        "y": [ranges[1][0], ranges[1][0], ranges[1][1], ranges[1][1], ranges[1][0]],
        "z": [0.0] * 5,
        "mode": "lines",
        "line": {"color": "#aaaaaa", "width": 2},
        "name": "floor",
        "hoverinfo": "skip",
    }

    def traces(t: int) -> list:
        bx, by, bz = _bone_xyz(q[t])
        trail = q[: t + 1 : step, 0]
        return [
            {"type": "scatter3d", "x": bx, "y": by, "z": bz, "mode": "lines", "name": "bones",
             "line": {"color": "#333333", "width": 6}},
            {"type": "scatter3d", "x": q[t, :, 0].tolist(), "y": q[t, :, 1].tolist(), "z": q[t, :, 2].tolist(),
             "mode": "markers", "marker": {"size": 3, "color": "#d62728"}, "name": "joints"},
            {"type": "scatter3d", "x": trail[:, 0].tolist(), "y": trail[:, 1].tolist(), "z": [0.0] * len(trail),
             "mode": "lines", "line": {"color": "#9467bd", "width": 3}, "name": "root trail"},
        ]  # fmt: skip

    frame_ms = 1000.0 * step / fps
    frames = [{"data": traces(int(t)), "name": str(k), "traces": [1, 2, 3]} for k, t in enumerate(idx)]
    slider = {
        "active": 0,
        "currentvalue": {"prefix": "t = ", "suffix": " s"},
        "pad": {"t": 30},
        "steps": [
            {
                "label": f"{t / fps:.2f}",
                "method": "animate",
                "args": [[str(k)], {"mode": "immediate", "frame": {"duration": 0, "redraw": True}}],
            }
            for k, t in enumerate(idx)
        ],
    }
    play = {
        "type": "buttons",
        "showactive": False,
        "direction": "left",
        "x": 0.0,
        "y": 1.0,
        "xanchor": "left",
        "yanchor": "top",
        "buttons": [
            {
                "label": "Play",
                "method": "animate",
                "args": [
                    None,
                    {
                        "frame": {"duration": frame_ms, "redraw": True},
                        "fromcurrent": True,
                        "transition": {"duration": 0},
                    },
                ],
            },
            {
                "label": "Pause",
                "method": "animate",
                "args": [[None], {"frame": {"duration": 0, "redraw": False}, "mode": "immediate"}],
            },
        ],
    }
    layout = {
        "title": {"text": sentence, "x": 0.5},
        "showlegend": False,
        "scene": {
            "xaxis": {"range": ranges[0], "title": {"text": "-x (mm)"}},
            "yaxis": {"range": ranges[1], "title": {"text": "z (mm)"}},
            "zaxis": {"range": ranges[2], "title": {"text": "y up (mm)"}},
            "aspectmode": "manual",
            "aspectratio": {"x": float(aspect[0]), "y": float(aspect[1]), "z": float(aspect[2])},
        },
        "updatemenus": [play],
        "sliders": [slider],
        "margin": {"l": 0, "r": 0, "t": 40, "b": 0},
        "meta": {"fps": float(fps), "frames": int(len(p)), "frame_step": step},
    }
    return {"data": [floor, *traces(0)], "layout": layout, "frames": frames}


def write_html(path: str | Path, positions: np.ndarray, fps: float, sentence: str = "") -> Path:
    """Write the interactive view to `path` (.html), atomically. Returns the path."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"{path}: an interactive view must end in .html")
    fig = build_figure(positions, fps, sentence)
    import plotly.io as pio

    html = pio.to_html(fig, include_plotlyjs=True, full_html=True, auto_play=False, validate=False)
    return atomic_write_text(path, html)
