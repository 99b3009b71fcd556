"""Model kinds by name: the paper's model registers as "ours"; the baselines register themselves the same way.

`build_model(config)` dispatches on `config.model.kind`; a builder takes the full `TrainConfig` and returns a
`MotionTextModel`. Modules named in `_BUILTIN` are imported on first use, so registering is one line there.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from kinetext.config import TrainConfig
    from kinetext.models.base import MotionTextModel

Builder = Callable[["TrainConfig"], "MotionTextModel"]
_REGISTRY: dict[str, Builder] = {}
# kind -> module that registers it when imported
_BUILTIN: dict[str, str] = {
    "ours": "kinetext.models.hierarchical",
    "jl2p": "kinetext.models.jl2p",
    "lin": "kinetext.models.lin2018",
}


def register_model(kind: str) -> Callable[[Builder], Builder]:
    def deco(builder: Builder) -> Builder:
        _REGISTRY[kind] = builder
        return builder

    return deco


def _load(kind: str) -> Builder:
    if kind not in _REGISTRY and kind in _BUILTIN:
        try:
            importlib.import_module(_BUILTIN[kind])
        except ModuleNotFoundError as e:
            if e.name != _BUILTIN[kind]:
                raise
    if kind not in _REGISTRY:
        raise ValueError(f"unknown model kind {kind!r} (known: {', '.join(available_models())})")
    return _REGISTRY[kind]


def available_models() -> list[str]:
    known = set(_REGISTRY)
    for kind, module in _BUILTIN.items():
        if importlib.util.find_spec(module) is not None:
            known.add(kind)
    return sorted(known)


def build_model(config: TrainConfig) -> MotionTextModel:
    model = _load(config.model.kind)(config)
    model.kind = config.model.kind
    return model
