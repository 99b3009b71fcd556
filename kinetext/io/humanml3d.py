"""HumanML3D-processed KIT-ML: `new_joints/NNNNN.npy` (frames x 21 x 3), `texts/NNNNN.txt`
(lines `sentence#tokens#start#end`, start/end in seconds, 0/0 = the whole motion), `train.txt`/`val.txt`/`test.txt`.

HumanML3D's KIT joints are y-up at 12.5 fps in the 21-joint KIT order, in millimetres; a folder whose bodies
are under 10 units tall is taken to be in metres and scaled to mm. HumanML3D faces +z with +x the body's left,
as kinetext does, so no axis change is needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinetext.io.motion import Motion, MotionFormatError
from kinetext.skeleton import NUM_JOINTS

H3D_FPS = 12.5
SPLIT_FILES = {"train": "train.txt", "val": "val.txt", "test": "test.txt"}


@dataclass
class H3DText:
    sentence: str
    tokens: str
    start: float  # seconds; 0 with end 0 means the whole motion
    end: float

    @property
    def whole(self) -> bool:
        return (self.start == 0 and self.end == 0) or math.isnan(self.start) or math.isnan(self.end)


@dataclass
class H3DClip:
    id: str
    motion: Motion
    sentences: list[str]
    split: str
    source_file: str
    segment: tuple[int, int] | None = None  # frame range in the source motion, for sub-range annotations
    tokens: list[str] = field(default_factory=list)


def read_texts(path: str | Path) -> list[H3DText]:
    out = []
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise MotionFormatError(f"{p}: text file not found") from None
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        parts = line.split("#")
        if len(parts) < 4:
            raise MotionFormatError(f"{p}: line {k}: expected 'sentence#tokens#start#end', got {line!r}")
        sentence, tokens, start_s, end_s = "#".join(parts[:-3]), parts[-3], parts[-2], parts[-1]
        try:
            start, end = float(start_s or 0), float(end_s or 0)
        except ValueError:
            raise MotionFormatError(f"{p}: line {k}: start/end must be numbers, got {start_s!r}, {end_s!r}") from None
        if sentence.strip():
            out.append(H3DText(sentence.strip(), tokens.strip(), start, end))
    return out


def read_splits(root: str | Path) -> dict[str, str]:
    """Motion id -> split, from train.txt / val.txt / test.txt (an id in two files is an error)."""
    r = Path(root)
    out: dict[str, str] = {}
    found = False
    for split, name in SPLIT_FILES.items():
        f = r / name
        if not f.exists():
            continue
        found = True
        for k, line in enumerate(f.read_text().splitlines(), start=1):
            mid = line.strip()
            if not mid:
                continue
            if mid in out and out[mid] != split:
                raise MotionFormatError(f"{f}: line {k}: id {mid!r} is already in the {out[mid]} split")
            out[mid] = split
    if not found:
        raise MotionFormatError(f"{r}: no split files ({', '.join(SPLIT_FILES.values())})")
    return out


def read_joints(path: str | Path, fps: float = H3D_FPS) -> Motion:
    """new_joints/NNNNN.npy -> Motion (mm, y-up)."""
    p = Path(path)
    try:
        a = np.load(p, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise MotionFormatError(f"{p}: cannot read as a .npy array ({e})") from None
    if a.ndim == 2 and a.shape[1] == NUM_JOINTS * 3:
        a = a.reshape(-1, NUM_JOINTS, 3)
    if a.ndim != 3 or a.shape[1:] != (NUM_JOINTS, 3):
        raise MotionFormatError(f"{p}: expected (frames, {NUM_JOINTS}, 3) joint positions, got shape {a.shape}")
    if a.shape[0] < 1:
        raise MotionFormatError(f"{p}: no frames")
    if not np.isfinite(a).all():
        k = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise MotionFormatError(f"{p}: frame {k}: non-finite value")
    a = a.astype(np.float32)
    height = float(np.median(a[..., 1].max(axis=1) - a[..., 1].min(axis=1)))
    if height < 10.0:  # a body under 10 units tall: metres
        a = a * 1000.0
    return Motion(a, fps=fps, name=p.stem, meta={"units_scaled": height < 10.0})


def h3d_clips(root: str | Path, motion_id: str, split: str, fps: float = H3D_FPS) -> list[H3DClip]:
    """The clips of one motion: the whole motion with its whole-motion sentences, plus one clip per
    sub-range annotation (HumanML3D's own convention), each with the frames of its range."""
    r = Path(root)
    jp = r / "new_joints" / f"{motion_id}.npy"
    tp = r / "texts" / f"{motion_id}.txt"
    motion = read_joints(jp, fps)
    texts = read_texts(tp)
    if not texts:
        raise MotionFormatError(f"{tp}: no sentences")
    out: list[H3DClip] = []
    whole = [t for t in texts if t.whole]
    if whole:
        out.append(
            H3DClip(motion_id, motion, [t.sentence for t in whole], split, str(jp), None, [t.tokens for t in whole])
        )
    ranges: dict[tuple[int, int], list[H3DText]] = {}
    for t in texts:
        if t.whole:
            continue
        a, b = int(round(t.start * fps)), min(int(round(t.end * fps)), motion.frames)
        if b - a < 2:
            raise MotionFormatError(f"{tp}: range {t.start}-{t.end} s leaves {max(b - a, 0)} frames")
        ranges.setdefault((a, b), []).append(t)
    for k, ((a, b), ts) in enumerate(sorted(ranges.items())):
        sub = Motion(motion.positions[a:b], fps=fps, name=f"{motion_id}_{k}", meta=motion.meta)
        out.append(
            H3DClip(f"{motion_id}_{k}", sub, [t.sentence for t in ts], split, str(jp), (a, b), [t.tokens for t in ts])
        )
    return out
