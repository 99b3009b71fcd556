"""3D stick-figure videos (.mp4 through ffmpeg, .gif through Pillow) of one or several motions side by side.

Matplotlib (Agg) draws each frame; the artists are made once and only their data change per frame, and the
RGB buffer is piped straight to ffmpeg (imageio-ffmpeg's bundled binary, else one on PATH). Without ffmpeg an
.mp4 request falls back to a .gif beside it. The camera follows the root's ground position, smoothed over
about a second, so long walks stay in view; a floor grid moves with the world so that travel is visible.
Axes: kinetext is y-up with +x the character's left; the plot shows (-x, z, y) so the picture is not mirrored.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import textwrap
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_path
from kinetext.io.positions import check_motions
from kinetext.skeleton import BODY_PARTS, PARENTS

TRAIL_COLOUR = "#9467bd"
GRID_COLOUR = "#bbbbbb"
PART_COLOURS = {
    "trunk": "#333333",
    "left_arm": "#d62728",
    "right_arm": "#1f77b4",
    "left_leg": "#ff7f0e",
    "right_leg": "#2ca02c",
}


@dataclass(frozen=True)
class StickConfig:
    width_in: float = 6.4
    height_in: float = 4.8
    dpi: int = 100
    view_radius_mm: float = 900.0  # half-width of the box the camera keeps around the root
    height_mm: float = 2000.0  # the vertical extent shown (the floor is at the bottom)
    zoom: float = 1.3
    follow_seconds: float = 1.0  # smoothing window of the camera's root tracking
    elevation: float = 15.0
    azimuth: float = -60.0
    grid_mm: float = 500.0
    trail: bool = True
    crf: int = 23  # ffmpeg quality for .mp4


def find_ffmpeg() -> str | None:
    """An ffmpeg executable: $KINETEXT_FFMPEG, imageio-ffmpeg's bundled binary, or one on PATH."""
    env = os.environ.get("KINETEXT_FFMPEG")
    if env:
        return env if Path(env).exists() else None
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # not installed, or its binary is missing on this platform
        return shutil.which("ffmpeg")


@functools.lru_cache(maxsize=4)
def video_codec(ffmpeg: str) -> list[str]:
    """libx264 when this ffmpeg has it (imageio-ffmpeg's does), else the built-in mpeg4 encoder."""
    try:
        out = subprocess.run([ffmpeg, "-hide_banner", "-encoders"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    if " libx264 " in out:
        return ["-c:v", "libx264", "-preset", "veryfast"]
    return ["-c:v", "mpeg4", "-q:v", "3"]


def _to_plot(p: np.ndarray) -> np.ndarray:
    """kinetext (x left, y up, z forward) -> plot (X, Y, Z-up), a proper rotation (no mirror)."""
    return np.stack([-p[..., 0], p[..., 2], p[..., 1]], axis=-1)


def _smooth(track: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(track) < 2:
        return track
    pad = window // 2
    padded = np.pad(track, ((pad, pad), (0, 0)), mode="edge")
    kernel = np.ones(window) / window
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid")[: len(track)] for k in range(2)], axis=-1)


def camera_track(positions: np.ndarray, fps: float, config: StickConfig = StickConfig()) -> np.ndarray:
    """(T,21,3) -> (T,2) the camera's centre on the floor per frame, in plot coordinates (-x, z)."""
    root = _to_plot(np.asarray(positions, dtype=np.float64)[:, 0])[:, :2]
    return _smooth(root, max(1, int(round(config.follow_seconds * fps))))


class _Panel:
    """One 3D axes showing one motion; artists made once, updated per frame."""

    def __init__(self, fig, ax, positions: np.ndarray, fps: float, config: StickConfig):
        self.ax = ax
        self.p = _to_plot(np.asarray(positions, dtype=np.float64))
        self.config = config
        self.centre = camera_track(positions, fps, config)
        r = config.view_radius_mm
        ax.set_box_aspect((1, 1, config.height_mm / (2 * r)), zoom=config.zoom)
        ax.view_init(elev=config.elevation, azim=config.azimuth)
        ax.set_axis_off()
        ax.set_zlim(0, config.height_mm)
        # a floor grid in world coordinates, redrawn around the camera (so it slides past as the body travels)
        self.n_grid = int(np.ceil(2 * r / config.grid_mm)) + 1
        (self.grid,) = ax.plot([], [], [], color=GRID_COLOUR, lw=0.6)  # one artist, segments split by NaN
        self.bones = []  # one polyline per body part (parent chain into the part): 5 artists, not 20
        for part, joints in BODY_PARTS.items():
            chain = [PARENTS[joints[0]], *joints] if PARENTS[joints[0]] >= 0 else list(joints)
            (line,) = ax.plot([], [], [], color=PART_COLOURS[part], lw=2.2, solid_capstyle="round")
            self.bones.append((line, chain))
        (self.joints,) = ax.plot([], [], [], "o", color="k", ms=2.0)
        (self.trail,) = ax.plot([], [], [], color=TRAIL_COLOUR, lw=1.0, alpha=0.8)

    def update(self, t: int) -> None:
        p = self.p[t]
        for line, chain in self.bones:
            line.set_data_3d(p[chain, 0], p[chain, 1], p[chain, 2])
        self.joints.set_data_3d(p[:, 0], p[:, 1], p[:, 2])
        cx, cy = self.centre[t]
        r = self.config.view_radius_mm
        self.ax.set_xlim(cx - r, cx + r)
        self.ax.set_ylim(cy - r, cy + r)
        if self.config.trail:  # 3D lines are not clipped to the axes: hide the part outside the view box
            tr = self.p[: t + 1, 0, :2].copy()
            tr[(np.abs(tr[:, 0] - cx) > r) | (np.abs(tr[:, 1] - cy) > r)] = np.nan
            self.trail.set_data_3d(tr[:, 0], tr[:, 1], np.zeros(len(tr)))
        g = self.config.grid_mm
        xs = np.ceil((cx - r) / g) * g + g * np.arange(self.n_grid)
        ys = np.ceil((cy - r) / g) * g + g * np.arange(self.n_grid)
        xs, ys = xs[xs <= cx + r], ys[ys <= cy + r]
        nan_x, nan_y = np.full(len(xs), np.nan), np.full(len(ys), np.nan)
        gx = np.concatenate(
            [
                np.stack([xs, xs, nan_x], 1).ravel(),
                np.stack([np.full_like(ys, cx - r), np.full_like(ys, cx + r), nan_y], 1).ravel(),
            ]
        )
        gy = np.concatenate(
            [
                np.stack([np.full_like(xs, cy - r), np.full_like(xs, cy + r), nan_x], 1).ravel(),
                np.stack([ys, ys, nan_y], 1).ravel(),
            ]
        )
        self.grid.set_data_3d(gx, gy, np.zeros(len(gx)))


def _figure(motions: list[np.ndarray], fps: float, titles: Sequence[str], sentence: str, config: StickConfig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # a Figure without pyplot: no global state, no GUI backend

    n = len(motions)
    fig = Figure(figsize=(config.width_in * (1 + 0.6 * (n - 1)), config.height_in), dpi=config.dpi)
    FigureCanvasAgg(fig)
    panels = []
    for k, m in enumerate(motions):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        panels.append(_Panel(fig, ax, m, fps, config))
        if k < len(titles) and titles[k]:  # figure text: the axes' own title would sit above the figure
            y = 0.86 if sentence else 0.95
            fig.text((k + 0.5) / n, y, titles[k], ha="center", va="top", fontsize=9, parse_math=False)
    if sentence:
        title = "\n".join(textwrap.wrap(sentence, width=int(70 * (1 + 0.6 * (n - 1)))))
        fig.suptitle(title, fontsize=10, parse_math=False)  # a "$" in a sentence is text, not mathtext
    # the axes reach above the figure: the projected box's top corners are empty, the body fills the frame
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.03, top=1.25, wspace=0.0)
    return fig, panels


def _frames_rgb(fig, panels, n_frames: int):
    canvas = fig.canvas
    for t in range(n_frames):
        for panel in panels:
            panel.update(min(t, len(panel.p) - 1))
        canvas.draw()
        yield np.asarray(canvas.buffer_rgba())  # (H, W, 4) uint8, a view: consume before the next frame


def render_stick(
    motions: np.ndarray | Sequence[np.ndarray],
    fps: float,
    path: str | Path,
    sentence: str = "",
    titles: Sequence[str] = (),
    config: StickConfig = StickConfig(),
) -> Path:
    """Render one (T,21,3) motion, or several side by side, to `path` (.mp4 or .gif). Returns the written path:
    an .mp4 request without any ffmpeg is written as .gif beside it (with a warning)."""
    path = Path(path)
    motions = check_motions(motions, fps, "render")
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"{path}: a stick-figure video must end in .mp4 or .gif")
    ffmpeg = find_ffmpeg() if suffix == ".mp4" else None
    if suffix == ".mp4" and ffmpeg is None:
        warnings.warn(f"{path}: no ffmpeg found (install imageio-ffmpeg); writing a GIF instead", stacklevel=2)
        path, suffix = path.with_suffix(".gif"), ".gif"
    if suffix == ".gif":
        motions, fps = _gif_rate(motions, fps)
    fig, panels = _figure(motions, fps, titles, sentence, config)
    n_frames = max(len(m) for m in motions)
    try:
        with atomic_path(path, suffix=suffix) as tmp:
            if suffix == ".mp4":
                _write_mp4(ffmpeg, tmp, _frames_rgb(fig, panels, n_frames), fps, config)
            else:
                _write_gif(tmp, _frames_rgb(fig, panels, n_frames), fps)
    finally:
        # a Figure is a web of reference cycles holding native Agg buffers: left to the cyclic collector it
        # lives until a rare full collection (the demo's memory grew by MBs per request); clear it now
        fig.clear()
        panels.clear()
    return path


def gif_fps(fps: float) -> float:
    """The frame rate a GIF can play exactly (its delays are whole centiseconds) closest to `fps` from below."""
    return 100.0 / max(2, int(np.ceil(100.0 / fps - 1e-9)))


def _gif_rate(motions: list[np.ndarray], fps: float) -> tuple[list[np.ndarray], float]:
    """Resample to `gif_fps(fps)` when the delay would not be exact (30 fps -> 25 fps), keeping the duration."""
    from kinetext.motion.resample import resample_positions

    target = gif_fps(fps)
    if abs(100.0 / fps - round(100.0 / fps)) < 1e-6 and 100.0 / fps >= 2:
        return motions, fps
    return [resample_positions(m, fps, target) for m in motions], target


def _write_mp4(ffmpeg: str, path: Path, frames, fps: float, config: StickConfig) -> None:
    first = next(frames)
    h, w, _ = first.shape
    cmd = [
        ffmpeg,
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgba",
        "-s",
        f"{w}x{h}",
        "-framerate",
        f"{fps:.6f}",
        "-i",
        "-",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        *video_codec(ffmpeg),
        *(["-crf", str(config.crf)] if "libx264" in video_codec(ffmpeg) else []),
        "-pix_fmt",
        "yuv420p",
        "-r",
        f"{fps:.6f}",
        "-f",
        "mp4",
        str(path),
    ]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(first.tobytes())
        for frame in frames:
            proc.stdin.write(frame.tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    err = proc.stderr.read().decode(errors="replace")
    if proc.wait() != 0:
        raise OSError(f"{path}: ffmpeg failed ({err.strip().splitlines()[-1] if err.strip() else 'no message'})")


def _swatch(width: int) -> np.ndarray:
    """Rows of every colour the figure draws, blended towards white (the anti-aliased edges), for the palette."""
    from matplotlib.colors import to_rgb

    colours = [*PART_COLOURS.values(), TRAIL_COLOUR, GRID_COLOUR, "#000000"]
    rows = []
    for c in colours:
        rgb = np.array(to_rgb(c)) * 255
        ramp = np.linspace(0, 1, width)[:, None]
        rows.append(np.repeat((rgb * (1 - ramp) + 255 * ramp)[None], 4, axis=0))
    return np.concatenate(rows).astype(np.uint8)


def _write_gif(path: Path, frames, fps: float) -> None:
    from PIL import Image

    first = next(frames)[..., :3]
    # one palette for the whole clip (from the first frame plus every colour drawn): fast, and no flicker
    palette = Image.fromarray(np.concatenate([first, _swatch(first.shape[1])])).quantize(
        colors=64, method=Image.Quantize.MEDIANCUT
    )

    def q(f: np.ndarray):
        return Image.fromarray(np.ascontiguousarray(f[..., :3])).quantize(palette=palette, dither=Image.Dither.NONE)

    images = [q(first), *(q(f) for f in frames)]
    duration = int(round(100.0 / fps)) * 10  # exact: the motion was resampled to gif_fps first
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)
