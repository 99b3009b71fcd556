"""The road to positions: what a model family's generator implements, so that every caller (the `generate`
command and its batch job, the demo, `render`, every evaluation protocol, fidelity, the experiments) reaches it
the same way: a list of `GenerationRequest`s in, one `Generation` each out (docs/design.md, "The road to
positions").

Implementations: `kinetext.generation.generate.Generator` (the paper model, its ablations and the baselines, any
`kinetext.models.base.MotionFamily`) and `kinetext.generation.masked.MaskedGenerator` (the token family).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from kinetext.generation.generate import DEFAULT_FIT, Generation
from kinetext.generation.request import GenerationRequest
from kinetext.motion.fit import FitConfig


@runtime_checkable
class MotionGenerator(Protocol):
    """Sentences -> motions from one loaded checkpoint.

    `run` is the road: every request in order, in batches, positions fitted to the checkpoint's body unless
    `fit` is None; `generate_batch` / `generate` are the user's shorthands for requests sharing their options."""

    fps: float
    fit: FitConfig | None
    model_id: str

    def run(
        self,
        requests: Sequence[GenerationRequest],
        batch_size: int = 32,
        progress: bool = False,
        on_batch: Callable[[int], None] | None = None,
    ) -> list[Generation]: ...

    def fit_body(self, positions: np.ndarray, config: FitConfig = DEFAULT_FIT) -> np.ndarray:
        """(T, 21, 3) positions fitted to the checkpoint's rigid body, feet planted, as `run` fits them."""
        ...

    def generate_batch(self, sentences: Sequence[str], *args, **kwargs) -> list[Generation]: ...

    def generate(self, sentence: str, *args, **kwargs) -> Generation: ...
