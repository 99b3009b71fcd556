"""The evaluator's file: one safetensors file of weights and normalisation buffers, with a JSON header (kind,
format version, config, text encoder identity and width, kinetext version, training summary)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from kinetext.evaluation.evaluator.model import EvaluatorConfig, TextMotionEvaluator

EVALUATOR_KIND = "kinetext-text-motion-evaluator"
EVALUATOR_FORMAT = 1


def save_evaluator(model: TextMotionEvaluator, path: str | Path) -> Path:
    """One safetensors file (weights + normalisation) with a JSON header; written atomically."""
    from safetensors.torch import save_file

    from kinetext import __version__

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "kind": EVALUATOR_KIND,
        "format": str(EVALUATOR_FORMAT),
        "config": json.dumps(asdict(model.config)),
        "text_identity": model.text_identity,
        "text_dim": str(model.text_dim),
        "kinetext_version": __version__,
        "training": json.dumps(model.meta),
    }
    state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    from kinetext.atomic import atomic_path

    with atomic_path(path, suffix=".tmp") as tmp:  # removed again if the write fails (disk full)
        save_file(state, str(tmp), metadata=meta)
    return path


def load_evaluator(path: str | Path) -> TextMotionEvaluator:
    """Read an evaluator file (refusing other kinds of file and newer formats), in eval mode."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"evaluator checkpoint not found: {path}")
    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
    except Exception as e:  # safetensors raises its own error types for a damaged header
        raise ValueError(f"{path}: not a safetensors file ({e})") from None
    if meta.get("kind") != EVALUATOR_KIND:
        raise ValueError(f"{path}: not a kinetext evaluator checkpoint (kind {meta.get('kind')!r})")
    if int(meta.get("format", "0")) > EVALUATOR_FORMAT:
        raise ValueError(f"{path}: evaluator format {meta['format']} is newer than {EVALUATOR_FORMAT}")
    config = EvaluatorConfig.from_dict(json.loads(meta["config"]))
    model = TextMotionEvaluator(config, int(meta["text_dim"]), meta["text_identity"])
    model.load_state_dict(load_file(str(path)))
    model.meta = json.loads(meta.get("training", "{}"))
    model.eval()
    return model
