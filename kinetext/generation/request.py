"""What one motion is asked of a generator (`Generator.run`): a sentence and how to generate it.

Every road from a checkpoint to positions (the `generate` command, the batch job, the demo, `render`, every
evaluation protocol, fidelity) is a list of these handed to `Generator.run`; `Generator.generate_batch` is the
user's shorthand for a list that shares its length, seed and options.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinetext.motion.representation import FEATURE_DIM

Start = tuple[tuple[float, float], float]  # ((x, z) mm on the floor, heading rad): where the trajectory starts
ORIGIN: Start = ((0.0, 0.0), 0.0)  # the origin, facing +z


@dataclass(frozen=True, eq=False)
class GenerationRequest:
    """One motion to generate.

    - `sentence`: the text (validated by `kinetext.text.words.validate_sentence`).
    - `frames`: the total length at the generator's fps; None: its length model's (per clause when split).
    - `initial_pose`: (64,) raw (de-normalised) features of the first pose; None: the model's own start (the pose
      its start-pose head predicts from the sentence, else its default pose).
    - `start`: where the trajectory starts on the floor, ((x, z) mm, heading rad).
    - `seed`: `torch.manual_seed(seed)` before its batch (requests of one seed are batched together).
    - `split`: decode its clauses in turn (`generation.clauses`); False: the whole sentence at once.
    - `lexicon`: read words outside the training vocabulary as their WordNet relatives (a Generator with a
      lexicon); False: as written.
    """

    sentence: str
    frames: int | None = None
    initial_pose: np.ndarray | None = None
    start: Start = ORIGIN
    seed: int = 0
    split: bool = True
    lexicon: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.sentence, str) or not self.sentence.strip():
            raise ValueError(f"empty sentence: {self.sentence!r}")
        if self.initial_pose is not None:
            pose = np.asarray(self.initial_pose, dtype=np.float32)
            if pose.shape != (FEATURE_DIM,):
                raise ValueError(f"initial_pose must be ({FEATURE_DIM},) raw features, got {pose.shape}")
            if not np.isfinite(pose).all():
                raise ValueError("initial_pose has non-finite values")
            object.__setattr__(self, "initial_pose", pose)
        (x, z), heading = self.start
        if not all(np.isfinite(float(v)) for v in (x, z, heading)):
            raise ValueError(f"start must be finite ((x, z), heading), got {self.start!r}")
