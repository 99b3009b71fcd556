"""The Python API: load a model, generate a motion from a sentence, save it in any format.

    import kinetext
    model = kinetext.load()  # the bundled model; or kinetext.load("run/best.safetensors")
    motion = model.generate("a person walks forward", seconds=4, seed=0)
    print(motion.positions.shape, motion.fps)  # (50, 21, 3) mm y-up, 12.5
    motion.save("walk.bvh"); motion.save("walk.html")  # the format by extension

The same road as `kinetext generate` (kinetext/commands/generate_cmd.py): `Generator.load` with the command's
defaults (body fit with planted feet, clause splitting, unseen verbs read through WordNet, one torch thread), then
`Generator.generate`; files are written by `render.export.write_motion` with the command's metadata (sentence,
model id, seed, segments, rewrites), so a motion saved here is the file the command writes, byte for byte
(tests/test_api.py). `save(path, **options)` hands its keyword options to `render.export.ExportOptions`.
`save_takes` puts several motions (e.g. one sentence's seeds) side by side in one interactive .html view.
`kinetext.load`, `kinetext.Model`, `kinetext.GeneratedMotion` and `kinetext.save_takes` are this module's,
handed out by kinetext/__init__.py on first use (so `import kinetext` alone loads nothing heavy).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["GeneratedMotion", "Model", "load", "save_takes"]

MAX_SEED = 2**63 - 1  # as `kinetext generate --seed`


@dataclass
class GeneratedMotion:
    """One generated motion: global joint positions (frames, 21, 3) float32 in mm, y-up, KIT joint order
    (`kinetext.skeleton.JOINT_NAMES`), at `fps`; and how it was made."""

    sentence: str
    positions: np.ndarray
    fps: float
    seed: int = 0
    model_id: str = ""
    segments: list[dict] = field(default_factory=list)  # {"start", "end", "upper", "lower"} in frames
    rewrites: list[tuple[str, str]] = field(default_factory=list)  # (word, read as): words the model never saw

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def seconds(self) -> float:
        return self.frames / self.fps

    def save(self, path: str | os.PathLike, **options) -> Path:
        """Write the motion to `path`, the format by its extension (.npy .json .bvh .mp4 .gif .html .png; see
        `kinetext.render.export`), atomically; returns the path written (an .mp4 without ffmpeg becomes a .gif).
        `options` are `render.export.ExportOptions` fields (e.g. `titles=`), passed through unchanged."""
        from kinetext.render.export import write_motion

        return write_motion(path, self.positions, self.fps, _export_options(self, options))


def _export_options(motion: GeneratedMotion, options: dict):
    from kinetext.generation.generate import output_metadata
    from kinetext.render.export import ExportOptions

    known = [f.name for f in dataclasses.fields(ExportOptions)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"save: unknown option {unknown[0]!r} (known: {', '.join(known)})")
    base = {"sentence": motion.sentence, "model_id": motion.model_id, "extra": output_metadata(motion)}
    return ExportOptions(**{**base, **options})


class Model:
    """A loaded checkpoint (`kinetext.load`); `generate` turns a sentence into a GeneratedMotion."""

    def __init__(self, generator) -> None:
        self.generator = generator  # a kinetext.generation.generate.Generator

    @property
    def fps(self) -> float:
        return self.generator.fps

    @property
    def model_id(self) -> str:
        return self.generator.model_id

    def __repr__(self) -> str:
        return f"kinetext.Model({self.model_id}, {self.fps:g} fps)"

    def generate(
        self,
        sentence: str,
        seconds: float | None = None,
        frames: int | None = None,
        seed: int = 0,
        split: bool = True,
    ) -> GeneratedMotion:
        """One sentence -> a motion. Length: `seconds` or `frames` (at the model's fps), else predicted from the
        sentence. `split`: generate "A, then B" clause by clause (as the command; False: all at once). The motion's
        `sentence` is the one given (as the command records it)."""
        if seconds is not None and frames is not None:
            raise ValueError("generate: give seconds or frames, not both")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed <= MAX_SEED:
            raise ValueError(f"generate: seed must be a whole number in 0..2**63-1, got {seed!r}")
        g = self.generator.generate(sentence, seconds=seconds, frames=frames, seed=int(seed), split=split)
        return GeneratedMotion(
            sentence=sentence, positions=g.positions, fps=g.fps, seed=g.seed, model_id=self.model_id,
            segments=g.segments, rewrites=list(g.rewrites),
        )  # fmt: skip


def load(
    checkpoint: str | os.PathLike | None = None,
    *,
    device: str = "cpu",
    threads: int | None = 1,
    fit: bool = True,
    feet: bool = True,
    literal: bool = False,
    trust_checkpoint: bool = False,
) -> Model:
    """The bundled model (`checkpoint=None`) or a .safetensors checkpoint, as `kinetext generate` loads it.

    `threads`: torch CPU threads for the process (1, the command's default, is fastest for generation; None
    leaves torch's setting). `fit=False`: the positions as the model predicts them (no rigid body, no feet);
    `feet=False`: the rigid body without planted feet. `literal`: read every word as written (no WordNet
    relatives). `trust_checkpoint`: see `kinetext.models.bundle.load_bundle`."""
    from kinetext.generation.generate import Generator
    from kinetext.motion.fit import FitConfig

    gen = Generator.load(
        checkpoint, device=device, threads=threads, fit=FitConfig(feet=feet) if fit else None,
        trust=trust_checkpoint, lexicon=not literal,
    )  # fmt: skip
    return Model(gen)


def save_takes(path: str | os.PathLike, motions: Sequence[GeneratedMotion], title: str | None = None) -> Path:
    """Several motions side by side in one interactive view (.html; `render.html.write_takes_html`), one clock and
    one camera for all. Each panel is labelled with its seed when the sentences agree, else with its sentence;
    the title defaults to the shared sentence."""
    from kinetext.render.html import Take, write_takes_html

    if not motions:
        raise ValueError("save_takes: no motions")
    same = len({m.sentence for m in motions}) == 1
    takes = [Take(m.positions, m.fps, f"seed {m.seed}" if same else m.sentence) for m in motions]
    return write_takes_html(path, takes, (motions[0].sentence if same else "") if title is None else title)
