"""Evaluate checkpoints on a dataset store, or train the text–motion evaluator: the work behind `kinetext evaluate`.

`evaluate_checkpoints` loads each checkpoint with its word features (refusing one whose text encoder differs from
this installation's) or, for a token-generator file, its `MaskedGenerator` (docs/evaluation.md, "The token
family"), loads the evaluator when there is one, runs `pipeline.evaluate_split` on each split and
writes the report (tables in Markdown/CSV/LaTeX, Figure 5 per split, results.json) into `out`.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

DEFAULT_EVALUATOR_NAME = "evaluator.safetensors"


def train_and_save_evaluator(
    data: str | os.PathLike,
    out: str | os.PathLike | None,
    seed: int,
    steps: int | None = None,
    text_encoder: str | None = None,
    text_cache: str | os.PathLike | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
    overwrite: bool = False,
) -> Path:
    """Train the evaluator on a store's training split and save it (default: STORE/evaluator.safetensors); an
    existing file there is refused before any training unless `overwrite`."""
    from kinetext.data.store import DatasetStore
    from kinetext.evaluation.evaluator.model import EvaluatorConfig
    from kinetext.evaluation.evaluator.training import train_from_store

    path = Path(out or Path(data) / DEFAULT_EVALUATOR_NAME)
    refuse_existing_evaluator(path, overwrite)
    store = DatasetStore.open(data)
    cfg = EvaluatorConfig(seed=seed)
    if steps is not None:
        if steps < 1:
            raise ValueError(f"--steps must be positive, got {steps}")
        cfg.steps = steps
    if text_encoder:
        cfg.text_encoder = text_encoder
    t0 = time.time()
    model = train_from_store(store, cfg, text_cache, progress=progress, log=log)
    model.save(path)
    log(f"evaluator -> {path} ({model.meta['pairs']} pairs, {cfg.steps} steps, {time.time() - t0:.0f} s)")
    return path


def refuse_existing_evaluator(out: Path, overwrite: bool) -> None:
    """Before any training: never replace a file the user has (a trained model, say) unless --overwrite."""
    from kinetext.atomic import describe_existing

    if out.is_dir():
        raise ValueError(f"{out}: is a folder; --train-evaluator --out names the evaluator file to write")
    if not (out.exists() or out.is_symlink()) or overwrite:
        return
    what = describe_existing(out)
    try:
        from kinetext.models.bundle import read_header

        what += f", a kinetext {read_header(out)['kind']!r} model checkpoint"
    except ValueError:
        try:
            from safetensors import safe_open

            with safe_open(str(out), framework="pt") as f:
                what += f", a safetensors file of kind {(f.metadata() or {}).get('kind', '?')!r}"
        except Exception:  # not a safetensors file at all: the size says enough
            pass
    raise FileExistsError(
        f"{out}: exists ({what}); refusing to replace it with an evaluator: choose another --out or pass --overwrite"
    )


def evaluator_words(evaluator, cache_root: str | os.PathLike | None):
    """The evaluator's word features from this installation's cache; refused when the encoder changed since."""
    from kinetext.text.cache import FeatureCache, default_cache_dir
    from kinetext.text.encoders import make_encoder

    enc = make_encoder(evaluator.config.text_encoder)
    if enc.identity != evaluator.text_identity:
        raise ValueError(
            f"evaluator was trained on word features {evaluator.text_identity!r}, this installation gives "
            f"{enc.identity!r}: retrain it with --train-evaluator"
        )
    cache = FeatureCache(cache_root or default_cache_dir(), enc)
    return lambda s: [np.array(x) for x in cache.get(s)]


def load_family_method(path: str | os.PathLike, family, sentence_encoder=None):
    """A checkpoint of another family than the paper's (kinetext.generation.families) as an evaluation method: its
    generator with every sentence read as written (`lexicon=False`) and positions as the model predicts them
    (`fit=None`; the fitted rows through `fit_body`). The token family: tokenizer beside the file or where it was
    trained, lengths and body from the bundled paper model; `sentence_encoder` instead of the one its file names
    (tests)."""
    options = {"encoder": sentence_encoder} if sentence_encoder is not None else {}
    return family.load(Path(path), fit=None, lexicon=False, **options)


def load_methods(
    paths: Sequence[str], names: Sequence[str] | None, text_cache, trust: bool = False, sentence_encoder=None
) -> tuple[dict, dict]:
    """Methods by name (repeated names get " (2)", " (3)" ...) and each one's word features: a paper-family
    checkpoint as its `ModelBundle` with its word features, another family's file (a token-generator file: its
    `MaskedGenerator`) as its generator (`load_family_method`; named by its `Family.method`, word features None);
    `trust`: --trust-checkpoint (docs/reliability.md)."""
    from kinetext.evaluation import pipeline
    from kinetext.generation.families import family_of
    from kinetext.models.bundle import load_bundle
    from kinetext.text.cache import text_features
    from kinetext.text.encoders import checkpoint_encoder_spec

    if names and len(names) != len(paths):
        raise ValueError(f"--names has {len(names)} names for {len(paths)} checkpoints")
    checkpoints, words = {}, {}
    for k, path in enumerate(paths):
        if (family := family_of(path)) is not None:  # another family: a loaded MotionGenerator, no word features
            name = names[k] if names else family.method
            base, n = name, 2
            while name in checkpoints:
                name, n = f"{base} ({n})", n + 1
            checkpoints[name], words[name] = load_family_method(path, family, sentence_encoder), None
            continue
        ckpt = load_bundle(path, trust=trust)
        name = names[k] if names else pipeline.method_name(ckpt)
        base, n = name, 2
        while name in checkpoints:
            name, n = f"{base} ({n})", n + 1
        spec = ckpt.text_encoder.spec
        checkpoint_encoder_spec(spec, trust, str(path))  # bert:DIR only with --trust-checkpoint
        w, enc = text_features(spec, text_cache)
        if enc["identity"] != ckpt.text_encoder.identity:
            raise ValueError(
                f"{path}: trained on word features {ckpt.text_encoder.identity!r}, "
                f"this installation gives {enc['identity']!r}"
            )
        checkpoints[name], words[name] = ckpt, w
    return checkpoints, words


REPORT_FILES = ("report.md", "results.json")


def refuse_reports(out: str | os.PathLike, splits: Sequence[str]) -> None:
    """FileExistsError when `out` is a file or already holds a report (report.md, results.json, figure5_<split>.png,
    a .csv): before minutes of evaluation, not after. The binding check is at each file's rename."""
    from kinetext.atomic import refuse_existing

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder; --out names the report's folder")
    if not out.is_dir():
        return
    names = [*REPORT_FILES, *(f"figure5_{s}.png" for s in splits)]
    refuse_existing([out / n for n in names] + sorted(out.glob("*.csv")), f" in --out {out} (an earlier report?)")


def evaluate_checkpoints(
    data: str | os.PathLike,
    paths: Sequence[str],
    cfg,
    split: str = "test",
    novel_split: str | None = None,
    names: Sequence[str] | None = None,
    evaluator: str | os.PathLike | None = None,
    text_cache: str | os.PathLike | None = None,
    out: str | os.PathLike = "evaluation",
    command: str = "",
    progress: bool = True,
    log: Callable[[str], None] = print,
    trust: bool = False,
    overwrite: bool = False,
    sentence_encoder=None,
) -> list:
    """Evaluate checkpoints (`paths`) on `split` (and `novel_split` when it has clips) of the store `data` with
    `cfg` (a `pipeline.EvaluationConfig`), write the report into `out`, and return the `SplitResult`s. `paths` may
    mix the paper family's checkpoints and token-generator files (`load_methods`; `sentence_encoder` replaces the
    latter's all-MiniLM-L6-v2, for tests). Without
    `evaluator`, STORE/evaluator.safetensors is used when present; else the modern metrics are skipped.
    Report files that exist are refused (checked before the evaluation and again at each file's rename) unless
    `overwrite`."""
    from kinetext.atomic import no_replace
    from kinetext.data.store import DatasetStore
    from kinetext.evaluation import pipeline, report
    from kinetext.evaluation.evaluator.model import TextMotionEvaluator

    if not overwrite:
        refuse_reports(out, [split] + ([novel_split] if novel_split else []))
    store = DatasetStore.open(data)
    splits = [split]
    if novel_split and novel_split != "none" and novel_split != split:
        if store.split(novel_split):
            splits.append(novel_split)
        else:
            print(f"note: split {novel_split!r} is empty in {store.path}; not evaluated", file=sys.stderr)
    if not store.split(split):
        raise ValueError(f"{store.path}: split {split!r} has no clips")
    checkpoints, words = load_methods(paths, names, text_cache, trust, sentence_encoder)
    for name, m in checkpoints.items():
        fps = getattr(m, "fps", None) if hasattr(m, "run") else None  # a loaded generator (the token family)
        if fps is not None and abs(float(fps) - float(store.fps)) > 1e-6:
            raise ValueError(f"{name}: generates at {fps:g} fps, the store {store.path} is at {store.fps:g} fps")

    model = ev_words = None
    evaluator_path = Path(evaluator) if evaluator else store.path / DEFAULT_EVALUATOR_NAME
    if evaluator or evaluator_path.is_file():
        model = TextMotionEvaluator.load(evaluator_path)
        ev_words = evaluator_words(model, text_cache)
    else:
        print(
            f"note: no evaluator ({evaluator_path} absent): modern metrics skipped; "
            "train one with `kinetext evaluate --train-evaluator --data STORE`",
            file=sys.stderr,
        )
    t0 = time.time()
    results = [
        pipeline.evaluate_split(store, s, checkpoints, words, cfg, model, ev_words, progress=progress) for s in splits
    ]
    elapsed = time.time() - t0

    out = Path(out)
    ev_note = None
    if model is not None:
        meta = model.meta
        ev_note = (
            f"Evaluator: {evaluator_path} ({meta.get('pairs', '?')} training pairs from split "
            f"{meta.get('split', '?')!r}, {meta.get('steps', '?')} steps)."
        )
    extra = ["- checkpoints: " + ", ".join(f"{n} = {p}" for n, p in zip(checkpoints, paths, strict=True))]
    for name, m in checkpoints.items():
        if hasattr(m, "decoding"):  # the token family: what its takes depend on
            mm = (
                ""
                if model is None or cfg.mm_samples < 2
                else f" (MultiModality: {cfg.seed + 1}..{cfg.seed + cfg.mm_samples})"
            )
            extra.append(
                f"- {name}: {m.model_id}; from its own start pose; seed {cfg.seed} for every item{mm}; decoding "
                f"{json.dumps(m.decoding, sort_keys=True)}"
            )
    extra.append(f"- evaluation time: {elapsed:.0f} s")
    header = pipeline.header_lines(command, str(store.path), cfg.protocol, cfg, extra)
    tables = pipeline.report_tables(results, cfg.protocol, ev_note)
    with no_replace(not overwrite):  # a report file made while this evaluation ran is kept, and the write refused
        written = report.write_report(out, tables, header)
        for r in results:
            png = report.plot_figure5(r.paper, out / f"figure5_{r.split}.png")
            written[png.name] = png
        report.atomic_write_text(
            out / "results.json",
            json.dumps({"header": header, "splits": [r.to_dict() for r in results]}, indent=1, default=str),
        )
    log(report.render_markdown(tables, header))
    log(f"wrote {out}/: " + ", ".join(sorted([*written, "results.json"])))
    return results
