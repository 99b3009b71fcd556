"""The model bundle (docs/design.md section 5): a trained model and everything needed to use it, read from and
written to one checkpoint file (safetensors + JSON header, `kinetext.models.fileformat`; no pickle anywhere).

Each part of the header is a small frozen dataclass that reads and validates its field(s) (`read`, raising a
one-line `CheckpointError` naming the file) and writes them back (`write`, the header fields it owns):

| part (`ModelBundle.`)    | header field   | holds                                                                  |
|--------------------------|----------------|------------------------------------------------------------------------|
| `normalisation`          | stats          | the training split's feature means and stds (64 each)                  |
| `fps`                    | fps            | the frame rate (a float; `DEFAULT_FPS` for files without one)          |
| `text_encoder`           | text_encoder   | spec, identity, dim (K) of the word features the model was trained on  |
| `initial_pose`           | initial_pose   | how the default start pose was chosen; its normalised values          |
| `length`                 | length_model   | the decoded length model, or why it is unusable (it only matters when  |
|                          |                | no length is given)                                                    |
| `body`                   | body           | the fixed bone lengths (mm) generation fits to                         |
| `vocabulary`             | vocabulary     | {word: training sentences holding it} (`text.lexicon`), or None        |
| `training`               | training       | the run's summary (epochs, steps, best epoch, its losses), or None    |

plus the model (rebuilt from the header's config, in eval mode), the config, the kinetext version that wrote
the file, and whether it was loaded with `trust` (--trust-checkpoint). `load_bundle` is the one reader: it
upgrades older files in one place (no `fps`: 12.5; no `body`: the bone lengths of the default initial pose; no
`vocabulary`, no `training`: None; a `text_encoder` without a spec: the config's `data.text_encoder`).
`save_bundle` is the one writer; the resumable `latest` checkpoint also holds the training state (epoch, step,
sampler position, early-stopping record, optimizer hyper-parameters and scheduler state as JSON; optimizer moments
and RNG states as tensors).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kinetext import __version__
from kinetext.config import TrainConfig
from kinetext.models.base import MotionTextModel
from kinetext.models.fileformat import (
    MODEL_PREFIX,
    OPTIM_PREFIX,
    RNG_PREFIX,
    CheckpointError,
    FileFormat,
    model_digest,
    model_tensors,
    optimizer_moments,
    pack_training_state,
    read_raw_header,
    read_tensors,
    stored_shapes,
    weights_digest,
    write_file,
)
from kinetext.models.length import LengthModel
from kinetext.motion.resample import DEFAULT_FPS  # the frame rate of a file that names none (every store so far)

__all__ = [
    "CHECKPOINT_FORMAT", "DEFAULT_FPS", "DERIVED_FIELDS", "FORMAT", "FORMAT_VERSION", "MODEL_PREFIX", "OPTIM_PREFIX",
    "RNG_PREFIX", "Body", "CheckpointError", "InitialPose", "LengthPart", "ModelBundle", "Normalisation",
    "TextEncoderSpec", "TrainingSummary", "Vocabulary", "load_bundle", "load_training_state", "read_header",
    "read_tensors", "save_bundle", "update_header", "update_training_summary", "weights_digest",
]  # fmt: skip

CHECKPOINT_FORMAT = FileFormat(
    name="kinetext-checkpoint",
    version=1,
    noun="checkpoint",
    version_noun="checkpoint",
    regular="checkpoint",
    file_noun="checkpoint",
    required=("kind", "config", "stats", "text_encoder", "initial_pose"),
)
FORMAT, FORMAT_VERSION = CHECKPOINT_FORMAT.name, CHECKPOINT_FORMAT.version

MAX_NORMALISED = 1e3  # a normalised feature (in training-set stds) beyond this is not a pose
MAX_STAT = 1e6  # feature means/stds (mm, mm per frame, radians): 1 km is not a body
MIN_STAT_STD = 1e-6
MIN_BONE_MM, MAX_BONE_MM = 1.0, 1000.0  # the longest human bone (femur) is ~500 mm
MAX_VOCABULARY = 200_000  # words in a header vocabulary (a training corpus has thousands)
DERIVED_FIELDS = {"training", "body", "length_model", "vocabulary"}  # header fields computed from the run or data


# ---- the parts ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Normalisation:
    """The feature statistics of the training split: features are normalised as (x - mean) / std."""

    mean: np.ndarray  # (64,)
    std: np.ndarray

    @classmethod
    def read(cls, path: Path, meta: Mapping, dim: int) -> Normalisation:
        stats = meta["stats"]
        if not isinstance(stats, dict) or any(
            not isinstance(stats.get(k), list) or len(stats[k]) != dim for k in ("mean", "std")
        ):
            raise CheckpointError(f"{path}: stats in the header must hold {dim} means and {dim} stds")
        try:
            std = np.asarray(stats["std"], dtype=np.float64)
            mean = np.asarray(stats["mean"], dtype=np.float64)
        except (TypeError, ValueError):
            raise CheckpointError(f"{path}: stats in the header are not numbers") from None
        if not (np.isfinite(std).all() and (std >= MIN_STAT_STD).all() and (std <= MAX_STAT).all()):
            raise CheckpointError(
                f"{path}: stats in the header have a non-finite or non-positive std, or one outside "
                f"{MIN_STAT_STD:g}..{MAX_STAT:g}"
            )
        if not (np.isfinite(mean).all() and (np.abs(mean) <= MAX_STAT).all()):
            raise CheckpointError(f"{path}: stats in the header have a non-finite mean, or one beyond {MAX_STAT:g}")
        return cls(np.asarray(stats["mean"], dtype=np.float32), np.asarray(stats["std"], dtype=np.float32))

    def write(self) -> dict[str, Any]:
        return {"stats": {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}}


def read_fps(path: Path, meta: Mapping) -> float:
    """The header's `fps`; `DEFAULT_FPS` for a file without one."""
    fps = meta.get("fps")
    if fps is None:
        return DEFAULT_FPS
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 1000:
        raise CheckpointError(f"{path}: header field 'fps' must be a number in (0, 1000], got {str(fps)[:40]!r}")
    return fps


@dataclass(frozen=True)
class TextEncoderSpec:
    """The word features the model was trained on: `spec` (`kinetext.text.encoders.EncoderSpec`), the encoder's
    `identity` (model and layers: the features differ when it does) and `dim` (K)."""

    spec: str
    identity: str | None
    dim: int

    @classmethod
    def of(cls, info: Mapping) -> TextEncoderSpec:
        """From an encoder's description (`kinetext.text.cache.text_features`): {"spec", "identity", "dim"}."""
        return cls(info.get("spec"), info.get("identity"), info.get("dim"))

    @classmethod
    def read(cls, path: Path, meta: Mapping, config: TrainConfig) -> TextEncoderSpec:
        enc = meta["text_encoder"]
        if not isinstance(enc, dict) or not {"spec", "identity", "dim"} <= set(enc):
            raise CheckpointError(f"{path}: text encoder in the header needs spec, identity and dim")
        if enc["dim"] != config.model.text_dim:
            raise CheckpointError(
                f"{path}: text encoder dim {enc['dim']!r} in the header disagrees with the model's K"
                f" = {config.model.text_dim}"
            )
        spec = enc["spec"] or config.data.text_encoder  # an older file without a spec: the one it was trained with
        if not isinstance(spec, str) or not (enc["identity"] is None or isinstance(enc["identity"], str)):
            raise CheckpointError(f"{path}: text encoder in the header: spec and identity must be strings")
        return cls(spec, enc["identity"], enc["dim"])

    def write(self) -> dict[str, Any]:
        return {"text_encoder": {"spec": self.spec, "identity": self.identity, "dim": self.dim}}


@dataclass(frozen=True)
class InitialPose:
    """The default start pose: how it was chosen (`config.initial_pose`) and its normalised values, which are also
    the model's `default_initial_pose` buffer (written from it)."""

    method: str
    values: tuple[float, ...]

    @classmethod
    def of_model(cls, method: str, model: MotionTextModel) -> InitialPose:
        return cls(method, tuple(float(v) for v in model.default_initial_pose.detach().cpu()))

    @classmethod
    def read(cls, path: Path, meta: Mapping, dim: int) -> InitialPose:
        pose = meta["initial_pose"]
        if not isinstance(pose, dict) or not isinstance(pose.get("values"), list) or len(pose["values"]) != dim:
            raise CheckpointError(f"{path}: initial pose in the header must hold {dim} values")
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and abs(v) <= MAX_NORMALISED for v in pose["values"]
        ):
            raise CheckpointError(
                f"{path}: initial pose in the header must hold finite normalised values of at most {MAX_NORMALISED:g}"
            )
        return cls(pose.get("method"), tuple(pose["values"]))

    def write(self) -> dict[str, Any]:
        return {"initial_pose": {"method": self.method, "values": list(self.values)}}


@dataclass(frozen=True)
class LengthPart:
    """The length model: `model` when usable, else None with `error` saying why (a checkpoint with an unusable
    length model still generates given a length); `stored` is the header value as written."""

    model: LengthModel | None
    error: str
    stored: dict | None

    @classmethod
    def decode(cls, stored: dict | None, fps: float) -> LengthPart:
        """Decode a header value (`LengthModel.to_dict`); an empty or absent one is no length model, no error."""
        if not stored:
            return cls(None, "", stored)
        try:
            model = LengthModel.from_dict(stored)
            if model.fps not in (None, fps):
                raise ValueError(f"its fps {model.fps} != the motion fps {fps}")
        except ValueError as e:
            return cls(None, str(e), stored)
        return cls(model, "", stored)

    @classmethod
    def read(cls, path: Path, meta: Mapping, fps: float) -> LengthPart:
        stored = meta.get("length_model")
        if stored is not None and not _finite_numbers(stored):
            raise CheckpointError(f"{path}: the length model in the header holds non-finite or non-numeric values")
        # every other value is checked by LengthModel.from_dict: an unusable length model is kept as its error,
        # and never an unbounded default one
        return cls.decode(stored, fps)

    def write(self) -> dict[str, Any]:
        return {"length_model": self.stored}


@dataclass(frozen=True)
class Body:
    """The body generation fits to: its fixed bone lengths (mm, `kinetext.motion.skeleton_fit` order). From the
    header's `body` (training: the median over the training split, `kinetext.training.body`); for an older file
    without one (`stored` False, nothing written back), the bones of its default initial pose (whose features are
    local joint positions: the pose is a real training frame). `error` says why there are none."""

    bone_lengths_mm: tuple[float, ...] | None
    source: str | None = None
    stored: bool = True
    error: str = ""

    @classmethod
    def decode(cls, body: dict | None) -> Body:
        """The trainer's value (`training_body`), None where the data gives no usable bones (nothing written)."""
        if body is None:
            return cls(None, None, stored=False, error="checkpoint: no body")
        return cls(tuple(body["bone_lengths_mm"]), body.get("source"))

    @classmethod
    def read(cls, path: Path, meta: Mapping, pose: InitialPose, normalisation: Normalisation) -> Body:
        from kinetext.motion.representation import from_features
        from kinetext.motion.skeleton_fit import NUM_BONES, bone_lengths_of, check_lengths

        body = meta.get("body")
        if body is None:
            raw = np.asarray(pose.values, np.float64) * np.asarray(normalisation.std, np.float64) + np.asarray(
                normalisation.mean, np.float64
            )
            try:
                lengths = check_lengths(bone_lengths_of(from_features(raw[None])[0]))
            except ValueError as e:
                error = f"checkpoint: its default initial pose gives no usable bone lengths ({e})"
                return cls(None, None, stored=False, error=error)
            return cls(tuple(float(v) for v in lengths), "default initial pose", stored=False)
        values = body.get("bone_lengths_mm") if isinstance(body, dict) else None
        if not (
            isinstance(values, list)
            and len(values) == NUM_BONES
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
            and all(MIN_BONE_MM <= v <= MAX_BONE_MM for v in values)
        ):
            raise CheckpointError(
                f"{path}: header field 'body' must hold {NUM_BONES} bone_lengths_mm, numbers in "
                f"{MIN_BONE_MM:g}..{MAX_BONE_MM:g} mm"
            )
        return cls(tuple(values), body.get("source"))

    def lengths(self) -> np.ndarray:
        """(20,) bone lengths in mm; ValueError (`error`) where the bundle has none."""
        if self.bone_lengths_mm is None:
            raise ValueError(self.error or "checkpoint: no body")
        return np.asarray(self.bone_lengths_mm, dtype=np.float64)

    def write(self) -> dict[str, Any]:
        if not self.stored:
            return {}
        value: dict[str, Any] = {"bone_lengths_mm": list(self.bone_lengths_mm or ())}
        if self.source is not None:
            value["source"] = self.source
        return {"body": value}


@dataclass(frozen=True)
class Vocabulary:
    """{word: training sentences holding it} (`text.words.word_counts`): the words `text.lexicon` reads as known."""

    counts: Mapping[str, int]

    @classmethod
    def read(cls, path: Path, meta: Mapping) -> Vocabulary | None:
        vocab = meta.get("vocabulary")
        if vocab is None:
            return None
        if not (
            isinstance(vocab, dict)
            and len(vocab) <= MAX_VOCABULARY
            and all(isinstance(w, str) and type(c) is int and c >= 1 for w, c in vocab.items())
        ):
            raise CheckpointError(
                f"{path}: header field 'vocabulary' must map at most {MAX_VOCABULARY:,} words to counts >= 1"
            )
        return cls(vocab)

    def write(self) -> dict[str, Any]:
        return {"vocabulary": dict(self.counts)}


@dataclass(frozen=True)
class TrainingSummary:
    """The run's summary (`Trainer._run_summary`): epochs, steps, best_epoch, best_val (the validation losses at the
    best epoch), stopped_early, wall_seconds, the store's identity; `values` is the header value as written."""

    values: Mapping[str, Any]

    @classmethod
    def read(cls, path: Path, meta: Mapping) -> TrainingSummary | None:
        value = meta.get("training")
        if value is None:
            return None
        if not isinstance(value, dict):
            raise CheckpointError(f"{path}: header field 'training' must be an object, got {type(value).__name__}")
        return cls(value)

    @property
    def epochs(self) -> int | None:
        return self.values.get("epochs")

    @property
    def steps(self) -> int | None:
        return self.values.get("steps")

    @property
    def best_epoch(self) -> int | None:
        return self.values.get("best_epoch")

    @property
    def best_val(self) -> dict[str, float]:
        return self.values.get("best_val") or {}

    def write(self) -> dict[str, Any]:
        return {"training": dict(self.values)}


@dataclass(frozen=True, eq=False)
class ModelBundle:
    """A trained model and its typed parts (see the module docstring); `metadata` is the whole decoded header of a
    loaded file (empty for one built in memory), for the record (e.g. `weights_sha256`)."""

    model: MotionTextModel
    config: TrainConfig
    normalisation: Normalisation
    text_encoder: TextEncoderSpec
    initial_pose: InitialPose
    fps: float = DEFAULT_FPS
    length: LengthPart = LengthPart(None, "", None)
    body: Body = Body(None, stored=False, error="checkpoint: no body")
    vocabulary: Vocabulary | None = None
    training: TrainingSummary | None = None
    kinetext_version: str = __version__
    trusted: bool = False  # loaded with trust=True (--trust-checkpoint): see load_bundle
    metadata: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def kind(self) -> str:
        return self.config.model.kind


# ---- reading -----------------------------------------------------------------------------------------------------


def read_header(path: str | os.PathLike) -> dict:
    """The decoded JSON header; raises CheckpointError for anything that is not a usable kinetext checkpoint."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    return CHECKPOINT_FORMAT.read_header(path)


def load_bundle(
    path: str | os.PathLike,
    device: str | torch.device = "cpu",
    expected_kind: str | None = None,
    trust: bool = False,
) -> ModelBundle:
    """Rebuild the model (in eval mode) and every part needed to use it from one checkpoint file, upgrading an
    older file's missing parts (module docstring).

    What a checkpoint (perhaps downloaded) may make kinetext do: build a model of a known kind whose every tensor
    shape matches the header, with weights matching the header's `weights_sha256`, and name one of the offline
    text encoders (`kinetext.text.encoders.OFFLINE_ENCODERS`). Without `trust` (`--trust-checkpoint`) a file
    with no `weights_sha256` is refused, and users of the bundle (`Generator`) refuse a `bert:DIR` text
    encoder (a local folder) and a text encoder identity other than this installation's."""
    from kinetext.models.registry import build_model

    path = Path(path)
    meta = read_header(path)
    kind = meta["kind"]
    if expected_kind is not None and kind != expected_kind:
        raise CheckpointError(f"{path}: holds a {kind!r} model, expected {expected_kind!r}")
    try:
        config = TrainConfig.from_dict(meta["config"])
    except RecursionError:
        raise CheckpointError(f"{path}: config in the header is nested too deeply") from None
    except (TypeError, ValueError, AttributeError) as e:
        raise CheckpointError(f"{path}: config in the header is not understood: {e}") from None
    _check_sections(path, config)
    if config.model.kind != kind:
        raise CheckpointError(f"{path}: header kind {kind!r} disagrees with config kind {config.model.kind!r}")
    dim = config.model.feature_dim
    normalisation = Normalisation.read(path, meta, dim)
    fps = read_fps(path, meta)
    length = LengthPart.read(path, meta, fps)
    vocabulary = Vocabulary.read(path, meta)
    text_encoder = TextEncoderSpec.read(path, meta, config)
    initial_pose = InitialPose.read(path, meta, dim)
    body = Body.read(path, meta, initial_pose, normalisation)
    training = TrainingSummary.read(path, meta)
    _check_shapes(path, config)
    try:
        model = build_model(config)
    except ValueError as e:
        raise CheckpointError(f"{path}: {e}") from None
    except (TypeError, RuntimeError) as e:
        raise CheckpointError(f"{path}: config in the header does not build a {kind!r} model: {e}") from None
    weights = read_tensors(path, MODEL_PREFIX)
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0:2]
        raise CheckpointError(
            f"{path}: weights do not fit a {kind!r} model of this config: {' '.join(first)}"
        ) from None
    digest = meta.get("weights_sha256")
    if digest is None and not trust:
        raise CheckpointError(
            f"{path}: has no weights_sha256 (older or edited file), so its weights cannot be checked; pass "
            "--trust-checkpoint to load it anyway"
        )
    if digest is not None and weights_digest(weights) != digest:
        raise CheckpointError(f"{path}: weights do not match the header's checksum (corrupted or tampered)")
    model.to(device).eval()
    return ModelBundle(
        model=model,
        config=config,
        normalisation=normalisation,
        text_encoder=text_encoder,
        initial_pose=initial_pose,
        fps=fps,
        length=length,
        body=body,
        vocabulary=vocabulary,
        training=training,
        kinetext_version=meta.get("kinetext_version", "?"),
        trusted=trust,
        metadata=meta,
    )


def _check_sections(path: Path, config: TrainConfig) -> None:
    """Each section of the header's config (model, data, optim...) has its own type: `"model": [1]` is refused
    here, not an AttributeError later."""
    default = TrainConfig()
    for f in fields(TrainConfig):
        want = getattr(default, f.name)
        if is_dataclass(want) and not isinstance(getattr(config, f.name), type(want)):
            raise CheckpointError(
                f"{path}: config in the header: section {f.name!r} must be an object, got "
                f"{type(getattr(config, f.name)).__name__}"
            )


def _check_shapes(path: Path, config: TrainConfig) -> None:
    """Refuse a header config whose model does not match the file's tensor shapes before allocating anything: the
    model is built on the meta device (no memory), so a tampered `h: 100000` costs nothing."""
    from kinetext.models.registry import build_model

    try:
        with torch.device("meta"):
            expected = {k: tuple(v.shape) for k, v in build_model(config).state_dict().items()}
    except (ValueError, TypeError, RuntimeError) as e:
        raise CheckpointError(
            f"{path}: config in the header does not build a {config.model.kind!r} model: {e}"
        ) from None
    stored = stored_shapes(path, MODEL_PREFIX)
    for name, shape in expected.items():
        if stored.get(name, shape) != shape:
            raise CheckpointError(
                f"{path}: weights do not fit a {config.model.kind!r} model of this config: tensor {name!r} has shape"
                f" {list(stored[name])}, the header's config needs {list(shape)}"
            )


def _finite_numbers(d: Any, depth: int = 0) -> bool:
    """Every number in a JSON value (except under "meta") is finite; bools and strings are allowed."""
    if depth > 8:
        return False
    if isinstance(d, dict):
        return all(k == "meta" or _finite_numbers(v, depth + 1) for k, v in d.items())
    if isinstance(d, list):
        return all(_finite_numbers(v, depth + 1) for v in d)
    if isinstance(d, float):
        return bool(np.isfinite(d))
    return isinstance(d, int | str | bool) or d is None


# ---- writing -----------------------------------------------------------------------------------------------------


def save_bundle(
    path: str | os.PathLike,
    bundle: ModelBundle,
    training_state: dict | None = None,
    optimizer: torch.optim.Optimizer | None = None,
) -> Path:
    """Write the bundle's checkpoint atomically (the initial pose's values from the model's buffer, the version
    this kinetext's); with `training_state` (and `optimizer`) it can also resume training."""
    tensors = model_tensors(bundle.model)
    meta: dict[str, Any] = {
        **CHECKPOINT_FORMAT.head(),
        "kind": bundle.config.model.kind,
        "config": bundle.config.to_dict(),
        **bundle.normalisation.write(),
        **bundle.text_encoder.write(),
        **InitialPose.of_model(bundle.initial_pose.method, bundle.model).write(),
        **bundle.length.write(),
        "fps": bundle.fps,
        **bundle.body.write(),
        "weights_sha256": model_digest(tensors),
    }
    if bundle.training is not None:
        meta.update(bundle.training.write())
    if bundle.vocabulary is not None:
        meta.update(bundle.vocabulary.write())
    if training_state is not None:
        meta["training_state"] = pack_training_state(tensors, training_state, optimizer, cuda_rng=True)
    return CHECKPOINT_FORMAT.save(path, tensors, meta)


def update_training_summary(path: str | os.PathLike, summary: dict) -> Path:
    """Replace the header field "training" of an existing checkpoint (tensors and every other field kept; the
    file rewritten atomically): the trainer stamps best.safetensors with the finished run's summary."""
    return update_header(path, {"training": summary})


def update_header(path: str | os.PathLike, fields: dict) -> Path:
    """Set derived header fields (`DERIVED_FIELDS`) of an existing checkpoint, tensors and every other field kept
    (the weights and their checksum are untouched), the file rewritten atomically."""
    path = Path(path)
    unknown = set(fields) - DERIVED_FIELDS
    if unknown:
        raise ValueError(f"update_header: only {sorted(DERIVED_FIELDS)} may be set, not {sorted(unknown)}")
    read_header(path)  # a usable kinetext checkpoint, or CheckpointError
    raw = read_raw_header(path)
    tensors = read_tensors(path)
    for key, value in fields.items():
        raw[key] = json.dumps(value)
    return write_file(path, tensors, raw)


# ---- resuming ----------------------------------------------------------------------------------------------------


def load_training_state(path: str | os.PathLike, model: MotionTextModel, optimizer: torch.optim.Optimizer) -> dict:
    """Restore weights, optimizer moments and the torch RNG from a `latest` checkpoint; return its training state."""
    meta = read_header(path)
    if "training_state" not in meta:
        raise CheckpointError(f"{path}: has no training state (only `latest` checkpoints can be resumed)")
    state = meta["training_state"]
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: training_state must be an object, got {type(state).__name__}")
    for key, kind in (("scheduler", dict), ("optimizer_groups", list)):
        if not isinstance(state.get(key), kind):
            raise CheckpointError(
                f"{path}: training_state lacks {key!r} (or it is not a{'n object' if kind is dict else ' list'}); "
                "it cannot be resumed"
            )
    try:
        model.load_state_dict(read_tensors(path, MODEL_PREFIX), strict=True)
        optimizer.load_state_dict({"state": optimizer_moments(path), "param_groups": state["optimizer_groups"]})
        rng = read_tensors(path, RNG_PREFIX)
        torch.set_rng_state(rng["torch"])
    except (KeyError, ValueError, TypeError, RuntimeError) as e:
        if isinstance(e, CheckpointError):
            raise
        detail = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise CheckpointError(f"{path}: its training state cannot be restored ({type(e).__name__}: {detail})") from None
    if torch.cuda.is_available():
        cuda = [rng[k] for k in sorted(rng) if k.startswith("cuda")]
        if cuda:
            torch.cuda.set_rng_state_all(cuda)
    return state
