"""Training the text-conditioned token generator (kinetext.models.masked) on a store and a trained tokenizer.

`train_masked(config, store, tokenizer, out_dir, encoder, threads, minutes, resume)` runs the loop:
- once per run folder, the store's training clips (and up to `val_clips` validation clips, evenly spaced) are
  tokenised whole with the tokenizer, and every sentence they carry is encoded with the frozen sentence encoder;
  both are cached in the folder (`codes.safetensors`, `text.safetensors`), keyed by the tokenizer file's sha256,
  the store's identity and the encoder's identity, and rebuilt when any of those changes;
- each step draws `batch_size` training clips uniformly, one of each clip's sentences and, for a clip longer than
  `max_tokens`, a random window of its codes, from a numpy generator seeded by (seed, step); with `train.mirror` =
  p > 0 each drawn clip is, with probability p (the same generator), its left/right mirror image
  (`motion.mirror.mirror_features`, tokenised once and cached beside the clip's own codes) paired with its sentence
  with "left" and "right" exchanged (`text.words.mirror_sentence`, encoded once and cached); the masks, the
  condition drops and the residual layers asked for come from a torch generator seeded by (seed, step) too, so
  where the data stream stands is the step alone;
- base loss: a masking ratio per clip from the cosine schedule at a uniform time, that share of the real tokens
  (at least one) masked; of those, `random_replace` get a random code and `keep_original` keep theirs (BERT's
  recipe, as MoMask uses it); cross entropy on the masked positions. Residual loss: a layer q uniform in 1..Q-1 per
  clip, cross entropy on every real position of layer q given the true layers below. The condition is dropped
  with probability `cond_drop` per clip in both. AdamW on their sum, linear warm-up then a cosine decay per step;
- every `val_every` steps: on the validation clips (first sentence each, conditional), with masks fixed once for
  the run: `val_base_loss` / `val_base_acc` (masked positions, all [MASK] as in decoding) and `val_res_loss` /
  `val_res_acc` (every layer 1..Q-1, given the true layers below); their summed loss selects `best.safetensors`;
  then `latest.safetensors` (weights, optimizer moments, torch RNG, the training state), both atomic;
- `minutes` stops the session after the step that crosses it, with `latest` saved; `resume` continues from
  `latest` and reproduces the uninterrupted run bit for bit (same machine, same threads);
- `train.log` (text) and `metrics.jsonl` (one JSON object per line); on resume, lines past the resumed step are
  dropped.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import safe_open
from safetensors.torch import save_file

from kinetext.atomic import atomic_path, atomic_write_text, remove_stale_temps
from kinetext.data.store import DatasetStore, store_identity
from kinetext.models.fileformat import CheckpointError
from kinetext.models.masked import (
    MaskedConfig,
    SentenceEncoder,
    TokenGenerator,
    file_sha256,
    load_masked_state,
    mask_ratio,
    read_masked_header,
    save_masked,
    sentence_encoder,
)
from kinetext.models.rvq import TokenizerCheckpoint, load_tokenizer
from kinetext.motion.mirror import mirror_features
from kinetext.text.words import mirror_sentence

LATEST = "latest.safetensors"
BEST = "best.safetensors"
LOG = "train.log"
METRICS = "metrics.jsonl"
CONFIG = "config.json"
CODES_CACHE = "codes.safetensors"
TEXT_CACHE = "text.safetensors"
RUN_FILES = (LATEST, BEST, LOG, METRICS, CONFIG)
VAL_SEED = 1_000_003  # the validation masks: the same at every validation of a run


@dataclass
class MaskedState:
    """Where a run stands (stored in `latest.safetensors`)."""

    step: int = 0
    best_val: float = math.inf
    best_step: int = -1
    wall_seconds: float = 0.0  # summed over sessions
    sessions: int = 0
    last_val: dict = field(default_factory=dict)


@dataclass
class MaskedResult:
    out_dir: Path
    steps: int
    best_val: float
    best_step: int
    wall_seconds: float
    finished: bool
    last_val: dict


def tokenizer_identity(path: Path, tokenizer: TokenizerCheckpoint) -> dict:
    m = tokenizer.config.model
    return {"sha256": file_sha256(path), "file": path.name, "path": str(path.resolve()), "fps": float(tokenizer.fps),
            "factor": m.factor, "codebook_size": m.codebook_size, "num_quantizers": m.num_quantizers}  # fmt: skip


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def _cached(path: Path, key: str) -> dict[str, torch.Tensor] | None:
    """The tensors of a cache file whose header `key` matches, else None (a missing or stale cache)."""
    if not path.is_file():
        return None
    try:
        with safe_open(str(path), framework="pt") as f:
            if (f.metadata() or {}).get("key") != key:
                return None
            return {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except Exception:  # an unreadable cache is rebuilt
        return None


def _write_cache(path: Path, tensors: dict[str, torch.Tensor], key: str) -> None:
    with atomic_path(path, suffix=".tmp") as tmp:
        save_file({k: v.contiguous() for k, v in tensors.items()}, tmp, metadata={"key": key})


class MaskedData:
    """Codes of the store's training and validation clips and the sentence vectors of their sentences, in memory."""

    def __init__(
        self,
        store: DatasetStore,
        tokenizer: TokenizerCheckpoint,
        tokenizer_sha: str,
        encoder: SentenceEncoder,
        config: MaskedConfig,
        cache_dir: Path,
        log: Callable[[str], None] = lambda _: None,
    ):
        tc, mc = config.train, config.model
        self.seed, self.batch_size, self.max_tokens = config.seed, tc.batch_size, mc.max_tokens
        self.num_quantizers = mc.num_quantizers
        train = [i for i in store.split("train") if tc.synthesised or not store.clips[i].synthesised]
        if not train:
            raise ValueError(f"{store.path}: no training clips")
        val = store.split("val") or store.split("test")
        if not val:
            raise ValueError(f"{store.path}: no validation (or test) clips")
        pick = np.unique(np.linspace(0, len(val) - 1, min(tc.val_clips, len(val))).round().astype(int))
        val = [val[i] for i in pick]
        self.mirror = tc.mirror
        clips = train + val
        # the mirrored training clips follow the clips in the cache (only when mirroring is on: the cache of a run
        # without it is unchanged)
        mirrored = train if self.mirror > 0 else []
        ident = store_identity(store)
        key_doc = {"tokenizer": tokenizer_sha, "store": ident, "clips": [store.clips[i].id for i in clips]}
        if mirrored:
            key_doc["mirrored"] = [store.clips[i].id for i in mirrored]
        key = _digest(key_doc)
        cache = _cached(cache_dir / CODES_CACHE, key)
        if cache is None:
            started = time.monotonic()
            feats = [store.clip_features(i) for i in clips]
            feats += [mirror_features(store.clip_features(i)) for i in mirrored]
            parts = [torch.from_numpy(tokenizer.tokenize(f)).to(torch.int16) for f in feats]
            cache = {"codes": torch.cat(parts), "lengths": torch.tensor([len(p) for p in parts])}
            _write_cache(cache_dir / CODES_CACHE, cache, key)
            log(f"tokenised {len(parts)} clips ({len(mirrored)} of them mirrored; {int(cache['lengths'].sum())} "
                f"tokens) in {time.monotonic() - started:.0f} s; cached in {CODES_CACHE}")  # fmt: skip
        lengths = cache["lengths"].tolist()
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        codes = [cache["codes"][offsets[k] : offsets[k + 1]].long() for k in range(len(clips) + len(mirrored))]
        own = {s for i in train for s in store.clips[i].sentences}
        sentences = sorted(own | {store.clips[i].sentences[0] for i in val if store.clips[i].sentences}
                           | ({mirror_sentence(s) for s in own} if mirrored else set()))  # fmt: skip
        tkey = _digest({"encoder": encoder.identity, "sentences": sentences})
        text = _cached(cache_dir / TEXT_CACHE, tkey)
        if text is None:
            started = time.monotonic()
            text = {"vectors": torch.from_numpy(np.asarray(encoder.encode(sentences), np.float32))}
            _write_cache(cache_dir / TEXT_CACHE, text, tkey)
            log(f"encoded {len(sentences)} sentences in {time.monotonic() - started:.0f} s; cached in {TEXT_CACHE}")
        self.vectors = text["vectors"]
        if self.vectors.shape != (len(sentences), encoder.dim):
            raise ValueError(f"sentence vectors have shape {tuple(self.vectors.shape)}, expected "
                             f"({len(sentences)}, {encoder.dim})")  # fmt: skip
        row = {s: k for k, s in enumerate(sentences)}
        self.train: list[tuple[torch.Tensor, list[int]]] = []
        self.train_mirrored: list[tuple[torch.Tensor, list[int]]] = []  # the same clips mirrored, in the same order
        for k, i in enumerate(train):
            rows = [row[s] for s in store.clips[i].sentences]
            if rows and len(codes[k]) >= tc.min_tokens:
                self.train.append((codes[k], rows))
                if mirrored:
                    m = codes[len(clips) + k]
                    self.train_mirrored.append((m, [row[mirror_sentence(s)] for s in store.clips[i].sentences]))
        self.skipped = len(train) - len(self.train)
        if not self.train:
            raise ValueError(f"{store.path}: no training clip has a sentence and {tc.min_tokens} tokens")
        self.val = [(codes[len(train) + k][: self.max_tokens], row[store.clips[i].sentences[0]])
                    for k, i in enumerate(val) if store.clips[i].sentences]  # fmt: skip

    def _pad(self, items: list[tuple[torch.Tensor, int]]) -> dict[str, torch.Tensor]:
        lengths = torch.tensor([len(c) for c, _ in items])
        codes = torch.zeros(len(items), int(lengths.max()), self.num_quantizers, dtype=torch.long)
        for k, (c, _) in enumerate(items):
            codes[k, : len(c)] = c
        return {"codes": codes, "lengths": lengths, "text": self.vectors[[r for _, r in items]]}

    def batch(self, step: int) -> dict[str, torch.Tensor]:
        """codes (B, T, Q) zero-padded, lengths (B,), text (B, D) for `step`: the same for the same (seed, step)."""
        rng = np.random.default_rng([self.seed, step])
        items = []
        for c in rng.integers(len(self.train), size=self.batch_size):
            codes, rows = self.train[c]
            if self.mirror > 0 and rng.random() < self.mirror:  # no draw without mirroring: the stream is unchanged
                codes, rows = self.train_mirrored[c]
            if len(codes) > self.max_tokens:
                s = int(rng.integers(len(codes) - self.max_tokens + 1))
                codes = codes[s : s + self.max_tokens]
            items.append((codes, rows[int(rng.integers(len(rows)))]))
        return self._pad(items)

    def val_batches(self) -> list[dict[str, torch.Tensor]]:
        return [self._pad(self.val[k : k + self.batch_size]) for k in range(0, len(self.val), self.batch_size)]


def _step_generator(seed: int, step: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(np.random.default_rng([seed, step, 7]).integers(2**62)))


def base_inputs(
    batch: dict, config: MaskedConfig, gen: torch.Generator, mix: bool = True
) -> tuple[torch.Tensor, torch.Tensor]:
    """(ids (B, T) with masked positions and padding, masked (B, T) bool: the positions scored). With `mix` (training)
    some masked positions get a random code or keep theirs; without (validation) every one is [MASK], as in
    decoding."""
    mc, tc = config.model, config.train
    target = batch["codes"][..., 0]
    b, t = target.shape
    real = torch.arange(t) < batch["lengths"][:, None]
    ratio = mask_ratio(torch.rand(b, generator=gen, dtype=torch.float64))
    n_masked = (batch["lengths"] * ratio).round().long().clamp_min(1)
    scores = torch.rand(b, t, generator=gen).masked_fill(~real, 2.0)  # padding sorts last
    rank = scores.argsort(dim=1, stable=True).argsort(dim=1)
    masked = rank < n_masked[:, None]
    kind = torch.rand(b, t, generator=gen)
    random_codes = torch.randint(mc.codebook_size, (b, t), generator=gen)
    if not mix:
        return torch.where(masked, mc.codebook_size, target).masked_fill(~real, mc.codebook_size + 1), masked
    ids = torch.where(masked & (kind < tc.random_replace), random_codes, target)
    ids = torch.where(masked & (kind >= tc.random_replace + tc.keep_original), mc.codebook_size, ids)
    return ids.masked_fill(~real, mc.codebook_size + 1), masked


def _ce(logits: torch.Tensor, target: torch.Tensor, where: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean cross entropy and accuracy over the positions `where`."""
    sel_logits, sel_target = logits[where], target[where]
    loss = F.cross_entropy(sel_logits, sel_target)
    acc = (sel_logits.argmax(-1) == sel_target).float().mean()
    return loss, acc


def losses(model: TokenGenerator, batch: dict, config: MaskedConfig, gen: torch.Generator):
    """The training objective on one batch: (total, parts for the log)."""
    mc = config.model
    codes, lengths, text = batch["codes"], batch["lengths"], batch["text"]
    b, t, _ = codes.shape
    ids, masked = base_inputs(batch, config, gen)
    drop = torch.rand(b, generator=gen) < mc.cond_drop
    base_loss, base_acc = _ce(model.base(ids, text, lengths, drop), codes[..., 0], masked)
    q = torch.randint(1, mc.num_quantizers, (b,), generator=gen)
    drop = torch.rand(b, generator=gen) < mc.cond_drop
    real = torch.arange(t) < lengths[:, None]
    target = codes.gather(2, q[:, None, None].expand(b, t, 1))[..., 0]
    res_loss, res_acc = _ce(model.residual(codes, q, text, lengths, drop), target, real)
    total = base_loss + res_loss
    named = (("loss", total), ("base", base_loss), ("base_acc", base_acc), ("res", res_loss), ("res_acc", res_acc))
    parts = {k: float(v.detach()) for k, v in named}
    return total, parts


@torch.no_grad()
def validate(model: TokenGenerator, data: MaskedData, config: MaskedConfig) -> dict[str, float]:
    """Conditional losses and accuracies on the validation clips (masks fixed per run by VAL_SEED)."""
    was = model.training
    model.eval()
    try:
        gen = torch.Generator().manual_seed(VAL_SEED + config.seed)
        sums = {"base": 0.0, "base_acc": 0.0, "base_n": 0, "res": 0.0, "res_acc": 0.0, "res_n": 0}
        for batch in data.val_batches():
            codes, lengths, text = batch["codes"], batch["lengths"], batch["text"]
            ids, masked = base_inputs(batch, config, gen, mix=False)
            n = int(masked.sum())
            loss, acc = _ce(model.base(ids, text, lengths), codes[..., 0], masked)
            sums["base"] += float(loss) * n
            sums["base_acc"] += float(acc) * n
            sums["base_n"] += n
            real = torch.arange(codes.shape[1]) < lengths[:, None]
            n = int(real.sum())
            for q in range(1, config.model.num_quantizers):
                loss, acc = _ce(model.residual(codes, q, text, lengths), codes[..., q], real)
                sums["res"] += float(loss) * n
                sums["res_acc"] += float(acc) * n
                sums["res_n"] += n
        out = {
            "val_base_loss": sums["base"] / sums["base_n"],
            "val_base_acc": sums["base_acc"] / sums["base_n"],
            "val_res_loss": sums["res"] / sums["res_n"],
            "val_res_acc": sums["res_acc"] / sums["res_n"],
        }
        out["val_loss"] = out["val_base_loss"] + out["val_res_loss"]
        return out
    finally:
        model.train(was)


def learning_rate(config: MaskedConfig, step: int) -> float:
    """Linear warm-up over `warmup_steps`, then a cosine from lr down to min_lr_ratio * lr at `steps`."""
    tc = config.train
    if step < tc.warmup_steps:
        return tc.lr * (step + 1) / tc.warmup_steps
    t = min(1.0, (step - tc.warmup_steps) / max(1, tc.steps - tc.warmup_steps))
    return tc.lr * (tc.min_lr_ratio + (1 - tc.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t)))


class _Log:
    """train.log (text) and metrics.jsonl, appended and flushed line by line."""

    def __init__(self, out_dir: Path, resumed_step: int | None, echo: Callable[[str], None] | None):
        self.text, self.metrics, self.echo = out_dir / LOG, out_dir / METRICS, echo
        if resumed_step is not None and self.metrics.is_file():  # drop lines a killed session wrote past `latest`
            kept = [ln for ln in self.metrics.read_text().splitlines()
                    if ln.strip() and json.loads(ln).get("step", 0) <= resumed_step]  # fmt: skip
            atomic_write_text(self.metrics, "".join(ln + "\n" for ln in kept))
        elif resumed_step is None:
            atomic_write_text(self.metrics, "")
            atomic_write_text(self.text, "")

    def line(self, message: str) -> None:
        with open(self.text, "a", encoding="utf-8") as fh:
            fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} {message}\n")
        if self.echo is not None:
            self.echo(message)

    def record(self, row: dict) -> None:
        with open(self.metrics, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")


def train_masked(
    config: MaskedConfig,
    store: str | Path | DatasetStore,
    tokenizer: str | Path,
    out_dir: str | Path,
    encoder: SentenceEncoder | None = None,
    threads: int | None = None,
    minutes: float | None = None,
    resume: bool = False,
    max_steps: int | None = None,
    echo: Callable[[str], None] | None = None,
) -> MaskedResult:
    """Train (or, with `resume`, continue) a token generator in `out_dir` on `store`'s clips as `tokenizer` (a
    tokenizer file) codes them, conditioned on `encoder` (default: the one `config.model.text` names).
    `max_steps` stops this session at that step (the schedule still ends at train.steps)."""
    if threads is not None:
        if not 1 <= threads <= 1024:
            raise ValueError(f"threads must be in 1..1024, got {threads}")
        torch.set_num_threads(threads)
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"minutes must be a positive number, got {minutes}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(out, [*RUN_FILES, CODES_CACHE, TEXT_CACHE])
    st = store if isinstance(store, DatasetStore) else DatasetStore.open(store)
    tok_path = Path(tokenizer)
    tok = load_tokenizer(tok_path)
    if abs(float(st.fps) - tok.fps) > 1e-6:
        raise ValueError(f"{st.path}: store is at {st.fps:g} fps, the tokenizer {tok_path} was trained at {tok.fps:g}")
    tok_ident = tokenizer_identity(tok_path, tok)
    if resume:
        header = read_masked_header(out / LATEST)
        config = MaskedConfig.from_dict(header["config"])
    encoder = sentence_encoder(config.model.text) if encoder is None else encoder
    if resume:
        if header["tokenizer"]["sha256"] != tok_ident["sha256"]:
            raise CheckpointError(
                f"{out / LATEST}: was trained with another tokenizer than {tok_path} (sha256 differs)"
            )
        if header["text_encoder"]["identity"] != encoder.identity:
            raise CheckpointError(
                f"{out / LATEST}: was trained with text encoder {header['text_encoder']['identity'][:60]!r}, not "
                f"{encoder.identity[:60]!r}"
            )
        trained_on = (header.get("training") or {}).get("store") or {}
        here = store_identity(st)
        for key in ("index_sha256", "stats_sha256"):
            if trained_on.get(key) and here[key] and trained_on[key] != here[key]:
                raise CheckpointError(
                    f"{out / LATEST}: was trained on another store than {st.path} ({key.split('_')[0]}.json/.npz "
                    "differs)"
                )
    tm = tok.config.model
    config.fit(tm.codebook_size, tm.num_quantizers, tm.factor, encoder.dim)
    tc = config.train
    log = _Log(out, None, echo) if not resume else None
    pre_log: list[str] = []
    data = MaskedData(st, tok, tok_ident["sha256"], encoder, config, out, (log.line if log else pre_log.append))
    torch.manual_seed(config.seed)
    model = TokenGenerator(config.model)
    optimizer = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    state = MaskedState()
    if resume:
        raw = load_masked_state(out / LATEST, model, optimizer)
        state = MaskedState(**{k: raw[k] for k in asdict(state) if k in raw})
        log = _Log(out, state.step, echo)
        for line in pre_log:
            log.line(line)
    else:
        atomic_write_text(out / CONFIG, json.dumps(config.to_dict(), indent=2) + "\n")
    assert log is not None
    state.sessions += 1
    text_ident = {"identity": encoder.identity, "dim": encoder.dim}
    n_params = sum(p.numel() for p in model.parameters())
    log.line(
        f"session {state.sessions}: {'resumed at' if resume else 'started at'} step {state.step}/{tc.steps}; preset "
        f"{config.preset}, {n_params:,} parameters, {len(data.train)} training clips ({data.skipped} left out), "
        f"{len(data.val)} validation clips, {torch.get_num_threads()} thread(s); store {st.path}; tokenizer "
        f"{tok_path} ({tok_ident['sha256'][:12]}); text {encoder.identity}"
    )
    ident = store_identity(st)

    def save(name: str, with_state: bool) -> None:
        summary = {"steps": state.step, "best_step": state.best_step, "best_val": state.best_val,
                   "last_val": state.last_val, "wall_seconds": round(state.wall_seconds, 1),
                   "store": ident}  # fmt: skip
        save_masked(out / name, model, config, tok_ident, text_ident, summary,
                    asdict(state) if with_state else None, optimizer if with_state else None)  # fmt: skip

    start = time.monotonic()
    base_wall = state.wall_seconds
    model.train()
    stop_at = tc.steps if max_steps is None else min(tc.steps, max_steps)
    while state.step < stop_at:
        lr = learning_rate(config, state.step)
        for g in optimizer.param_groups:
            g["lr"] = lr
        total, parts = losses(model, data.batch(state.step), config, _step_generator(config.seed, state.step))
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        if tc.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
        optimizer.step()
        state.step += 1
        session_wall = time.monotonic() - start
        state.wall_seconds = base_wall + session_wall
        if not all(math.isfinite(v) for v in parts.values()):
            raise FloatingPointError(f"step {state.step}: the loss is not finite ({parts}); lower train.lr")
        if state.step % tc.log_every == 0 or state.step == 1:
            log.record({"step": state.step, "lr": lr, **{k: round(v, 5) for k, v in parts.items()},
                        "seconds": round(state.wall_seconds, 1)})  # fmt: skip
            log.line(
                f"step {state.step}: loss {parts['loss']:.4f} base {parts['base']:.4f} (acc {parts['base_acc']:.3f})"
                f" residual {parts['res']:.4f} (acc {parts['res_acc']:.3f}) lr {lr:.2e} ({state.wall_seconds:.0f} s)"
            )
        out_of_time = minutes is not None and session_wall >= minutes * 60
        if state.step % tc.val_every == 0 or state.step == stop_at or out_of_time:
            val = validate(model, data, config)
            state.last_val = {k: round(v, 6) for k, v in val.items()}
            improved = val["val_loss"] < state.best_val
            if improved:
                state.best_val, state.best_step = val["val_loss"], state.step
                save(BEST, with_state=False)
            state.wall_seconds = base_wall + time.monotonic() - start  # validation time counts too
            save(LATEST, with_state=True)
            log.record(
                {"step": state.step, **state.last_val, "best": improved, "seconds": round(state.wall_seconds, 1)}
            )
            log.line(
                f"validation at step {state.step}: base loss {val['val_base_loss']:.4f} acc {val['val_base_acc']:.3f},"
                f" residual loss {val['val_res_loss']:.4f} acc {val['val_res_acc']:.3f}{' (best)' if improved else ''}"
                "; latest saved"
            )
        if out_of_time:
            log.line(f"stopped after {minutes:g} minutes at step {state.step}; continue with --resume")
            break
    finished = state.step >= tc.steps
    if finished:
        log.line(f"finished: {state.step} steps, best val_loss {state.best_val:.4f} at step {state.best_step}, "
                 f"{state.wall_seconds / 60:.1f} min of wall time in {state.sessions} session(s)")  # fmt: skip
    return MaskedResult(out, state.step, state.best_val, state.best_step, state.wall_seconds, finished, state.last_val)
