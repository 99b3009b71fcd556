"""Checkpoints (docs/design.md section 5): one .safetensors file, weights + a JSON header; no pickle anywhere.

The safetensors `metadata` (string values) holds: the format and its version, the kinetext version, the model
kind, the full config, the normalisation statistics, the text encoder (spec, identity, K), the default initial
pose (how it was chosen; its values are also the `default_initial_pose` buffer), the length model, the body's bone
lengths (`body`, kinetext.training.body; absent in older checkpoints), and, in the
resumable `latest` checkpoint only, the training state (epoch, step, sampler position, early-stopping record,
optimizer hyper-parameters and scheduler state as JSON; optimizer moments and RNG states as tensors).
`load_checkpoint(path)` rebuilds the model from the header alone.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from kinetext import __version__
from kinetext.atomic import atomic_path
from kinetext.config import TrainConfig
from kinetext.models.base import MotionTextModel

FORMAT = "kinetext-checkpoint"
FORMAT_VERSION = 1
MODEL_PREFIX = "model."
OPTIM_PREFIX = "optim."
RNG_PREFIX = "rng."


class CheckpointError(ValueError):
    """A checkpoint cannot be used: wrong format, version or kind, truncated or inconsistent. Names the file."""


@dataclass
class Checkpoint:
    model: MotionTextModel
    config: TrainConfig
    mean: np.ndarray  # (64,) normalisation statistics of the training split
    std: np.ndarray
    text_encoder: dict  # {"spec", "identity", "dim"}
    initial_pose: dict  # {"method", "values" (normalised 64)}
    length_model: dict | None
    kinetext_version: str
    fps: float | None = None
    metadata: dict = field(default_factory=dict)  # the whole decoded header
    # the run's summary (`save_checkpoint(training_summary=...)`): epochs, steps, best_epoch, best_val (the
    # validation losses at the best epoch), wall_seconds, stopped_early, store identity; None in older files
    training: dict | None = None
    trusted: bool = False  # loaded with trust=True (--trust-checkpoint): see load_checkpoint
    # {word: training sentences holding it} (`text.words.word_counts`), for `text.lexicon`; None in older files
    vocabulary: dict[str, int] | None = None

    @property
    def kind(self) -> str:
        return self.config.model.kind


def weights_digest(weights: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the model tensors (name, dtype, shape, bytes; sorted by name): detects flipped bytes."""
    h = hashlib.sha256()
    for name in sorted(weights):
        t = weights[name].detach().to("cpu").contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def save_checkpoint(
    path: str | os.PathLike,
    model: MotionTextModel,
    config: TrainConfig,
    mean: np.ndarray,
    std: np.ndarray,
    text_encoder: dict,
    initial_pose_method: str,
    length_model: dict | None = None,
    fps: float | None = None,
    body: dict | None = None,
    training_state: dict | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    training_summary: dict | None = None,
    vocabulary: dict[str, int] | None = None,
) -> Path:
    """Write a checkpoint atomically; with `training_state`/`optimizer` it can also resume training.
    `training_summary` (JSON-able) is stored as the header field "training" (`Checkpoint.training`)."""
    path = Path(path)
    tensors = {MODEL_PREFIX + k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kinetext_version": __version__,
        "kind": config.model.kind,
        "config": config.to_dict(),
        "stats": {"mean": [float(v) for v in mean], "std": [float(v) for v in std]},
        "text_encoder": text_encoder,
        "initial_pose": {
            "method": initial_pose_method,
            "values": [float(v) for v in model.default_initial_pose.detach().cpu()],
        },
        "length_model": length_model,
        "fps": fps,
        **({"body": body} if body is not None else {}),  # kinetext.training.body: the fixed bone lengths
        "weights_sha256": weights_digest({k[len(MODEL_PREFIX) :]: v for k, v in tensors.items()}),
    }
    if training_summary is not None:
        meta["training"] = training_summary
    if vocabulary is not None:
        meta["vocabulary"] = vocabulary
    if training_state is not None:
        state = dict(training_state)
        if optimizer is not None:
            sd = optimizer.state_dict()
            state["optimizer_groups"] = sd["param_groups"]
            for pid, param_state in sd["state"].items():
                for key, value in param_state.items():
                    t = value if torch.is_tensor(value) else torch.tensor(value)
                    tensors[f"{OPTIM_PREFIX}{pid}.{key}"] = t.detach().to("cpu").contiguous().clone()
        tensors[RNG_PREFIX + "torch"] = torch.get_rng_state()
        if torch.cuda.is_available():
            for i, s in enumerate(torch.cuda.get_rng_state_all()):
                tensors[f"{RNG_PREFIX}cuda{i}"] = s
        meta["training_state"] = state
    with atomic_path(path, suffix=".tmp", mode=None) as tmp:  # mode None: mkstemp's 0o600, as always
        try:
            save_file(tensors, tmp, metadata={k: json.dumps(v) for k, v in meta.items()})
        except Exception as e:  # safetensors' own SafetensorError (disk full, no permission) is not an OSError
            if isinstance(e, OSError):
                raise
            raise OSError(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else '?'}") from None
    return path


def read_header(path: str | os.PathLike) -> dict:
    """The decoded JSON header; raises CheckpointError for anything that is not a usable kinetext checkpoint."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    from kinetext.io.textfile import require_regular

    try:
        require_regular(path, "checkpoint")  # a FIFO would make safetensors wait for ever
    except ValueError as e:
        raise CheckpointError(str(e)) from None
    try:
        with safe_open(str(path), framework="pt") as f:
            raw = f.metadata() or {}
    except Exception as e:  # safetensors raises its own error types for truncated or garbled files
        raise CheckpointError(f"{path}: not a readable safetensors checkpoint (truncated or corrupt?): {e}") from None
    if raw.get("format") != json.dumps(FORMAT):
        raise CheckpointError(f"{path}: not a kinetext checkpoint (header field 'format' is {raw.get('format')!r})")
    try:
        meta = {k: json.loads(v) for k, v in raw.items()}
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: header is not valid JSON ({e.msg})") from None
    except RecursionError:
        raise CheckpointError(f"{path}: header JSON is nested too deeply") from None
    except ValueError as e:  # e.g. a 5,000-digit number
        raise CheckpointError(f"{path}: header is not valid JSON ({str(e)[:80]})") from None
    version = meta.get("format_version")
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {meta.get('format_version')!r} (kinetext "
            f"{meta.get('kinetext_version')}), this kinetext {__version__} reads version {FORMAT_VERSION} only"
        )
    for key in ("kind", "config", "stats", "text_encoder", "initial_pose"):
        if key not in meta:
            raise CheckpointError(f"{path}: header lacks field {key!r}")
    return meta


def read_tensors(path: str | os.PathLike, prefix: str = "") -> dict[str, torch.Tensor]:
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k[len(prefix) :]: f.get_tensor(k) for k in f.keys() if k.startswith(prefix)}  # noqa: SIM118
    except Exception as e:
        raise CheckpointError(f"{path}: cannot read tensors (truncated or corrupt?): {e}") from None


def load_checkpoint(
    path: str | os.PathLike,
    device: str | torch.device = "cpu",
    expected_kind: str | None = None,
    trust: bool = False,
) -> Checkpoint:
    """Rebuild the model (in eval mode) and everything needed to use it from one checkpoint file.

    What a checkpoint (perhaps downloaded) may make kinetext do: build a model of a known kind whose every tensor
    shape matches the header, with weights matching the header's `weights_sha256`, and name one of the offline
    text encoders (`kinetext.text.encoders.OFFLINE_ENCODERS`). Without `trust` (`--trust-checkpoint`) a file
    with no `weights_sha256` is refused, and users of the checkpoint (`Generator`) refuse a `bert:DIR` text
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
    _check_header(path, meta, config)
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
    return Checkpoint(
        model=model,
        config=config,
        mean=np.asarray(meta["stats"]["mean"], dtype=np.float32),
        std=np.asarray(meta["stats"]["std"], dtype=np.float32),
        text_encoder=meta["text_encoder"],
        initial_pose=meta["initial_pose"],
        length_model=meta.get("length_model"),
        kinetext_version=meta.get("kinetext_version", "?"),
        fps=meta.get("fps"),
        metadata=meta,
        training=meta.get("training"),
        trusted=trust,
        vocabulary=meta.get("vocabulary"),
    )


def update_training_summary(path: str | os.PathLike, summary: dict) -> Path:
    """Replace the header field "training" of an existing checkpoint (tensors and every other field kept; the
    file rewritten atomically): the trainer stamps best.safetensors with the finished run's summary."""
    return update_header(path, {"training": summary})


DERIVED_FIELDS = {"training", "body", "length_model", "vocabulary"}  # header fields computed from the run or data


def update_header(path: str | os.PathLike, fields: dict) -> Path:
    """Set derived header fields (`DERIVED_FIELDS`) of an existing checkpoint, tensors and every other field kept
    (the weights and their checksum are untouched), the file rewritten atomically."""
    path = Path(path)
    unknown = set(fields) - DERIVED_FIELDS
    if unknown:
        raise ValueError(f"update_header: only {sorted(DERIVED_FIELDS)} may be set, not {sorted(unknown)}")
    read_header(path)  # a usable kinetext checkpoint, or CheckpointError
    with safe_open(str(path), framework="pt") as f:
        raw = dict(f.metadata() or {})
    tensors = read_tensors(path)
    for key, value in fields.items():
        raw[key] = json.dumps(value)
    with atomic_path(path, suffix=".tmp", mode=None) as tmp:
        save_file(tensors, tmp, metadata=raw)
    return path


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
    try:
        with safe_open(str(path), framework="pt") as f:
            stored = {
                k[len(MODEL_PREFIX) :]: tuple(f.get_slice(k).get_shape())
                for k in f.keys()  # noqa: SIM118 (a safe_open handle is not a dict)
                if k.startswith(MODEL_PREFIX)
            }
    except Exception as e:
        raise CheckpointError(f"{path}: cannot read tensors (truncated or corrupt?): {e}") from None
    for name, shape in expected.items():
        if stored.get(name, shape) != shape:
            raise CheckpointError(
                f"{path}: weights do not fit a {config.model.kind!r} model of this config: tensor {name!r} has shape"
                f" {list(stored[name])}, the header's config needs {list(shape)}"
            )


def _check_header(path: Path, meta: dict, config: TrainConfig) -> None:
    """Header fields that must agree with each other before any weights are read."""
    dim = config.model.feature_dim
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
    fps = meta.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 1000):
        raise CheckpointError(f"{path}: header field 'fps' must be a number in (0, 1000], got {str(fps)[:40]!r}")
    if meta.get("length_model") is not None and not _finite_numbers(meta["length_model"]):
        raise CheckpointError(f"{path}: the length model in the header holds non-finite or non-numeric values")
    # every other length-model value is checked by LengthModel.from_dict where it is used (Generator): a
    # checkpoint with an unusable one still generates given a length, and never an unbounded default one
    _check_body(path, meta.get("body"))
    vocab = meta.get("vocabulary")
    if vocab is not None and not (
        isinstance(vocab, dict)
        and len(vocab) <= MAX_VOCABULARY
        and all(isinstance(w, str) and type(c) is int and c >= 1 for w, c in vocab.items())
    ):
        raise CheckpointError(
            f"{path}: header field 'vocabulary' must map at most {MAX_VOCABULARY:,} words to counts >= 1"
        )
    enc = meta["text_encoder"]
    if not isinstance(enc, dict) or not {"spec", "identity", "dim"} <= set(enc):
        raise CheckpointError(f"{path}: text encoder in the header needs spec, identity and dim")
    if enc["dim"] != config.model.text_dim:
        raise CheckpointError(
            f"{path}: text encoder dim {enc['dim']!r} in the header disagrees with the model's K"
            f" = {config.model.text_dim}"
        )
    pose = meta["initial_pose"]
    if not isinstance(pose, dict) or not isinstance(pose.get("values"), list) or len(pose["values"]) != dim:
        raise CheckpointError(f"{path}: initial pose in the header must hold {dim} values")
    if not all(
        isinstance(v, int | float) and not isinstance(v, bool) and abs(v) <= MAX_NORMALISED for v in pose["values"]
    ):
        raise CheckpointError(
            f"{path}: initial pose in the header must hold finite normalised values of at most {MAX_NORMALISED:g}"
        )


MAX_NORMALISED = 1e3  # a normalised feature (in training-set stds) beyond this is not a pose
MAX_STAT = 1e6  # feature means/stds (mm, mm per frame, radians): 1 km is not a body
MIN_STAT_STD = 1e-6
MIN_BONE_MM, MAX_BONE_MM = 1.0, 1000.0  # the longest human bone (femur) is ~500 mm


def _check_sections(path: Path, config: TrainConfig) -> None:
    """Each section of the header's config (model, data, optim...) has its own type: `"model": [1]` is refused
    here, not an AttributeError later."""
    from dataclasses import fields, is_dataclass

    default = TrainConfig()
    for f in fields(TrainConfig):
        want = getattr(default, f.name)
        if is_dataclass(want) and not isinstance(getattr(config, f.name), type(want)):
            raise CheckpointError(
                f"{path}: config in the header: section {f.name!r} must be an object, got "
                f"{type(getattr(config, f.name)).__name__}"
            )


def _check_body(path: Path, body: object) -> None:
    """The header's `body` (kinetext.training.body): NUM_BONES bone lengths, numbers in MIN..MAX_BONE_MM."""
    if body is None:
        return
    from kinetext.motion.skeleton_fit import NUM_BONES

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


MAX_VOCABULARY = 200_000  # words in a header vocabulary (a training corpus has thousands)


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
        optim_t = read_tensors(path, OPTIM_PREFIX)
        per_param: dict[int, dict[str, torch.Tensor]] = {}
        for key, t in optim_t.items():
            pid, name = key.split(".", 1)
            per_param.setdefault(int(pid), {})[name] = t
        optimizer.load_state_dict({"state": per_param, "param_groups": state["optimizer_groups"]})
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
