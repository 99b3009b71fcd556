"""Training configuration as dataclasses: the `paper` and `cpu` presets and the paper's four ablations (4.4).

An ablation is a change of configuration, never a copy of the model: `apply_ablation(config, name)`.
Configs round-trip through plain dicts (`to_dict`/`from_dict`) so that every checkpoint carries the full config.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any

PRESETS = ("paper", "cpu", "cpu-follow", "bundled")
ABLATIONS = ("wo-jt", "wo-2st", "wo-lo", "wo-bert", "wo-bert-sized")
REFERENCE_TEXT_DIM = 1536  # K of the default text features (MiniLM, 4 layers x 384), which wo-bert-sized matches
GLOVE_TEXT_DIM = 51
INITIAL_POSES = ("standing_medoid_first_frame", "medoid_first_frame", "mean_first_frame")
START_POSES = ("default", "sentence")


@dataclass
class ModelConfig:
    """Sizes of the hierarchical two-stream model (paper 4.2: h1 = 32, h2 = 128, h = 512)."""

    kind: str = "ours"
    h1: int = 32  # per-body-part linear layers
    h2: int = 128  # (limb, trunk) linear layers
    h: int = 512  # width of one manifold code (Z_ub, Z_lb); the sentence LSTM state is 2h
    two_stream: bool = True  # False: the w/o 2-St ablation (one whole-body code of width 2h)
    lstm_layers: int = 2
    disc_hidden: int = 64  # discriminator GRU width (the official code: GRU(64, 64) + MLP 256-128-64-1)
    disc_mlp: tuple[int, ...] = (256, 128, 64)
    adversarial: bool = True  # False drops D, L_G and L_D (the w/o Lo ablation)
    leaky_slope: float = 0.2
    feature_dim: int = 64
    text_dim: int = 0  # K; filled in from the text encoder when training starts
    text_proj: int = 0  # > 0: Linear(K, text_proj) + LeakyReLU before the sentence LSTM (the wo-bert-sized ablation)
    curriculum_steps: int = 200  # JL2P only: optimiser steps per curriculum level (docs/baselines.md)
    # kinetext, not the paper: "sentence" adds a start-pose head (sentence codes -> P_0); the sentence branch then
    # decodes from the predicted P_0 in training as in generation. "default": the paper's (true P_0 in training).
    start_pose: str = "default"
    # kinetext, not the paper: True feeds each decoder stream's code to its GRU cell at every frame as well (the
    # paper's code is only the cells' initial state, which the recurrence may forget); docs/model.md "Code and
    # clock inputs"
    code_inputs: bool = False
    # kinetext, not the paper: True also feeds each decoder cell the share of its sequence already decoded (frame k
    # of a sequence of T frames reads k / T), a clock for events at a time within the motion; docs/model.md
    clock_inputs: bool = False


@dataclass
class LossConfig:
    """Weights of paper 3.3: min L_R + lM L_M + lV L_V + lE L_E + lG L_G over pe, se, de; min lG L_D over D."""

    lambda_m: float = 0.001
    lambda_v: float = 0.1
    lambda_e: float = 0.1
    lambda_g: float = 0.001
    smooth_l1_beta: float = 1.0  # in units of the z-normalised features
    # kinetext, not the paper (0 = off, the paper's objective):
    lambda_start: float = 0.0  # start-pose head: smooth-l1 between the predicted and the true first pose
    lambda_traj: float = 0.0  # integrated trajectory: smooth-l1 between running sums of the trajectory channels
    traj_scale_frames: float = 12.5  # the running sums are divided by this many frames (1 s at 12.5 Hz)
    lambda_extremes: float = 0.0  # per-sequence max and min of every channel vs the ground truth's (brief events)
    lambda_window_extremes: float = 0.0  # running max and min over window_frames of every channel (brief events)
    window_frames: int = 5  # odd: the windowed extremes forgive a peak this many frames wide (+-2 at 12.5 Hz)
    # kinetext's body terms (0 = off), on the decoded joints in mm (docs/model.md "Body terms"):
    lambda_bone: float = 0.0  # bone lengths of every frame vs the ground truth's same frame
    lambda_contact: float = 0.0  # world foot slide beyond the ground truth's where its foot is in contact
    lambda_accel: float = 0.0  # world velocity and acceleration of every joint vs the ground truth's
    body_scale_mm: float = 10.0  # the body terms' mm are divided by this (smooth-l1 turns linear beyond it)


@dataclass
class DataConfig:
    """How (motion, sentence) training pairs are built (kinetext.data.batches)."""

    mode: str = "whole"  # "whole": each clip whole (random crop above max_frames); "window": official 32-frame windows
    max_frames: int = 128  # whole mode: longer clips get a random crop of this length each epoch
    min_frames: int = 4  # whole mode: shorter clips are skipped (logged)
    window: int = 32  # window mode: non-overlapping windows; clips shorter than one window are skipped (as the code)
    sentences: str = "all"  # "all": an item per (clip, sentence); "one": an item per clip, a sentence drawn per epoch
    bucket_batches: int = 20  # whole mode: sort chunks of this many batches by length (less padding); 0 = off
    text_encoder: str = "minilm"  # kinetext.text.make_encoder spec; "glove" for the w/o BERT ablation
    # kinetext, not the paper (0 = off):
    mirror: float = 0.0  # probability per item and epoch of a left/right mirrored copy ("left" <-> "right" in text)
    balance: float = 0.0  # items drawn with weight (takes of their action)^-balance (0: each item once per epoch)
    word_dropout: float = 0.0  # probability per word, item and epoch that its feature vector is left out (training)
    # probability per item and epoch that its sentence's one modifier moves to the clause's other end
    # ("a man walks, in a relaxed way" -> "in a relaxed way, a man walks"; `text.words.rotate_sentence`)
    rotate: float = 0.0
    # training items whose sentence names no side and whose motion turns or travels sideways are shown turning /
    # travelling to the left (mirrored when they go right), so a sentence that leaves the side open means one side
    canonical_side: bool = False


@dataclass
class OptimConfig:
    lr: float = 1e-3
    lr_decay: float = 0.99  # exponential decay per epoch (the paper: "exponential decay"; rate from the official code)
    batch_size: int = 32
    epochs: int = 350
    grad_clip: float = 1.0  # max global gradient norm (0 = off); the paper is silent
    adam_betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0


@dataclass
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    preset: str = "paper"
    ablation: str | None = None
    seed: int = 0
    patience: int = 20  # early stopping: epochs without a better validation loss
    min_delta: float = 1e-4  # an improvement must be larger than this
    pose_stage_epochs: int = 0  # > 0: the w/o JT ablation, pose autoencoder alone for this many epochs first
    initial_pose: str = "standing_medoid_first_frame"  # the default start pose stored in checkpoints (INITIAL_POSES)
    save_every_steps: int = 0  # > 0: also write the resumable latest checkpoint every N steps
    amp: bool = False  # bfloat16 autocast on CUDA
    max_steps: int | None = None  # stop after this many optimiser steps (smoke runs, timing)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> TrainConfig:
        return _from_dict(TrainConfig, d)

    def validate(self) -> TrainConfig:
        if self.data.sentences not in ("all", "one"):
            raise ValueError(f"config data.sentences must be 'all' or 'one', got {self.data.sentences!r}")
        if self.data.mode not in ("whole", "window"):
            raise ValueError(f"config data.mode must be 'whole' or 'window', got {self.data.mode!r}")
        if self.model.start_pose not in START_POSES:
            raise ValueError(f"config model.start_pose must be one of {START_POSES}, got {self.model.start_pose!r}")
        if not 0.0 <= self.data.mirror <= 1.0:
            raise ValueError(f"config data.mirror must be a probability in [0, 1], got {self.data.mirror}")
        if not 0.0 <= self.data.rotate <= 1.0:
            raise ValueError(f"config data.rotate must be in [0, 1], got {self.data.rotate}")
        if not 0.0 <= self.data.word_dropout < 1.0:
            raise ValueError(f"config data.word_dropout must be in [0, 1), got {self.data.word_dropout}")
        if not 0.0 <= self.data.balance <= 1.0:
            raise ValueError(f"config data.balance must be in [0, 1], got {self.data.balance}")
        if self.initial_pose not in INITIAL_POSES:
            raise ValueError(f"config initial_pose must be one of {INITIAL_POSES}, got {self.initial_pose!r}")
        for name in ("h1", "h2", "h"):
            if getattr(self.model, name) < 1:
                raise ValueError(f"config model.{name} must be positive, got {getattr(self.model, name)}")
        if self.model.text_proj < 0:
            raise ValueError(f"config model.text_proj must be 0 or positive, got {self.model.text_proj}")
        for name in ("lambda_extremes", "lambda_window_extremes", "lambda_bone", "lambda_contact", "lambda_accel"):
            if not getattr(self.loss, name) >= 0.0:
                raise ValueError(f"config loss.{name} must be 0 (off) or positive, got {getattr(self.loss, name)}")
        ours_only = [n for n in ("lambda_start", "lambda_traj", "lambda_extremes", "lambda_window_extremes",
                                  "lambda_bone", "lambda_contact", "lambda_accel")
                     if getattr(self.loss, n) > 0.0]  # fmt: skip
        if self.model.kind != "ours" and ours_only:
            raise ValueError(
                f"config loss.{ours_only[0]} is a term of the 'ours' model only; model.kind {self.model.kind!r} "
                "would ignore it (set it to 0)"
            )
        for name in ("code_inputs", "clock_inputs"):
            if getattr(self.model, name) and self.model.kind != "ours":
                raise ValueError(
                    f"config model.{name} is an option of the 'ours' decoder; model.kind is {self.model.kind!r}"
                )
        if self.loss.window_frames < 3 or self.loss.window_frames % 2 == 0:
            raise ValueError(f"config loss.window_frames must be odd and at least 3, got {self.loss.window_frames}")
        if not self.loss.body_scale_mm > 0.0:
            raise ValueError(f"config loss.body_scale_mm must be positive, got {self.loss.body_scale_mm}")
        if self.optim.batch_size < 1:
            raise ValueError(f"config optim.batch_size must be positive, got {self.optim.batch_size}")
        if self.data.max_frames < 2 or self.data.window < 2:
            raise ValueError("config data.max_frames and data.window must be at least 2")
        return self


def _from_dict(cls, d: dict[str, Any]):
    known = {f.name: f for f in fields(cls)}
    unknown = set(d) - set(known)
    if unknown:
        raise ValueError(f"config {cls.__name__}: unknown field(s) {sorted(unknown)}")
    kwargs = {}
    for name, value in d.items():
        default = getattr(cls(), name) if name in known else None
        if is_dataclass(default) and isinstance(value, dict):
            kwargs[name] = _from_dict(type(default), value)
        elif isinstance(default, tuple) and isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            _check_type(cls, name, default, value)
            kwargs[name] = value
    return cls(**kwargs)


def _check_type(cls, name: str, default: Any, value: Any) -> None:
    """A stored value of the default's type (bool, int, finite float, str); None defaults take anything."""
    ok = {bool: lambda v: isinstance(v, bool), int: lambda v: isinstance(v, int) and not isinstance(v, bool),
          float: lambda v: isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v),
          str: lambda v: isinstance(v, str)}.get(type(default))  # fmt: skip
    if ok is not None and not ok(value):
        shown = repr(value)[:40]
        raise ValueError(f"config {cls.__name__}.{name} must be a {type(default).__name__}, got {shown}")


def preset(name: str) -> TrainConfig:
    """`paper`: the sizes of paper 4.2. `cpu`: small enough to converge on the Bandai corpus on 2 cores, the
    paper's objective. `cpu-follow`: the `cpu` sizes with kinetext's recipe for following the sentence (not the
    paper's; docs/model.md "Following the sentence"): start pose from the sentence, left/right mirroring, balanced
    actions, the integrated-trajectory loss, a slower learning-rate decay. `bundled`: the recipe of the bundled
    checkpoint, `cpu-follow` plus kinetext's extremes and windowed-extremes terms, the canonical side and the
    decoder's code and clock inputs (its model card; train it on a store prepared with `--extra-phrasings 6`)."""
    if name == "paper":
        return TrainConfig(preset="paper").validate()
    if name == "bundled":  # the recipe of the bundled checkpoint (its model card): cpu-follow + kinetext's terms
        cfg = preset("cpu-follow")
        cfg.preset = "bundled"
        cfg.loss.lambda_extremes = 0.1
        cfg.loss.lambda_window_extremes = 0.5
        cfg.data.canonical_side = True
        cfg.model.code_inputs = True
        cfg.model.clock_inputs = True
        cfg.patience = 20
        return cfg.validate()
    if name in ("cpu", "cpu-follow"):
        cfg = TrainConfig(preset=name)
        cfg.model = ModelConfig(h1=16, h2=64, h=128, disc_hidden=32, disc_mlp=(64, 32))
        cfg.data = DataConfig(max_frames=128, sentences="one")
        cfg.optim = OptimConfig(epochs=100, lr_decay=0.98)
        cfg.patience = 10
        if name == "cpu-follow":
            cfg.model.start_pose = "sentence"
            cfg.loss.lambda_start = 1.0
            cfg.loss.lambda_traj = 0.1
            cfg.data.mirror = 0.5
            cfg.data.balance = 0.5
            cfg.optim = OptimConfig(epochs=180, lr_decay=0.985)
        return cfg.validate()
    raise ValueError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")


def apply_ablation(config: TrainConfig, name: str | None) -> TrainConfig:
    """Return a copy of `config` changed as the paper's ablation `name` (4.4); None returns an unchanged copy."""
    cfg = copy.deepcopy(config)
    if name is None:
        return cfg
    if name == "wo-jt":
        # pose autoencoder first (L_R, L_M, L_V, L_G, L_D), then sentence encoder + decoder (L_R, L_E)
        cfg.pose_stage_epochs = max(1, cfg.optim.epochs // 2)
    elif name == "wo-2st":
        cfg.model.two_stream = False
    elif name == "wo-lo":
        cfg.loss.lambda_m = cfg.loss.lambda_v = cfg.loss.lambda_e = cfg.loss.lambda_g = 0.0
        cfg.model.adversarial = False
    elif name == "wo-bert":
        cfg.data.text_encoder = "glove"
    elif name == "wo-bert-sized":  # GloVe, with the sentence encoder as large as ours on the default features
        cfg.data.text_encoder = "glove"
        cfg.model.text_proj = sized_text_proj(2 * cfg.model.h)
    else:
        raise ValueError(f"unknown ablation {name!r} (known: {', '.join(ABLATIONS)})")
    cfg.ablation = name
    return cfg.validate()


def set_option(config: TrainConfig, assignment: str) -> TrainConfig:
    """Apply one `section.field=value` (e.g. `data.mirror=0.5`, `loss.lambda_traj=0.1`) to a copy of `config`;
    the value is parsed as the field's current type."""
    key, sep, text = assignment.partition("=")
    parts = key.strip().split(".")
    if not sep or len(parts) != 2:
        raise ValueError(f"--set {assignment!r}: expected SECTION.FIELD=VALUE, e.g. data.mirror=0.5")
    cfg = copy.deepcopy(config)
    section = getattr(cfg, parts[0], None)
    if not is_dataclass(section) or parts[1] not in {f.name for f in fields(section)}:
        raise ValueError(f"--set {assignment!r}: no config field {key.strip()!r}")
    old = getattr(section, parts[1])
    text = text.strip()
    try:
        if isinstance(old, bool):
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            value: Any = text.lower() in ("true", "1")
        elif isinstance(old, (int, float, str)):
            value = type(old)(text)
        else:
            raise ValueError(f"field of type {type(old).__name__} cannot be set from the command line")
    except ValueError as e:
        raise ValueError(f"--set {assignment!r}: bad value for {key.strip()} ({e})") from None
    setattr(section, parts[1], value)
    return cfg.validate()


def sized_text_proj(hidden: int, reference_dim: int = REFERENCE_TEXT_DIM, dim: int = GLOVE_TEXT_DIM) -> int:
    """Width P of the input projection that gives a `dim`-feature sentence encoder the parameter count of a
    `reference_dim`-feature one: (dim + 1) P + 4 hidden P (projection + the LSTM's first input matrix) equals
    4 hidden reference_dim; the rest of the LSTM is the same. cpu preset (hidden 256): P = 1462."""
    return int(round(4 * hidden * reference_dim / (dim + 1 + 4 * hidden)))


def make_config(preset_name: str = "paper", ablation: str | None = None, model: str = "ours") -> TrainConfig:
    cfg = apply_ablation(preset(preset_name), ablation)
    cfg.model.kind = model
    if model in ("jl2p", "lin"):  # the baselines read pretrained word vectors (docs/baselines.md)
        cfg.data.text_encoder = "glove"
    if model == "lin":  # Lin et al. 2018: motion autoencoder alone first, then the text encoder (same total epochs)
        cfg.pose_stage_epochs = max(1, cfg.optim.epochs // 2)
    return cfg
