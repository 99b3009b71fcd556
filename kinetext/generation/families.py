"""Model families by checkpoint file: the one place a second family plugs in.

A checkpoint's family is read from its header (`Family.holds`, header only; `family_of`), and `Family.load` loads the
file as that family's `MotionGenerator` (kinetext.generation.road). The paper's family (the paper model, its ablations
and the baselines: `kinetext.generation.generate.Generator`) is the default and claims every file no other family
holds; `Generator.load`, `kinetext evaluate` and therefore every command, the demo, `render` and the experiments
go through `family_of`. A new family registers one `Family` here (or with `register_family` from its own code).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from kinetext.generation.road import MotionGenerator
    from kinetext.motion.fit import FitConfig

PAPER = "paper"


@dataclass(frozen=True)
class Family:
    """`holds(path)`: whether the file is this family's (reads its header only; False for anything else).
    `load(path, fit=, lexicon=, **options)`: the loaded generator, fitted to its body with `fit` (None: positions as
    the model predicts them), unseen words read through the lexicon when `lexicon`; `options` are the family's own
    (the token family: `encoder`, `tokenizer`, `decoding`, `snap`). `method`: its name in evaluation tables."""

    name: str
    description: str
    method: str
    holds: Callable[[Path], bool]
    load: Callable[..., MotionGenerator]


_FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    if family.name == PAPER:
        raise ValueError(f"{PAPER!r} is the default family (kinetext.generation.generate.Generator)")
    _FAMILIES[family.name] = family
    return family


def families() -> list[str]:
    """Every family's name: the paper's first, then the registered ones."""
    return [PAPER, *_FAMILIES]


def get_family(name: str) -> Family:
    """A registered family by name; ValueError naming the known ones."""
    if name not in _FAMILIES:
        raise ValueError(f"unknown model family {name!r} (registered: {', '.join(_FAMILIES) or 'none'})")
    return _FAMILIES[name]


def family_of(path: str | os.PathLike) -> Family | None:
    """The registered family that holds `path`, or None: the paper's family (its own loader judges the file)."""
    p = Path(path)
    for family in _FAMILIES.values():
        if family.holds(p):
            return family
    return None


def _tokens_holds(path: Path) -> bool:
    from kinetext.models.masked import is_masked_file

    return is_masked_file(path)


def _tokens_load(path: Path, fit: FitConfig | None, lexicon: bool = True, **options) -> MotionGenerator:
    from kinetext.generation.masked import MaskedGenerator

    gen = MaskedGenerator.load(path, fit=fit, lexicon=lexicon, **options)
    if fit is None:  # MaskedGenerator.load reads fit=None as "the length model's fit"; here it means unfitted
        gen.fit = None
    return gen


register_family(
    Family(
        name="tokens",
        description="kinetext's masked motion-token generator (residual VQ tokenizer + masked transformer)",
        method="kinetext tokens",
        holds=_tokens_holds,
        load=_tokens_load,
    )
)
