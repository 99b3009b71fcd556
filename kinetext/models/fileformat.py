"""The one file format of kinetext's model files: safetensors (no pickle) with a JSON header.

Each header value is one JSON document (safetensors metadata holds strings); the header names its `format` and
`format_version`. Three formats share it: the paper model's checkpoint (`kinetext.models.bundle`), the motion
tokenizer (`kinetext.models.rvq`) and the token generator (`kinetext.models.masked`). This module holds what they
share: reading a header (a regular file, readable safetensors, the right format and version, valid JSON, the
required fields; every refusal a one-line `CheckpointError` naming the file), reading tensors, the weights'
SHA-256 digest, the optimiser / RNG tensors of a resumable file, and the atomic write (safetensors' own errors
become OSError).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from kinetext import __version__
from kinetext.atomic import atomic_path

MODEL_PREFIX = "model."
OPTIM_PREFIX = "optim."
RNG_PREFIX = "rng."


class CheckpointError(ValueError):
    """A model file cannot be used: wrong format, version or kind, truncated or inconsistent. Names the file."""


def one_line(e: BaseException) -> str:
    """The first line of an exception's message (its type name when it has none), at most 160 characters."""
    text = str(e).strip()
    return text.splitlines()[0][:160] if text else type(e).__name__


def weights_digest(weights: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the model tensors (name, dtype, shape, bytes; sorted by name): detects flipped bytes."""
    h = hashlib.sha256()
    for name in sorted(weights):
        t = weights[name].detach().to("cpu").contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def model_tensors(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The model's state as the file's `model.` tensors (CPU copies)."""
    return {MODEL_PREFIX + k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}


def model_digest(tensors: dict[str, torch.Tensor]) -> str:
    """`weights_digest` of the `model.` tensors of a file's tensors."""
    return weights_digest({k[len(MODEL_PREFIX) :]: v for k, v in tensors.items() if k.startswith(MODEL_PREFIX)})


def pack_training_state(
    tensors: dict[str, torch.Tensor],
    training_state: dict,
    optimizer: torch.optim.Optimizer | None,
    cuda_rng: bool = False,
) -> dict:
    """The header's `training_state`: `training_state` plus the optimiser's parameter groups; the optimiser moments
    and the torch RNG state (and, with `cuda_rng`, every CUDA device's) are added to `tensors`."""
    state = dict(training_state)
    if optimizer is not None:
        sd = optimizer.state_dict()
        state["optimizer_groups"] = sd["param_groups"]
        for pid, param_state in sd["state"].items():
            for key, value in param_state.items():
                t = value if torch.is_tensor(value) else torch.tensor(value)
                tensors[f"{OPTIM_PREFIX}{pid}.{key}"] = t.detach().to("cpu").contiguous().clone()
    tensors[RNG_PREFIX + "torch"] = torch.get_rng_state()
    if cuda_rng and torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"{RNG_PREFIX}cuda{i}"] = s
    return state


def optimizer_moments(path: str | os.PathLike) -> dict[int, dict[str, torch.Tensor]]:
    """The `optim.` tensors of a resumable file, per parameter id, as `Optimizer.load_state_dict` takes them."""
    per_param: dict[int, dict[str, torch.Tensor]] = {}
    for key, t in read_tensors(path, OPTIM_PREFIX).items():
        pid, name = key.split(".", 1)
        per_param.setdefault(int(pid), {})[name] = t
    return per_param


def write_file(path: str | os.PathLike, tensors: dict[str, torch.Tensor], raw: dict[str, str]) -> Path:
    """Write tensors and a header of JSON strings atomically (mkstemp's 0o600, as always); safetensors' own
    SafetensorError (disk full, no permission), which is not an OSError, is raised as one."""
    path = Path(path)
    with atomic_path(path, suffix=".tmp", mode=None) as tmp:
        try:
            save_file(tensors, tmp, metadata=raw)
        except Exception as e:
            if isinstance(e, OSError):
                raise
            raise OSError(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else '?'}") from None
    return path


def read_raw_header(path: str | os.PathLike) -> dict[str, str]:
    """The undecoded header (JSON strings) of a file already checked by `FileFormat.read_header`."""
    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata() or {})


def read_tensors(path: str | os.PathLike, prefix: str = "") -> dict[str, torch.Tensor]:
    """The tensors whose names start with `prefix` (the prefix cut off)."""
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k[len(prefix) :]: f.get_tensor(k) for k in f.keys() if k.startswith(prefix)}  # noqa: SIM118
    except Exception as e:
        raise CheckpointError(f"{path}: cannot read tensors (truncated or corrupt?): {one_line(e)}") from None


def stored_shapes(path: str | os.PathLike, prefix: str = MODEL_PREFIX) -> dict[str, tuple[int, ...]]:
    """The shapes of the tensors under `prefix`, read from the file's index (no tensor is loaded)."""
    try:
        with safe_open(str(path), framework="pt") as f:
            return {
                k[len(prefix) :]: tuple(f.get_slice(k).get_shape())
                for k in f.keys()  # noqa: SIM118 (a safe_open handle is not a dict)
                if k.startswith(prefix)
            }
    except Exception as e:
        raise CheckpointError(f"{path}: cannot read tensors (truncated or corrupt?): {one_line(e)}") from None


def check_tensor_shapes(path: str | os.PathLike, expected: dict[str, tuple[int, ...]]) -> None:
    """The file's `model.` tensors are exactly `expected` (names and shapes), before any of them is read."""
    stored = stored_shapes(path)
    if set(stored) != set(expected):
        names = sorted(set(expected) - set(stored))[:3] or sorted(set(stored) - set(expected))[:3]
        raise CheckpointError(f"{path}: tensors do not match the header's config (e.g. {names})")
    for name, shape in expected.items():
        if stored[name] != shape:
            raise CheckpointError(
                f"{path}: tensor {name!r} has shape {list(stored[name])}, the header's config needs {list(shape)}"
            )


def check_digest(path: str | os.PathLike, weights: dict[str, torch.Tensor], digest: object) -> None:
    if weights_digest(weights) != digest:
        raise CheckpointError(f"{path}: weights do not match the header's checksum (corrupted or tampered)")


class _NoRandomValues(torch.overrides.TorchFunctionMode):
    """Inside `model_shapes` (the meta device): random factories (`randn`, `rand`) give empty tensors, a tensor
    times a number is a tensor of its shape, and the in-place initialisers (`normal_`, `uniform_`, ...) do nothing.
    Meta tensors hold no values, and torch's meta versions of these import torch._dynamo (2.4 s of a cold start)."""

    FACTORIES = frozenset({"randn", "rand"})
    INITIALISERS = frozenset(
        {"normal_", "uniform_", "trunc_normal_", "kaiming_uniform_", "kaiming_normal_", "xavier_uniform_",
         "xavier_normal_", "orthogonal_", "zero_", "fill_", "ones_", "zeros_"}
    )  # fmt: skip

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        if name in self.FACTORIES and func in (torch.randn, torch.rand):
            return torch.empty(*args, dtype=kwargs.get("dtype"), device="meta")
        scaled = name in ("mul", "div") and len(args) == 2 and isinstance(args[1], int | float) and not kwargs
        if scaled and isinstance(args[0], torch.Tensor) and args[0].is_meta:
            return torch.empty(args[0].shape, dtype=args[0].dtype, device="meta")
        if name in self.INITIALISERS:
            target = args[0] if args else kwargs.get("tensor", kwargs.get("self"))  # torch.nn.init passes tensor=
            if isinstance(target, torch.Tensor) and target.is_meta:
                return target
        return func(*args, **kwargs)


def model_shapes(build: Callable[[], torch.nn.Module]) -> dict[str, tuple[int, ...]]:
    """{tensor name: shape} of the model `build()` makes, built on the meta device (nothing allocated, nothing
    initialised)."""
    with torch.device("meta"), _NoRandomValues():
        return {k: tuple(v.shape) for k, v in build().state_dict().items()}


def load_weights(path: str | os.PathLike, build: Callable[[], torch.nn.Module], digest: object) -> torch.nn.Module:
    """The model `build()` makes, with the file's weights (eval mode): its tensor names and shapes checked on the
    meta device first (nothing allocated), the weights against the header's `digest`."""
    expected = model_shapes(build)
    check_tensor_shapes(path, expected)
    weights = read_tensors(path, MODEL_PREFIX)
    check_digest(path, weights, digest)
    model = build()
    model.load_state_dict(weights, strict=True)
    return model.eval()


def restore_training_state(
    path: str | os.PathLike,
    meta: dict,
    loaded: torch.nn.Module,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
) -> dict:
    """Resume from a `latest` file whose header `meta` and model `loaded` were read and checked: `model` gets the
    weights, `optimizer` its moments and groups, torch its RNG state; returns the header's training state."""
    state = meta.get("training_state")
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: has no training state (only `latest.safetensors` can be resumed)")
    model.load_state_dict(loaded.state_dict(), strict=True)
    try:
        optimizer.load_state_dict({"state": optimizer_moments(path), "param_groups": state["optimizer_groups"]})
    except (KeyError, ValueError, TypeError) as e:
        raise CheckpointError(f"{path}: optimizer state does not fit this model: {one_line(e)}") from None
    rng = read_tensors(path, RNG_PREFIX)
    if "torch" not in rng:
        raise CheckpointError(f"{path}: training state lacks the torch RNG state")
    torch.set_rng_state(rng["torch"])
    return state


@dataclass(frozen=True)
class FileFormat:
    """One format of the family: its header's `format` / `format_version`, the fields every file of it holds, and
    the words its one-line errors use."""

    name: str  # the header field "format"
    version: int  # the header field "format_version" this kinetext reads (and writes)
    noun: str  # "not a kinetext {noun}"
    version_noun: str  # "{version_noun} format version 2 ..."
    regular: str  # what a non-regular file is called (kinetext.io.textfile.require_regular)
    file_noun: str = "file"  # "not a readable safetensors {file_noun}"
    required: tuple[str, ...] = ()  # header fields every file must have

    def head(self) -> dict[str, Any]:
        """The first header fields of a file written now: format, version, this kinetext's version."""
        return {"format": self.name, "format_version": self.version, "kinetext_version": __version__}

    def save(self, path: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
        """Write `tensors` and the header `meta` (each value JSON-encoded) atomically."""
        return write_file(path, tensors, {k: json.dumps(v) for k, v in meta.items()})

    def holds(self, path: str | os.PathLike) -> bool:
        """Whether `path` is a regular safetensors file whose header names this format (reads the header only)."""
        p = Path(path)
        if not p.is_file():
            return False
        try:
            with safe_open(str(p), framework="pt") as f:
                return (f.metadata() or {}).get("format") == json.dumps(self.name)
        except Exception:  # not safetensors: its own loader says why
            return False

    def read_header(self, path: str | os.PathLike) -> dict:
        """The decoded JSON header: a regular, readable safetensors file of this format and version, whose every
        value is valid JSON, holding the required fields; else CheckpointError (one line, naming the file)."""
        path = Path(path)
        from kinetext.io.textfile import require_regular

        try:
            require_regular(path, self.regular)  # a FIFO would make safetensors wait for ever
        except ValueError as e:
            raise CheckpointError(one_line(e)) from None
        try:
            with safe_open(str(path), framework="pt") as f:
                raw = f.metadata() or {}
        except Exception as e:  # safetensors raises its own error types for truncated or garbled files
            raise CheckpointError(
                f"{path}: not a readable safetensors {self.file_noun} (truncated or corrupt?): {one_line(e)}"
            ) from None
        if raw.get("format") != json.dumps(self.name):
            raise CheckpointError(
                f"{path}: not a kinetext {self.noun} (header field 'format' is {raw.get('format')!r:.60})"
            )
        try:
            meta = {k: json.loads(v) for k, v in raw.items()}
        except json.JSONDecodeError as e:
            raise CheckpointError(f"{path}: header is not valid JSON ({e.msg})") from None
        except RecursionError:
            raise CheckpointError(f"{path}: header JSON is nested too deeply") from None
        except ValueError as e:  # e.g. a 5,000-digit number
            raise CheckpointError(f"{path}: header is not valid JSON ({str(e)[:80]})") from None
        version = meta.get("format_version")
        if isinstance(version, bool) or version != self.version:
            raise CheckpointError(
                f"{path}: {self.version_noun} format version {str(version)[:20]} (kinetext "
                f"{str(meta.get('kinetext_version'))[:20]}), this kinetext {__version__} reads version "
                f"{self.version} only"
            )
        for key in self.required:
            if key not in meta:
                raise CheckpointError(f"{path}: header lacks field {key!r}")
        return meta
