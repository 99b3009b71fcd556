"""The one training loop for every model kind, on 1 or N processes (DistributedDataParallel when N > 1).

Each iteration runs the model once (`forward(batch) -> losses`), then one backward pass of "total" + "disc":
the model builds "disc" from the *detached* fake, and "total"'s adversarial term through D with D's parameters
excluded from autograd, so this single backward gives the generator exactly the gradient of its objective and D
exactly the gradient of lambda_G * L_D; both are stepped in the same iteration (no second generator pass).
Per epoch: exponential learning-rate decay, validation loss (L_R, i.e. "rec"), early stopping with patience,
`best.safetensors` when the validation loss improves, `latest.safetensors` (resumable) atomically every epoch.
Logs: a tqdm bar with running losses, TensorBoard under RUN_DIR/tb, RUN_DIR/metrics.csv.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from kinetext.atomic import atomic_write_text, remove_stale_temps
from kinetext.config import OptimConfig, TrainConfig
from kinetext.data.batches import BatchSampler, PairDataset
from kinetext.data.store import store_identity, training_vocabulary
from kinetext.models.base import MotionTextModel
from kinetext.models.bundle import (
    DEFAULT_FPS,
    Body,
    InitialPose,
    LengthPart,
    ModelBundle,
    Normalisation,
    TextEncoderSpec,
    TrainingSummary,
    Vocabulary,
    load_training_state,
    read_header,
    save_bundle,
    update_training_summary,
)
from kinetext.models.registry import build_model
from kinetext.text.cache import WordFeatures, text_features
from kinetext.training import distributed
from kinetext.training.body import training_body

LOSS_KEYS = (
    "total", "rec", "rec_pose", "rec_text", "embed", "manifold", "velocity", "g_loss", "d_loss", "start", "traj",
    "extremes", "window_extremes",
)  # fmt: skip
CSV_FIELDS = ("epoch", "step", "phase", "stage", "lr", "seconds", *LOSS_KEYS)


def make_optimizer(model: MotionTextModel, cfg: OptimConfig) -> torch.optim.Adam:
    """Adam over two parameter groups (generator, discriminator), as the trainer steps them. `fused=True`: one
    kernel over all tensors instead of ~10 elementwise passes per tensor, the same update up to rounding
    (`benchmarks/bench_train.py --reference` times a step with foreach Adam; docs/benchmarks.md, "Training step")."""
    groups = [{"params": model.generator_parameters(), "name": "generator"}]
    disc = model.discriminator_parameters()
    if disc:
        groups.append({"params": disc, "name": "discriminator"})
    device = next(model.parameters()).device
    return torch.optim.Adam(
        groups, lr=cfg.lr, betas=tuple(cfg.adam_betas), weight_decay=cfg.weight_decay,
        fused=device.type in ("cpu", "cuda"),
    )  # fmt: skip


@dataclass
class TrainResult:
    out_dir: Path
    epochs_run: int
    steps: int
    best_val: float
    best_epoch: int
    stopped_early: bool
    history: list[dict] = field(default_factory=list)


@dataclass
class TrainState:
    """Where a run stands: what `latest.safetensors` stores as "training_state" (besides the scheduler and
    optimiser groups) and a resumed run continues from. `batch` counts the batches done in epoch `epoch`;
    `bad_epochs` the epochs without improvement of the best validation L_R (`best_val`, at `best_epoch`)."""

    epoch: int = 0
    batch: int = 0
    step: int = 0
    best_val: float = math.inf
    best_epoch: int = -1
    bad_epochs: int = 0
    history: list[dict] = field(default_factory=list)
    stopped_early: bool = False
    wall_seconds: float = 0.0  # summed over the sessions of a resumed run
    best_val_losses: dict[str, float] = field(default_factory=dict)
    extra: dict = field(default_factory=dict)  # keys a checkpoint holds that this version does not know: kept

    def to_dict(self) -> dict:
        """The checkpoint's JSON form (keys in this order, then `extra`'s)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        return {**d, **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> TrainState:
        known = {f.name for f in fields(cls)} - {"extra"}
        return cls(**{k: v for k, v in d.items() if k in known}, extra={k: v for k, v in d.items() if k not in known})

    def restart_early_stopping(self) -> None:
        self.best_val, self.best_epoch, self.bad_epochs = math.inf, -1, 0


@dataclass
class _Session:
    """What one call of `Trainer.fit` holds besides the run's state: its limits, logs and clock."""

    max_steps: int | None
    epochs: int
    csv: _CsvLog
    tb: object | None  # a torch.utils.tensorboard SummaryWriter on the main process
    started: float  # time.time() when this call began
    wall_before: float  # wall time of the run's earlier sessions

    def step_limit_reached(self, state: TrainState) -> bool:
        return self.max_steps is not None and state.step >= self.max_steps

    def wall_seconds(self) -> float:
        return round(self.wall_before + time.time() - self.started, 1)


STANDING_SPEED_MM_S = 60.0  # a first frame whose root moves slower than this over the ground counts as standing


def choose_initial_pose(
    first_frames: np.ndarray, method: str, raw_first_frames: np.ndarray | None = None, fps: float = 12.5
) -> np.ndarray:
    """The documented default start pose (normalised): the medoid first frame of the training clips (a real pose,
    the one nearest to all others in the mean-squared sense) or their mean. `standing_medoid_first_frame` takes the
    medoid of the first frames whose root ground speed (raw features 61, 62, mm per frame) is below
    STANDING_SPEED_MM_S: a user who gives no start pose expects a character standing still, and on Bandai more than
    half the clips start mid-walk, so the plain medoid starts at 0.44 m/s and every action drifts forward."""
    f = np.asarray(first_frames, dtype=np.float64)
    if method == "standing_medoid_first_frame":
        if raw_first_frames is None:
            raise ValueError("standing_medoid_first_frame needs the raw (de-normalised) first frames")
        raw = np.asarray(raw_first_frames, dtype=np.float64)
        standing = np.hypot(raw[:, 61], raw[:, 62]) * fps < STANDING_SPEED_MM_S
        if standing.any():
            f = f[standing]
        method = "medoid_first_frame"
    if method == "mean_first_frame":
        return f.mean(0).astype(np.float32)
    if method == "medoid_first_frame":
        d = ((f[:, None, :] - f[None, :, :]) ** 2).sum(-1) if len(f) <= 4000 else None
        if d is None:  # large sets: distance to the mean is a close proxy
            return f[np.argmin(((f - f.mean(0)) ** 2).sum(-1))].astype(np.float32)
        return f[np.argmin(d.sum(1))].astype(np.float32)
    raise ValueError(f"unknown initial pose method {method!r}")


LENGTH_FIT_MAX_PAIRS = 4000  # SVD cost vs LOO log-RMSE on Bandai: 0.316 (1,000), 0.282 (4,000), 0.277 (6,672)


def fit_length(train: PairDataset, fps: float | None, seed: int = 0, cap: int | None = None) -> dict | None:
    """The length model (kinetext.models.length) on the training (sentence, clip frames) pairs, if that module
    is present; at most LENGTH_FIT_MAX_PAIRS pairs, a seeded random subset beyond that. With `cap` a clip's
    frames count as at most `cap`: in "whole" mode the decoder is trained on crops of data.max_frames, so a
    longer target asks it for a length it never produced (CMU trials run to 77 s; docs/model.md "Bandai + CMU")."""
    try:
        from kinetext.models.length import fit_length_model, pool_words
    except ImportError:
        return None
    pairs = sorted({(si, it.clip) for it in train.items for si in it.sentences})
    if len(pairs) > LENGTH_FIT_MAX_PAIRS:
        keep = np.random.default_rng([seed, 11]).choice(len(pairs), LENGTH_FIT_MAX_PAIRS, replace=False)
        pairs = [pairs[i] for i in sorted(keep)]
    words = [train.words[si] for si, _ in pairs]
    frames = np.array([train.store.clips[c].frames for _, c in pairs])
    if cap is not None:
        frames = np.minimum(frames, cap)
    if not words:
        return None
    return fit_length_model(pool_words(words), frames, fps=fps).to_dict()


def length_cap(config: TrainConfig) -> int | None:
    """The most frames a training clip counts for in the length model: the longest sequence the decoder is
    trained on ("whole" mode's crop, data.max_frames); none in "window" mode."""
    return config.data.max_frames if config.data.mode == "whole" else None


def _stage(config: TrainConfig, epoch: int) -> str:
    if config.pose_stage_epochs <= 0:
        return "joint"
    return "pose" if epoch < config.pose_stage_epochs else "text"


MAX_METRICS_BYTES = 256 * 2**20  # a row per epoch and phase: a million epochs' log is ~100 MB


class _CsvLog:
    def __init__(self, path: Path, enabled: bool):
        self.path, self.enabled = path, enabled
        self.fields: tuple[str, ...] = CSV_FIELDS
        if enabled and not path.exists():
            with open(path, "w", newline="") as fh:
                csv.DictWriter(fh, CSV_FIELDS).writeheader()
        elif enabled:  # a resumed run keeps the columns its file has (one written before a loss key was added)
            try:
                self.fields = tuple(next(csv.reader(io.StringIO(self._text(), newline="")), None) or CSV_FIELDS)
            except csv.Error as e:
                raise ValueError(f"{path}: not a readable CSV file ({e})") from None

    def _text(self) -> str:
        """metrics.csv, bounded and a regular file only (a FIFO would hang the resume, /dev/zero never end)."""
        from kinetext.io.textfile import read_utf8

        return read_utf8(self.path, "metrics file", MAX_METRICS_BYTES)

    def drop_after(self, step: int) -> None:
        """Keep only the rows up to optimiser step `step` (rewritten atomically)."""
        if not (self.enabled and self.path.exists()):
            return
        try:
            rows = list(csv.DictReader(io.StringIO(self._text(), newline="")))
        except csv.Error as e:
            raise ValueError(f"{self.path}: not a readable CSV file ({e})") from None
        keep = [r for r in rows if _int_or_none(r.get("step")) is not None and int(r["step"]) <= step]
        if len(keep) == len(rows):
            return
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, self.fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(keep)
        atomic_write_text(self.path, buf.getvalue())

    def write(self, row: dict) -> None:
        if self.enabled:
            with open(self.path, "a", newline="") as fh:
                csv.DictWriter(fh, self.fields, extrasaction="ignore").writerow(row)


def _int_or_none(v: str | None) -> int | None:
    try:
        return int(v) if v is not None else None
    except ValueError:
        return None


def _clip(params: list[nn.Parameter], max_norm: float) -> None:
    """`clip_grad_norm_`, but gradients are only rescaled when the factor is below 1 (it multiplies by 1.0
    otherwise: a pass over every gradient for nothing; part of the step `benchmarks/bench_train.py` times)."""
    with_grad = [p for p in params if p.grad is not None]
    if max_norm > 0 and with_grad:
        total = torch.nn.utils.get_total_norm([p.grad for p in with_grad], foreach=True)
        if max_norm / (float(total) + 1e-6) < 1.0:  # the coefficient clip_grad_norm_ applies, clamped at 1
            torch.nn.utils.clip_grads_with_norm_(with_grad, max_norm, total, foreach=True)


def train_step(net: nn.Module, optimizer: torch.optim.Optimizer, batch, grad_clip: float, autocast=None) -> dict:
    """One optimiser step as the trainer takes it (the benchmarks time this): losses, one backward of
    total + lambda_G L_D (D and G touch disjoint parameters), per-group gradient clipping, the update."""
    with autocast if autocast is not None else torch.autocast("cpu", enabled=False):
        losses = net(batch)
    loss = losses["total"] + losses["disc"] if "disc" in losses else losses["total"]
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    for g in optimizer.param_groups:
        _clip(g["params"], grad_clip)
    optimizer.step()
    return losses


class Trainer:
    def __init__(
        self,
        config: TrainConfig,
        store,
        out_dir: str | os.PathLike,
        word_features: WordFeatures,
        text_encoder: dict,
        device: str = "cpu",
        progress: bool = True,
    ):
        self.config = config.validate()
        self.store = store
        self.out = Path(out_dir)
        self.device = torch.device(device)
        self.text_encoder = text_encoder
        self.progress = progress
        self.dist = distributed.init_distributed(device)
        if self.dist.active and self.device.type == "cuda":
            self.device = torch.device("cuda", self.dist.local_rank)
            torch.cuda.set_device(self.device)
        cfg = self.config
        self.train_ds = PairDataset(store, "train", word_features, cfg.data, cfg.seed, augment=True)
        self.val_ds = PairDataset(store, "val", word_features, cfg.data, cfg.seed)
        if len(self.train_ds) == 0:
            raise ValueError(f"{getattr(store, 'path', 'store')}: no training items (split 'train' is empty)")
        cfg.model.text_dim = self.train_ds.text_dim
        if text_encoder.get("dim") not in (None, cfg.model.text_dim):
            raise ValueError(f"text encoder dim {text_encoder['dim']} != cached feature width {cfg.model.text_dim}")
        torch.manual_seed(cfg.seed)
        self.model: MotionTextModel = build_model(cfg).to(self.device)
        self.model.set_feature_stats(store.stats.mean, store.stats.std, getattr(store, "fps", None))
        self._set_initial_pose(store)
        self.optimizer = make_optimizer(self.model, cfg.optim)
        self.scheduler = torch.optim.lr_scheduler.ExponentialLR(self.optimizer, gamma=cfg.optim.lr_decay)
        self.net: nn.Module = self.model
        if self.dist.active:
            self.net = nn.parallel.DistributedDataParallel(
                self.model,
                device_ids=[self.device.index] if self.device.type == "cuda" else None,
                find_unused_parameters=cfg.pose_stage_epochs > 0,
            )
        bs = cfg.optim.batch_size
        self.train_sampler = BatchSampler(
            self.train_ds.lengths(), bs, cfg.seed, True, cfg.data.bucket_batches if cfg.data.mode == "whole" else 0,
            self.dist.rank, self.dist.world, drop_last=len(self.train_ds) >= bs * self.dist.world,
            weights=self.train_ds.weights(),
        )  # fmt: skip
        self.val_sampler = BatchSampler(
            self.val_ds.lengths(), bs, cfg.seed, False, 0, self.dist.rank, self.dist.world, drop_last=False
        )
        fps = getattr(store, "fps", None)
        self.length_model = fit_length(self.train_ds, fps, cfg.seed, length_cap(cfg)) if self.dist.is_main else None
        self.fps = getattr(store, "fps", None)
        self.body = training_body(store) if self.dist.is_main else None  # the bone lengths generation fits to
        self.vocabulary = training_vocabulary(store)  # the words generation reads as known (text.lexicon)

    # ---- checkpoints -------------------------------------------------------------------------------------
    def _save(self, name: str, state: TrainState | None) -> None:
        """Write checkpoint `name` (main process only); with `state`, a resumable one (state, optimiser, scheduler)."""
        if not self.dist.is_main:
            return
        training_state = None
        if state is not None:
            training_state = {
                **state.to_dict(),
                "scheduler": self.scheduler.state_dict(),
                "store": self._store_digests(),
            }
        save_bundle(
            self.out / name,
            self.bundle(),
            training_state=training_state,
            optimizer=self.optimizer if state is not None else None,
        )

    def bundle(self) -> ModelBundle:
        """The model and its parts as the checkpoints hold them (kinetext.models.bundle); the run's summary once
        it is finished."""
        fps = self.fps if self.fps is not None else DEFAULT_FPS
        summary = getattr(self, "summary", None)
        return ModelBundle(
            model=self.model,
            config=self.config,
            normalisation=Normalisation(self.store.stats.mean, self.store.stats.std),
            text_encoder=TextEncoderSpec.of(self.text_encoder),
            initial_pose=InitialPose.of_model(self.config.initial_pose, self.model),
            fps=fps,
            length=LengthPart.decode(self.length_model, fps),
            body=Body.decode(self.body),
            vocabulary=None if self.vocabulary is None else Vocabulary(self.vocabulary),
            training=None if summary is None else TrainingSummary(summary),
        )

    # ---- validation --------------------------------------------------------------------------------------
    @torch.no_grad()
    def validate(self, stage: str) -> dict[str, float]:
        self.model.eval()
        self.model.set_stage(stage)
        sums = torch.zeros(len(LOSS_KEYS) + 1, dtype=torch.float64)
        for idx in self.val_sampler.epoch_batches(0):
            batch = self.val_ds.batch(idx, 0).to(self.device)
            with self._autocast():
                losses = self.model.training_losses(batch)
            for i, k in enumerate(LOSS_KEYS):
                if k in losses:
                    sums[i] += float(losses[k]) * len(batch)
            sums[-1] += len(batch)
        sums = distributed.all_reduce_sum(sums, self.dist)
        self.model.train()
        n = float(sums[-1])
        if n == 0:
            return {}
        return {k: float(sums[i]) / n for i, k in enumerate(LOSS_KEYS) if sums[i] != 0 or k == "rec"}

    def _autocast(self):
        if self.config.amp and self.device.type == "cuda":
            return torch.autocast("cuda", dtype=torch.bfloat16)
        return torch.autocast("cpu", enabled=False)

    # ---- the loop ----------------------------------------------------------------------------------------
    def _set_initial_pose(self, store) -> None:
        """The default start pose is derived from the data, not learned: set it (again after a resume, so a run may
        change how it is chosen)."""
        ds = self.train_ds
        first = ds.first_frames()
        raw = first * ds.std + ds.mean
        pose = choose_initial_pose(first, self.config.initial_pose, raw, float(getattr(store, "fps", 12.5)))
        with torch.no_grad():
            self.model.default_initial_pose.copy_(torch.from_numpy(pose))

    def fit(self, resume: bool = False, max_steps: int | None = None, epochs: int | None = None) -> TrainResult:
        """Train until `epochs` (default: the config's), `max_steps` optimiser steps, or early stopping; with
        `resume`, continue the run in `latest.safetensors` exactly where it stopped."""
        cfg = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        if self.dist.is_main:  # what a killed (SIGKILL) run of this directory left half-written
            remove_stale_temps(self.out, ("latest.safetensors", "best.safetensors", "config.json", "metrics.csv"))
        started = time.time()
        state = self._start_or_resume(resume)
        session = self._open_session(
            state,
            max_steps if max_steps is not None else cfg.max_steps,
            epochs if epochs is not None else cfg.optim.epochs,
            started,
        )
        self.model.train()
        stop = state.stopped_early or session.step_limit_reached(state)
        # subnormal floats in the recurrent gradients take the CPU's slow path on long sequences; flushing them
        # changes nothing measurable (`benchmarks/bench_scaling.py --flush-denormal`, docs/benchmarks.md "Scaling")
        flushed = self.device.type == "cpu" and torch.set_flush_denormal(True)
        try:
            while not stop and state.epoch < session.epochs:
                stop = self._epoch(state, session)
            self._finish(state, session)
        finally:
            if flushed:
                torch.set_flush_denormal(False)  # a process-wide CPU flag: leave the caller's process as it was
            if session.tb is not None:
                session.tb.close()
        return TrainResult(self.out, state.epoch, state.step, state.best_val, state.best_epoch,
                           state.stopped_early, state.history)  # fmt: skip

    # ---- the steps of `fit` ------------------------------------------------------------------------------
    def _start_or_resume(self, resume: bool) -> TrainState:
        """A fresh state (and config.json), or the state of RUN_DIR/latest.safetensors with the weights, optimiser
        moments, scheduler and RNG it saved (the same config required, bar how long the run goes on)."""
        latest = self.out / "latest.safetensors"
        if resume and latest.exists():
            if _comparable(read_header(latest)["config"]) != _comparable(self.config.to_dict()):
                raise ValueError(f"{latest}: was trained with a different config; resume with the same options")
            saved = dict(load_training_state(latest, self.model, self.optimizer))
            store = saved.pop("store", None)
            mine = self._store_digests()
            if isinstance(store, dict) and any(store.get(k) and mine[k] and store[k] != mine[k] for k in mine):
                raise ValueError(
                    f"{latest}: was trained on another dataset store (its index.json/stats.npz digests differ from "
                    f"{self.store.path}'s); resume with the same --data, or start a new run with another --out"
                )
            try:
                self.scheduler.load_state_dict(saved.pop("scheduler"))
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(
                    f"{latest}: its scheduler state cannot be restored ({type(e).__name__}: {e})"
                ) from None
            self._set_initial_pose(self.store)
            saved.pop("optimizer_groups", None)
            return TrainState.from_dict(saved)
        if self.dist.is_main:
            atomic_write_text(self.out / "config.json", json.dumps(self.config.to_dict(), indent=1))
        return TrainState()

    def _open_session(self, state: TrainState, max_steps: int | None, epochs: int, started: float) -> _Session:
        """This call's logs: TensorBoard and metrics.csv on the main process, the csv cut back to the checkpoint
        being resumed (rows a killed run wrote after it are rerun, not repeated)."""
        main = self.dist.is_main
        tb = None
        if main:
            from torch.utils.tensorboard import SummaryWriter

            tb = SummaryWriter(str(self.out / "tb"))
        csv_log = _CsvLog(self.out / "metrics.csv", main)
        if main and state.step:
            csv_log.drop_after(state.step)
        return _Session(max_steps, epochs, csv_log, tb, started, state.wall_seconds)

    def _epoch(self, state: TrainState, session: _Session) -> bool:
        """One epoch (or the rest of one, after a resume): the training batches, then, unless the step limit cut
        it short, validation, early stopping and the epoch's checkpoints. True when training should stop."""
        cfg = self.config
        epoch = state.epoch
        stage = _stage(cfg, epoch)
        self.model.set_stage(stage)
        if stage == "text" and epoch == cfg.pose_stage_epochs and state.batch == 0:
            state.restart_early_stopping()  # early stopping restarts per stage
        row, hit_limit, n_batches = self._train_batches(state, session, epoch, stage)
        if hit_limit and state.batch < n_batches:  # stopped mid-epoch by --max-steps: resumable from here
            self._save("latest.safetensors", state)
            return True
        self.scheduler.step()
        val = self._validation(session, state, epoch, stage, row["lr"])
        metric = val.get("rec", math.nan) if val else row.get("rec", math.nan)
        improved = self._early_stopping(state, epoch, stage, metric, val)
        state.history.append({"epoch": epoch, "train_rec": row.get("rec"), "val_rec": val.get("rec")})
        state.epoch = epoch + 1
        state.batch = 0
        state.wall_seconds = session.wall_seconds()
        self.summary = self._run_summary(state)
        self._epoch_checkpoints(state, stage, improved)
        if self.dist.is_main and self.progress:
            from tqdm.auto import tqdm

            tqdm.write(
                f"epoch {epoch} [{stage}] train rec {row.get('rec', math.nan):.4f} val rec {metric:.4f}"
                f" best {state.best_val:.4f} (epoch {state.best_epoch}) lr {row['lr']:.2e}"
            )
        return hit_limit or state.stopped_early

    def _train_batches(self, state: TrainState, session: _Session, epoch: int, stage: str) -> tuple[dict, bool, int]:
        """The epoch's training steps from batch `state.batch` on, with the mid-epoch checkpoints of
        `save_every_steps`; writes the epoch's train row. Returns (that row, whether the step limit was reached,
        the number of batches in the epoch)."""
        cfg = self.config
        batches = self.train_sampler.epoch_batches(epoch)
        t0 = time.time()
        run_sum: dict[str, float] = {}
        run_n = 0
        hit_limit = False
        bar = None
        if self.progress and self.dist.is_main:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(batches), initial=state.batch, desc=f"epoch {epoch} [{stage}]", leave=False)
        for bi in range(state.batch, len(batches)):
            losses = self._step(self.train_ds.batch(batches[bi], epoch).to(self.device))
            state.step += 1
            state.batch = bi + 1
            run_n += 1
            for k, v in losses.items():
                run_sum[k] = run_sum.get(k, 0.0) + v
            if bar is not None:
                bar.update(1)
                bar.set_postfix({k: f"{run_sum[k] / run_n:.4f}" for k in ("total", "rec") if k in run_sum})
            if session.tb is not None:
                for k, v in losses.items():
                    session.tb.add_scalar(f"train/{k}", v, state.step)
            if cfg.save_every_steps and state.step % cfg.save_every_steps == 0:
                self._save("latest.safetensors", state)
            if session.step_limit_reached(state):
                hit_limit = True
                break
        if bar is not None:
            bar.close()
        lr = self.optimizer.param_groups[0]["lr"]
        means = {k: v / max(run_n, 1) for k, v in run_sum.items()}
        row = {"epoch": epoch, "step": state.step, "phase": "train", "stage": stage, "lr": lr,
               "seconds": round(time.time() - t0, 3), **means}  # fmt: skip
        session.csv.write(row)
        return row, hit_limit, len(batches)

    def _validation(self, session: _Session, state: TrainState, epoch: int, stage: str, lr: float) -> dict:
        """The validation losses at the end of an epoch, logged to metrics.csv and TensorBoard."""
        val = self.validate(stage)
        self.model.set_stage(stage)
        session.csv.write({"epoch": epoch, "step": state.step, "phase": "val", "stage": stage, "lr": lr, **val})
        if session.tb is not None:
            for k, v in val.items():
                session.tb.add_scalar(f"val/{k}", v, epoch)
            session.tb.add_scalar("train/lr", lr, epoch)
        return val

    def _early_stopping(self, state: TrainState, epoch: int, stage: str, metric: float, val: dict) -> bool:
        """Count the epoch for early stopping (final stage only: the pose stage of a two-stage run never counts);
        True when `metric` improved on the best by more than min_delta."""
        final_stage = stage != "pose"
        improved = final_stage and metric < state.best_val - self.config.min_delta
        if improved:
            state.best_val, state.best_epoch, state.bad_epochs = metric, epoch, 0
            state.best_val_losses = dict(val)
        elif final_stage:
            state.bad_epochs += 1
        return improved

    def _epoch_checkpoints(self, state: TrainState, stage: str, improved: bool) -> None:
        """The checkpoint policy at the end of an epoch: `best` when validation improved, the stop decision once
        patience is used up (agreed by all processes), then `latest`, which records it."""
        if improved:
            self._save("best.safetensors", None)
        if stage != "pose" and state.bad_epochs >= self.config.patience:
            state.stopped_early = True
        state.stopped_early = distributed.broadcast_flag(state.stopped_early, self.dist)
        self._save("latest.safetensors", state)

    def _finish(self, state: TrainState, session: _Session) -> None:
        """The run's summary into `best` (written from `latest` when the run never validated, e.g. a --max-steps
        smoke run)."""
        state.wall_seconds = session.wall_seconds()
        self.summary = self._run_summary(state)
        if not self.dist.is_main:
            return
        if not (self.out / "best.safetensors").exists() and (self.out / "latest.safetensors").exists():
            self._save("best.safetensors", None)
        elif (self.out / "best.safetensors").exists():
            update_training_summary(self.out / "best.safetensors", self.summary)  # the finished run's numbers

    def _store_digests(self) -> dict:
        """What a resumed run checks it trains on the same data: the digests of the store's index.json, stats.npz."""
        if not hasattr(self, "_store_identity"):
            self._store_identity = store_identity(self.store)
        return {k: self._store_identity.get(k) for k in ("index_sha256", "stats_sha256")}

    def _run_summary(self, state: TrainState) -> dict:
        """The run so far, for checkpoint headers: epochs, steps, the best epoch and its validation losses, wall
        time (summed over resumed sessions), the store's identity."""
        if not hasattr(self, "_store_identity"):
            self._store_identity = store_identity(self.store)
        return {
            "epochs": state.epoch, "steps": state.step, "best_epoch": state.best_epoch,
            "best_val": state.best_val_losses, "stopped_early": bool(state.stopped_early),
            "wall_seconds": state.wall_seconds,
            "store": self._store_identity,
        }  # fmt: skip

    def _step(self, batch) -> dict[str, float]:
        losses = train_step(self.net, self.optimizer, batch, self.config.optim.grad_clip, self._autocast())
        return {k: float(v.detach()) for k, v in losses.items() if k != "disc"}

    def close(self) -> None:
        distributed.shutdown(self.dist)


def train(
    config: TrainConfig,
    store_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    text_cache: str | os.PathLike | None = None,
    device: str = "cpu",
    resume: bool = False,
    progress: bool = True,
) -> TrainResult:
    """Train on a prepared store: what `kinetext train` runs."""
    from kinetext.data.store import DatasetStore

    store = DatasetStore.open(store_path)
    info = distributed.init_distributed(device)
    if info.is_main:  # compute any missing word features once, before the other ranks read them
        words, enc = text_features(config.data.text_encoder, text_cache)
        _prefetch(store, words)
    distributed.barrier(info)
    if not info.is_main:
        words, enc = text_features(config.data.text_encoder, text_cache)
    trainer = Trainer(config, store, out_dir, words, enc, device, progress)
    try:
        return trainer.fit(resume=resume)
    finally:
        trainer.close()
        distributed.shutdown(info)


def _comparable(config: dict) -> dict:
    """A config as JSON, without the fields a resumed run may change (how long it runs)."""
    d = json.loads(json.dumps(config))
    d.pop("max_steps", None)
    d.pop("initial_pose", None)  # derived from the data, not learned: recomputed on resume
    d["optim"].pop("epochs", None)
    return d


def _prefetch(store, words: WordFeatures) -> None:
    sentences = sorted({s for split in ("train", "val") for i in store.split(split) for s in store.clips[i].sentences})
    if sentences:
        words(sentences)
