"""A light, self-contained interactive 3D view (.html) of one motion or several takes side by side; offline.

The page is `viewer.html` (beside this module): a hand-written canvas-2D stick-figure viewer in plain JavaScript
(no library: none on PyPI or npm ships a dependency-free 3D viewer of a few kB), with the motion embedded as JSON.
It draws a perspective view of the floor grid (world-fixed, `GRID_MM`), the root's path on the floor (all of it
faint, the part so far strong), the body's floor shadow and the bones (far to near, colours of `render.stick`), and
offers orbit (drag), zoom (wheel, pinch), play/pause, scrub, speed, a follow camera (the root smoothed over ~1 s)
and reset (double-click). Several takes share one clock and one orbit, each in its own panel with its own label.

Embedding: joint positions rounded to whole mm, frame 0 as is, then each frame's difference from the previous one
(small numbers, a few characters each): a 10 s motion's page is ~36 kB at 12.5 fps, ~0.1 MB at 60 fps, ~0.33 MB
at 240 fps (the viewer itself ~15 kB). Nothing is fetched: no `src`/`href` to anything, no CDN. Axes: kinetext is
right-handed y-up (+x the character's left); the view's camera is right-handed too, so the picture is not mirrored.

The page exposes `window.kinetextViewer` (takes with their frame counts, `setTime`, `play`, `pause`, `state()`,
`rootPosition(take)`) for scripts and tests; tests/test_viewer.py drives it in headless Chromium.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_write_text
from kinetext.io.positions import check_positions
from kinetext.render.stick import GRID_COLOUR, PART_COLOURS, TRAIL_COLOUR
from kinetext.skeleton import BODY_PARTS, JOINT_INDEX, NUM_JOINTS, PARENTS, PART_NAMES

FORMAT = "kinetext-viewer"
VERSION = 1
GRID_MM = 500.0
MAX_TAKES = 12  # panels on one page


@dataclass(frozen=True)
class Take:
    """One motion of a page: (T, 21, 3) mm y-up positions, their fps, and the panel's label (e.g. "seed 3")."""

    positions: np.ndarray
    fps: float
    label: str = ""


def _part_of_joint() -> list[int]:
    """The body part (index into PART_NAMES) of the bone that ends at each joint (the root's: the trunk)."""
    part = [0] * NUM_JOINTS
    for k, name in enumerate(PART_NAMES):
        for j in BODY_PARTS[name]:
            part[j] = k
    return part


def _encode(p: np.ndarray) -> list[int]:
    """(T, 21, 3) mm -> whole mm, frame 0 then frame-to-frame differences, flat."""
    q = np.rint(p.astype(np.float64)).astype(np.int64)
    return np.concatenate([q[:1], np.diff(q, axis=0)]).reshape(-1).tolist()


def viewer_data(takes: Sequence[Take], title: str = "") -> dict:
    """The JSON the page embeds (checked: 1..MAX_TAKES takes, each a valid motion)."""
    if not takes:
        raise ValueError("html: no motion to show (give at least one take)")
    if len(takes) > MAX_TAKES:
        raise ValueError(f"html: {len(takes)} takes; a page shows at most {MAX_TAKES}")
    out = []
    for k, t in enumerate(takes):
        p = check_positions(t.positions, t.fps, f"html take {k}" if len(takes) > 1 else "html")
        out.append({"label": str(t.label), "fps": float(t.fps), "frames": int(len(p)), "delta": _encode(p)})
    return {
        "format": FORMAT,
        "version": VERSION,
        "title": str(title),
        "units": "mm",
        "up": "+y",
        "parents": list(PARENTS),
        "part_of": _part_of_joint(),
        "head": JOINT_INDEX["BUN"],
        "grid_mm": GRID_MM,
        "colours": {"parts": [PART_COLOURS[n] for n in PART_NAMES], "trail": TRAIL_COLOUR, "grid": GRID_COLOUR},
        "takes": out,
    }


def viewer_page(takes: Sequence[Take], title: str = "") -> str:
    """The whole page as text: `viewer.html` with the title and the data filled in."""
    data = json.dumps(viewer_data(takes, title), separators=(",", ":"), ensure_ascii=True)
    # inside <script>: no "</script>" or "<!--" can come out of a sentence
    data = data.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    page = resources.files("kinetext.render").joinpath("viewer.html").read_text(encoding="utf-8")
    head, rest = page.split("__TITLE__", 1)
    middle, tail = rest.split("__DATA__", 1)  # split, not replace: a title's own "__DATA__" stays text
    return head + html.escape(title or "kinetext motion") + middle + data + tail


def _check_path(path: str | Path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"{path}: an interactive view must end in .html")
    return path


def write_html(path: str | Path, positions: np.ndarray, fps: float, sentence: str = "") -> Path:
    """Write the interactive view of one motion to `path` (.html), atomically. Returns the path."""
    path = _check_path(path)
    return atomic_write_text(path, viewer_page([Take(positions, fps)], sentence))


def write_takes_html(path: str | Path, takes: Sequence[Take], title: str = "") -> Path:
    """Write several takes (e.g. one sentence's seeds) side by side in one view to `path` (.html), atomically."""
    path = _check_path(path)
    return atomic_write_text(path, viewer_page(takes, title))
