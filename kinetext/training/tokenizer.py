"""Training the motion tokenizer (kinetext.models.rvq) on a store, resumably; and measuring its reconstructions.

`train_tokenizer(config, store, out_dir, threads, minutes, resume)` runs the loop:
- each step draws `batch_size` training clips uniformly and a random `window`-frame crop of each (a clip shorter
  than the window whole, padded with copies of its last frame that the loss leaves out; clips under `min_frames`
  are left out), from a numpy generator seeded by (seed, step), so where the data stream stands is the step alone;
  with `mirror` = p > 0 each drawn clip is, with probability p (the same generator), its left/right mirror image
  (`motion.mirror.mirror_features`);
- loss = smooth-l1(reconstruction) + lambda_vel * smooth-l1(frame-to-frame differences) + commitment * |z - q|^2,
  the first two averaged over the channels with weight `arm_weight` on the elbows' and wrists' (`channel_weights`),
  on features normalised with the store's statistics, + lambda_traj * smooth-l1 of the root's path integrated
  over the crop from the trajectory channels (root x/z and a point 1 m ahead of it, in units of traj_scale_mm):
  without it the small errors of the velocity channels add up over a clip; AdamW, linear warm-up then a cosine
  decay per step;
- every `val_every` steps: validation on up to `val_clips` validation clips, each encoded and decoded whole with
  every quantizer layer: `val_rec` (mean absolute error of the normalised features, the selection criterion) and
  `val_mpjpe_mm` (global joint positions, the store's way); `best.safetensors` when `val_rec` improves, then
  `latest.safetensors` (weights, codebooks, optimizer moments, torch RNG, the training state), both atomic;
- `minutes` (wall time of this session) stops it after the step that crosses it, with `latest` saved; `resume`
  continues from `latest` and reproduces the uninterrupted run bit for bit (same machine, same threads);
- `train.log` (text) and `metrics.jsonl` (one JSON object per log line) are written as it runs; on resume, lines
  past the resumed step are dropped.

`reconstruction_report(checkpoint, store, split)` decodes every clip of a split whole and reports the MPJPE in mm
(global positions: `from_features` of the decoded features from the clip's own start, `initial_state`, as
evaluation does; and root-relative), per source, and for the single jump and kick clips the root rise and ankle
height (`kinetext.data.corpus.measure`) of the decoded clips beside the captured ones.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from kinetext.atomic import atomic_write_text, remove_stale_temps
from kinetext.data.store import DatasetStore
from kinetext.models.rvq import (
    RVQVAE,
    TokenizerCheckpoint,
    TokenizerConfig,
    load_tokenizer,
    load_tokenizer_state,
    save_tokenizer,
)
from kinetext.motion.mirror import mirror_features
from kinetext.motion.representation import FEATURE_DIM, LOCAL_JOINTS, from_features, initial_state
from kinetext.skeleton import JOINT_INDEX

LATEST = "latest.safetensors"
BEST = "best.safetensors"
LOG = "train.log"
METRICS = "metrics.jsonl"
RUN_FILES = (LATEST, BEST, LOG, METRICS, "config.json")


@dataclass
class TokenizerState:
    """Where a run stands (stored in `latest.safetensors`)."""

    step: int = 0
    best_val: float = math.inf
    best_step: int = -1
    wall_seconds: float = 0.0  # summed over sessions
    sessions: int = 0
    last_val: dict = field(default_factory=dict)


@dataclass
class TokenizerResult:
    out_dir: Path
    steps: int
    best_val: float
    best_step: int
    wall_seconds: float
    finished: bool  # the schedule's last step was reached


class TokenizerData:
    """The store's clips, normalised, in memory: training crops by step, whole validation clips."""

    def __init__(self, store: DatasetStore, config: TokenizerConfig):
        tc = config.train
        self.store = store
        self.mean = np.asarray(store.stats.mean, np.float32)
        self.std = np.asarray(store.stats.std, np.float32)
        train = [i for i in store.split("train") if tc.synthesised or not store.clips[i].synthesised]
        if not train:
            raise ValueError(f"{store.path}: no training clips")
        long_enough = [i for i in train if store.clips[i].frames >= tc.min_frames]
        self.train = [store.normalise(store.clip_features(i)) for i in long_enough]
        self.mirror = tc.mirror
        self.train_mirrored = (
            [store.normalise(mirror_features(store.clip_features(i))) for i in long_enough] if tc.mirror else []
        )
        self.skipped_short = len(train) - len(self.train)
        if not self.train:
            longest = max(store.clips[i].frames for i in train)
            raise ValueError(
                f"{store.path}: no training clip has train.min_frames = {tc.min_frames} frames (longest: {longest})"
            )
        val = store.split("val") or store.split("test")
        if not val:
            raise ValueError(f"{store.path}: no validation (or test) clips")
        pick = np.unique(np.linspace(0, len(val) - 1, min(tc.val_clips, len(val))).round().astype(int))
        self.val_indices = [val[i] for i in pick]
        self.seed = config.seed
        self.window = tc.window
        self.batch_size = tc.batch_size

    def batch(self, step: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(batch_size, window, 64) normalised crops for `step` and their (batch_size, window) mask of real
        frames (False on the padding of a short clip): the same for the same (seed, step)."""
        rng = np.random.default_rng([self.seed, step])
        clips = rng.integers(len(self.train), size=self.batch_size)
        out = np.empty((self.batch_size, self.window, self.train[0].shape[1]), np.float32)
        mask = np.ones((self.batch_size, self.window), bool)
        flips = rng.random(self.batch_size) < self.mirror if self.mirror > 0 else np.zeros(self.batch_size, bool)
        for k, c in enumerate(clips):
            f = self.train_mirrored[c] if flips[k] else self.train[c]
            if len(f) >= self.window:
                s = int(rng.integers(len(f) - self.window + 1))
                out[k] = f[s : s + self.window]
            else:
                out[k, : len(f)] = f
                out[k, len(f) :] = f[-1]
                mask[k, len(f) :] = False
        return torch.from_numpy(out), torch.from_numpy(mask)


def learning_rate(config: TokenizerConfig, step: int) -> float:
    """Linear warm-up over `warmup_steps`, then a cosine from lr down to min_lr_ratio * lr at `steps`."""
    tc = config.train
    if step < tc.warmup_steps:
        return tc.lr * (step + 1) / tc.warmup_steps
    span = max(1, tc.steps - tc.warmup_steps)
    t = min(1.0, (step - tc.warmup_steps) / span)
    return tc.lr * (tc.min_lr_ratio + (1 - tc.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t)))


ARM_JOINTS = tuple(JOINT_INDEX[n] for n in ("LE", "LW", "RE", "RW"))


def channel_weights(arm_weight: float) -> torch.Tensor:
    """(64,) loss weights: `arm_weight` on the elbows' and wrists' local xyz, 1 elsewhere, scaled to mean 1."""
    w = torch.ones(FEATURE_DIM)
    for j in ARM_JOINTS:  # joint j's xyz are channels LOCAL_JOINTS.start + 3 (j - 1) ...
        a = LOCAL_JOINTS.start + 3 * (j - 1)
        w[a : a + 3] = arm_weight
    return w / w.mean()


def _masked(
    pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, beta: float, weights: torch.Tensor | None = None
) -> torch.Tensor:
    err = F.smooth_l1_loss(pred, target, beta=beta, reduction="none")
    err = err.mean(-1) if weights is None else (err * weights).mean(-1)
    return (err * mask).sum() / mask.sum().clamp_min(1)


def root_path(trajectory: torch.Tensor, ahead_mm: float = 1000.0) -> torch.Tensor:
    """Raw trajectory channels (B, T, 3) (local x/z velocity in mm per frame, heading change in rad per frame, each
    for the step t -> t+1) -> (B, T, 4): the root's x/z and those of a point `ahead_mm` in front of it, integrated
    from the origin facing +z, as `kinetext.motion.representation.trajectory` integrates them."""
    b, t, _ = trajectory.shape
    zero = trajectory.new_zeros(b, 1)
    heading = torch.cat([zero, torch.cumsum(trajectory[:, :-1, 2], dim=1)], dim=1)
    c, s = torch.cos(heading), torch.sin(heading)
    vx, vz = trajectory[..., 0], trajectory[..., 1]
    step_x, step_z = c * vx + s * vz, -s * vx + c * vz  # the local velocity turned by the heading (rotate about y)
    x = torch.cat([zero, torch.cumsum(step_x[:, :-1], dim=1)], dim=1)
    z = torch.cat([zero, torch.cumsum(step_z[:, :-1], dim=1)], dim=1)
    return torch.stack([x, z, x + ahead_mm * s, z + ahead_mm * c], dim=-1)


def losses(
    model: RVQVAE,
    batch: torch.Tensor,
    mask: torch.Tensor,
    config: TokenizerConfig,
    stats: tuple[torch.Tensor, torch.Tensor] | None = None,
):
    """The training objective on one batch (`mask`: real frames; `stats`: the store's (mean, std) (64,), needed
    for the trajectory term): (total, parts for the log, the forward's output)."""
    tc = config.train
    out = model(batch)
    m = mask.to(batch.dtype)
    w = None if tc.arm_weight == 1.0 else channel_weights(tc.arm_weight).to(batch.dtype)
    rec = _masked(out.features, batch, m, tc.smooth_l1_beta, w)
    vel = _masked(out.features.diff(dim=1), batch.diff(dim=1), m[:, 1:] * m[:, :-1], tc.smooth_l1_beta, w)
    traj = batch.new_zeros(())
    if tc.lambda_traj > 0:
        if stats is None:
            raise ValueError("the trajectory term (train.lambda_traj > 0) needs the store's statistics")
        mean, std = stats[0][61:64], stats[1][61:64]
        pred = root_path(out.features[..., 61:64] * std + mean) / tc.traj_scale_mm
        true = root_path(batch[..., 61:64] * std + mean) / tc.traj_scale_mm
        traj = _masked(pred, true, m, 1.0)
    total = rec + tc.lambda_vel * vel + tc.commitment * out.commitment + tc.lambda_traj * traj
    named = (("loss", total), ("rec", rec), ("vel", vel), ("commit", out.commitment), ("traj", traj))
    parts = {k: float(v.detach()) for k, v in named}
    return total, parts, out


@torch.no_grad()
def reconstruct(model: RVQVAE, features: Sequence[np.ndarray], n_layers: int | None = None) -> list[np.ndarray]:
    """Normalised clips (T, 64), each encoded and decoded whole -> normalised reconstructions (T, 64)."""
    was = model.training
    model.eval()
    try:
        out = []
        for f in features:
            x = torch.from_numpy(np.ascontiguousarray(f, dtype=np.float32))[None]
            out.append(model.decode(model.encode(x, n_layers), len(f))[0].numpy())
        return out
    finally:
        model.train(was)


def _mpjpe(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1).mean())


def validate(model: RVQVAE, data: TokenizerData) -> dict[str, float]:
    """`val_rec`: mean |error| of the normalised features; `val_mpjpe_mm`: mean joint error of global positions
    (frame-weighted). Both sides from the default start: MPJPE does not depend on the start, as it moves both alike."""
    store = data.store
    clips = [store.normalise(store.clip_features(i)) for i in data.val_indices]
    rec = reconstruct(model, clips)
    abs_err = sum(float(np.abs(r - c).sum()) for r, c in zip(rec, clips, strict=True))
    frames = sum(len(c) for c in clips)
    err_mm = 0.0
    for r, c in zip(rec, clips, strict=True):
        gt = from_features(c * data.std + data.mean)
        err_mm += _mpjpe(from_features(r * data.std + data.mean), gt) * len(c)
    return {"val_rec": abs_err / (frames * clips[0].shape[1]), "val_mpjpe_mm": err_mm / frames}


def store_identity(store: DatasetStore) -> dict:
    import hashlib

    digest = {}
    for name in ("index.json", "stats.npz"):
        p = Path(store.path) / name
        digest[name.split(".")[0] + "_sha256"] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
    return {"path": str(store.path), "fps": float(store.fps), "clips": len(store.clips),
            "frames": int(len(store.features)), **digest}  # fmt: skip


class _Log:
    """train.log (text) and metrics.jsonl, appended and flushed line by line."""

    def __init__(self, out_dir: Path, resumed_step: int | None, echo: Callable[[str], None] | None):
        self.text = out_dir / LOG
        self.metrics = out_dir / METRICS
        self.echo = echo
        if resumed_step is not None and self.metrics.is_file():  # drop lines a killed session wrote past `latest`
            kept = [ln for ln in self.metrics.read_text().splitlines() if ln.strip() and
                    json.loads(ln).get("step", 0) <= resumed_step]  # fmt: skip
            atomic_write_text(self.metrics, "".join(ln + "\n" for ln in kept))
        elif resumed_step is None:
            atomic_write_text(self.metrics, "")
            atomic_write_text(self.text, "")

    def line(self, message: str) -> None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
        with open(self.text, "a", encoding="utf-8") as fh:
            fh.write(f"{stamp} {message}\n")
        if self.echo is not None:
            self.echo(message)

    def record(self, row: dict) -> None:
        with open(self.metrics, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")


def train_tokenizer(
    config: TokenizerConfig,
    store: str | Path | DatasetStore,
    out_dir: str | Path,
    threads: int | None = None,
    minutes: float | None = None,
    resume: bool = False,
    max_steps: int | None = None,
    echo: Callable[[str], None] | None = None,
) -> TokenizerResult:
    """Train (or, with `resume`, continue) a tokenizer in `out_dir`. `max_steps` stops this session at that step
    (the schedule still ends at config.train.steps); `minutes` after that much wall time of this session."""
    if threads is not None:
        if not 1 <= threads <= 1024:
            raise ValueError(f"threads must be in 1..1024, got {threads}")
        torch.set_num_threads(threads)
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"minutes must be a positive number, got {minutes}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(out, [LATEST, BEST, METRICS, LOG, "config.json"])
    st = store if isinstance(store, DatasetStore) else DatasetStore.open(store)
    if resume:
        from kinetext.models.rvq import read_tokenizer_header

        config = TokenizerConfig.from_dict(read_tokenizer_header(out / LATEST)["config"])
    config.validate()
    data = TokenizerData(st, config)
    torch.manual_seed(config.seed)
    model = RVQVAE(config.model)
    tc = config.train
    optimizer = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    state = TokenizerState()
    if resume:
        raw = load_tokenizer_state(out / LATEST, model, optimizer)
        state = TokenizerState(**{k: raw[k] for k in asdict(state) if k in raw})
    log = _Log(out, state.step if resume else None, echo)
    if not resume:
        atomic_write_text(out / "config.json", json.dumps(config.to_dict(), indent=2) + "\n")
    state.sessions += 1
    ident = store_identity(st)
    n_params = sum(p.numel() for p in model.parameters())
    log.line(
        f"session {state.sessions}: {'resumed at' if resume else 'started at'} step {state.step}/{tc.steps}; preset "
        f"{config.preset}, {n_params:,} parameters, {len(data.train)} training clips ({data.skipped_short} shorter "
        f"than {tc.min_frames} frames left out), {len(data.val_indices)} validation clips, {torch.get_num_threads()} "
        f"thread(s); store {st.path}"
    )

    def save(name: str, with_state: bool) -> None:
        summary = {"steps": state.step, "best_step": state.best_step, "best_val": state.best_val,
                   "wall_seconds": round(state.wall_seconds, 1), "store": ident}  # fmt: skip
        save_tokenizer(out / name, model, config, data.mean, data.std, st.fps, ident, summary,
                       asdict(state) if with_state else None, optimizer if with_state else None)  # fmt: skip

    stats = (torch.from_numpy(data.mean), torch.from_numpy(data.std))
    start = time.monotonic()
    base_wall = state.wall_seconds
    session_wall = 0.0
    model.train()
    stop_at = tc.steps if max_steps is None else min(tc.steps, max_steps)
    while state.step < stop_at:
        lr = learning_rate(config, state.step)
        for g in optimizer.param_groups:
            g["lr"] = lr
        total, parts, fwd = losses(model, *data.batch(state.step), config, stats)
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
            row = {"step": state.step, "lr": lr, **{k: round(v, 5) for k, v in parts.items()},
                   "layers": fwd.n_layers, "perplexity": [round(p, 1) for p in fwd.perplexity], "reset": fwd.reset,
                   "seconds": round(state.wall_seconds, 1)}  # fmt: skip
            log.record(row)
            log.line(
                f"step {state.step}: loss {parts['loss']:.4f} rec {parts['rec']:.4f} vel {parts['vel']:.4f} traj "
                f"{parts['traj']:.4f} commit {parts['commit']:.4f} layers {fwd.n_layers} perplexity "
                f"{[round(p) for p in fwd.perplexity]} reset {fwd.reset} lr {lr:.2e} ({state.wall_seconds:.0f} s)"
            )
        out_of_time = minutes is not None and session_wall >= minutes * 60
        if state.step % tc.val_every == 0 or state.step == tc.steps or state.step == stop_at or out_of_time:
            val = validate(model, data)
            state.last_val = {k: round(v, 6) for k, v in val.items()}
            improved = val["val_rec"] < state.best_val
            if improved:
                state.best_val, state.best_step = val["val_rec"], state.step
                save(BEST, with_state=False)
            save(LATEST, with_state=True)
            log.record(
                {"step": state.step, **state.last_val, "best": improved, "seconds": round(state.wall_seconds, 1)}
            )
            log.line(
                f"validation at step {state.step}: val_rec {val['val_rec']:.4f}, MPJPE {val['val_mpjpe_mm']:.1f} mm"
                f"{' (best)' if improved else ''}; latest saved"
            )
            session_wall = time.monotonic() - start  # validation time counts too
            state.wall_seconds = base_wall + session_wall
        if out_of_time:
            log.line(f"stopped after {minutes:g} minutes at step {state.step}; continue with --resume")
            break
    finished = state.step >= tc.steps
    if finished:
        log.line(f"finished: {state.step} steps, best val_rec {state.best_val:.4f} at step {state.best_step}, "
                 f"{state.wall_seconds / 60:.1f} min of wall time in {state.sessions} session(s)")  # fmt: skip
    return TokenizerResult(out, state.step, state.best_val, state.best_step, state.wall_seconds, finished)


# ---- measuring the reconstructions -------------------------------------------------------------------------------

EVENT_QUANTITIES = {"jump": "root_rise_mm", "kick": "foot_lift_mm"}


def reconstruction_report(
    checkpoint: TokenizerCheckpoint | str | Path,
    store: str | Path | DatasetStore,
    split: str = "test",
    n_layers: int | None = None,
) -> dict:
    """Decode every clip of `split` whole; MPJPE (mm, frame-weighted) overall and per source, and for single jump
    and kick clips the captured and decoded `root_rise_mm` / `foot_lift_mm` (medians, and the median per-clip
    ratio decoded / captured)."""
    from kinetext.data.corpus.measure import measure

    ckpt = checkpoint if isinstance(checkpoint, TokenizerCheckpoint) else load_tokenizer(checkpoint)
    st = store if isinstance(store, DatasetStore) else DatasetStore.open(store)
    if abs(float(st.fps) - ckpt.fps) > 1e-6:
        raise ValueError(f"{st.path}: store is at {st.fps:g} fps, the tokenizer was trained at {ckpt.fps:g} fps")
    indices = st.split(split)
    if not indices:
        raise ValueError(f"{st.path}: split {split!r} has no clips")
    raw = [np.asarray(st.clip_features(i), np.float32) for i in indices]
    norm = [((f - ckpt.mean) / ckpt.std).astype(np.float32) for f in raw]
    rec = reconstruct(ckpt.model, norm, n_layers)
    per_source: dict[str, list[float]] = {}
    sums = {"global": 0.0, "root_relative": 0.0, "frames": 0}
    events: dict[str, list[tuple[float, float]]] = {a: [] for a in EVENT_QUANTITIES}
    for i, r in zip(indices, rec, strict=True):
        rec_c = st.clips[i]
        gt = np.asarray(st.clip_positions(i), np.float64)
        xz, heading = initial_state(gt)
        dec = from_features(r * ckpt.std + ckpt.mean, xz, heading).astype(np.float64)
        err = _mpjpe(dec, gt)
        rel = _mpjpe(dec - dec[:, :1], gt - gt[:, :1])
        n = len(gt)
        sums["global"] += err * n
        sums["root_relative"] += rel * n
        sums["frames"] += n
        src = per_source.setdefault(rec_c.source or st.source, [0.0, 0.0, 0])
        src[0] += err * n
        src[1] += rel * n
        src[2] += n
        action = rec_c.labels.get("content") if isinstance(rec_c.labels, dict) else None
        if action in EVENT_QUANTITIES and rec_c.kind == "single" and not rec_c.synthesised:
            q = EVENT_QUANTITIES[action]
            events[action].append((getattr(measure(gt, st.fps), q), getattr(measure(dec, st.fps), q)))
    frames = max(1, sums["frames"])
    report = {
        "split": split,
        "clips": len(indices),
        "frames": sums["frames"],
        "layers": ckpt.config.model.num_quantizers if n_layers is None else n_layers,
        "mpjpe_mm": round(sums["global"] / frames, 2),
        "mpjpe_root_relative_mm": round(sums["root_relative"] / frames, 2),
        "per_source": {s: {"frames": v[2], "mpjpe_mm": round(v[0] / max(1, v[2]), 2),
                           "mpjpe_root_relative_mm": round(v[1] / max(1, v[2]), 2)} for s, v in per_source.items()},
        "events": {},
    }  # fmt: skip
    for action, pairs in events.items():
        if not pairs:
            continue
        cap = np.array([p[0] for p in pairs])
        dec = np.array([p[1] for p in pairs])
        ok = cap > 1e-6
        report["events"][action] = {
            "quantity": EVENT_QUANTITIES[action],
            "clips": len(pairs),
            "captured_median": round(float(np.median(cap)), 1),
            "decoded_median": round(float(np.median(dec)), 1),
            "ratio_of_medians": round(float(np.median(dec) / max(np.median(cap), 1e-9)), 3),
            "median_clip_ratio": round(float(np.median(dec[ok] / cap[ok])), 3) if ok.any() else None,
        }
    return report
