"""HumanML3D-processed KIT-ML: `new_joints/NNNNN.npy` (frames x 21 x 3), `texts/NNNNN.txt`
(lines `sentence#tokens#start#end`, start/end in seconds, 0/0 = the whole motion), `train.txt`/`val.txt`/`test.txt`.

HumanML3D's KIT joints are y-up at 12.5 fps in the 21-joint KIT order, in millimetres; a folder whose bodies
are under 10 units tall is taken to be in metres and scaled to mm. HumanML3D faces +z with +x the body's left,
as kinetext does, so no axis change is needed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinetext.io.textfile import read_utf8, require_regular
from kinetext.motion.types import Motion, MotionFormatError
from kinetext.skeleton import NUM_JOINTS
from kinetext.text.words import EmptySentenceError, validate_sentence

H3D_FPS = 12.5
SPLIT_FILES = {"train": "train.txt", "val": "val.txt", "test": "test.txt"}
MAX_FRAMES = 1_000_000  # 22 hours at 12.5 fps; HumanML3D motions are under 10 s
MAX_TEXT_BYTES = 16 * 2**20
MAX_SECONDS = MAX_FRAMES / H3D_FPS  # start/end beyond this are no time in a motion (and would overflow to frames)
_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")  # a motion id names files inside the folder: no separators, no ".."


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


def _read_lines(p: Path, what: str) -> list[str]:
    return read_utf8(p, what, MAX_TEXT_BYTES).splitlines()


def _short(s: str, n: int = 60) -> str:
    return repr(s if len(s) <= n else s[:n] + "...")


def read_texts(path: str | Path) -> list[H3DText]:
    """Lines `sentence#tokens#start#end`; blank lines and sentences without words are skipped. Sentences are
    cleaned by `validate_sentence`; start/end are seconds, 0/0 (or nan) = the whole motion, else 0 <= start < end."""
    out = []
    p = Path(path)
    lines = _read_lines(p, "text file")
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        parts = line.split("#")
        if len(parts) < 4:
            raise MotionFormatError(f"{p}: line {k}: expected 'sentence#tokens#start#end', got {_short(line)}")
        sentence, tokens, start_s, end_s = "#".join(parts[:-3]), parts[-3], parts[-2], parts[-1]
        try:
            start, end = float(start_s or 0), float(end_s or 0)
        except ValueError:
            raise MotionFormatError(
                f"{p}: line {k}: start/end must be numbers, got {_short(start_s)}, {_short(end_s)}"
            ) from None
        if math.isinf(start) or math.isinf(end) or max(abs(start), abs(end)) > MAX_SECONDS:
            raise MotionFormatError(f"{p}: line {k}: start/end must be finite seconds (at most {MAX_SECONDS:g}), "
                                    f"got {start}, {end}")  # fmt: skip
        nan = math.isnan(start) or math.isnan(end)
        if not nan and not (start == 0 and end == 0) and not 0 <= start < end:
            raise MotionFormatError(f"{p}: line {k}: expected 0 <= start < end (seconds), got {start}, {end}")
        try:
            sentence = validate_sentence(sentence)
        except EmptySentenceError:
            continue
        except ValueError as e:
            raise MotionFormatError(f"{p}: line {k}: {e}") from None
        out.append(H3DText(sentence, tokens.strip(), start, end))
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
        for k, line in enumerate(_read_lines(f, "split file"), start=1):
            mid = line.strip()
            if not mid:
                continue
            if not _ID.fullmatch(mid) or mid.strip(".") == "":
                raise MotionFormatError(f"{f}: line {k}: {_short(mid)} is not a motion id (letters, digits, _ . -)")
            if mid in out and out[mid] != split:
                raise MotionFormatError(f"{f}: line {k}: id {mid!r} is already in the {out[mid]} split")
            out[mid] = split
    if not found:
        raise MotionFormatError(f"{r}: no split files ({', '.join(SPLIT_FILES.values())})")
    return out


def read_joints(path: str | Path, fps: float = H3D_FPS) -> Motion:
    """new_joints/NNNNN.npy -> Motion (mm, y-up). Never unpickles; the header is checked (numeric dtype, shape,
    at most MAX_FRAMES frames) through a memory map before any data is read."""
    p = Path(path)
    require_regular(p, "joints file")  # a FIFO would hang np.load; the size is bounded by the frame check
    try:
        a = np.load(p, mmap_mode="r", allow_pickle=False)
    except Exception as e:  # numpy raises OSError, ValueError, EOFError, SyntaxError, TokenError... on bad headers
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise MotionFormatError(f"{p}: cannot read as a .npy array ({msg[:200]})") from None
    if not isinstance(a, np.ndarray):  # an .npz archive
        if hasattr(a, "close"):
            a.close()
        raise MotionFormatError(f"{p}: expected one .npy array, got a {type(a).__name__}")
    if a.dtype.kind not in "fiub":
        raise MotionFormatError(f"{p}: expected real numbers, got dtype {a.dtype}")
    if a.ndim >= 1 and a.shape[0] > MAX_FRAMES:
        raise MotionFormatError(f"{p}: {a.shape[0]} frames, at most {MAX_FRAMES} are allowed")
    if a.ndim == 2 and a.shape[1] == NUM_JOINTS * 3:
        a = a.reshape(-1, NUM_JOINTS, 3)
    if a.ndim != 3 or a.shape[1:] != (NUM_JOINTS, 3):
        raise MotionFormatError(f"{p}: expected (frames, {NUM_JOINTS}, 3) joint positions, got shape {a.shape}")
    if a.shape[0] < 1:
        raise MotionFormatError(f"{p}: no frames")
    with np.errstate(over="ignore", invalid="ignore"):  # values beyond float32 become inf and are refused below
        a = np.array(a, dtype=np.float32)
    if not np.isfinite(a).all():
        k = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise MotionFormatError(f"{p}: frame {k}: non-finite value (or beyond float32)")
    height = float(np.median(a[..., 1].max(axis=1) - a[..., 1].min(axis=1)))
    if height < 10.0:  # a body under 10 units tall: metres
        a = a * np.float32(1000.0)
        if not np.isfinite(a).all():
            raise MotionFormatError(f"{p}: values overflow when scaled from metres to mm")
    return Motion(a, fps=fps, name=p.stem, meta={"units_scaled": height < 10.0})


def h3d_clips(root: str | Path, motion_id: str, split: str, fps: float = H3D_FPS) -> list[H3DClip]:
    """The clips of one motion: the whole motion with its whole-motion sentences, plus one clip per
    sub-range annotation (HumanML3D's own convention), each with the frames of its range."""
    r = Path(root)
    if not _ID.fullmatch(motion_id) or motion_id.strip(".") == "":
        raise MotionFormatError(f"{r}: {_short(motion_id)} is not a motion id (letters, digits, _ . -)")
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
