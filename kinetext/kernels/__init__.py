"""Fast paths for the model's modules, behind one dispatch point and one switch.

The modules in kinetext/models are the one definition of the model (the reference path: module by module,
differentiated by autograd). The kernels here compute the same maths faster: `recurrent.py` (GRU / LSTM with a
hand-written backward through time, and the LSTM recurrence without autograd), `decoder.py` (the hierarchical
decoder's unrolled unit as batched products, with and without its hand-written backward) and, optionally,
`native.py` + `gates.cpp` (the gate steps of those kernels fused in C++).

`fast_path(module, like)` is the only way in: it returns a callable standing for `module`'s forward only when
the switch allows it, the kernel applies to `like` (the input's device, dtype and grad mode) and the module's
structure is exactly the one the kernel implements (layer types and order, activation type and slope, equal
stream widths, single-layer GRU, no hooks ...); otherwise None, and the caller runs the module itself. A module
whose structure differs is reported once per reason with a `KernelFallbackWarning`.

The switch: `KINETEXT_KERNELS` = `reference` (no kernels), `python` (the kernels, gate steps as PyTorch
operations) or `native` (the kernels with the C++ gate steps; builds them on first use). Unset: `native` when the
C++ steps are already built on this machine (`python -m kinetext.kernels.native`), else `python`. `use(mode)`
sets it for a block of code (tests, benchmarks).
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings
from collections.abc import Callable, Iterator

import torch
from torch import Tensor, nn

from kinetext.kernels import native

MODES = ("reference", "python", "native")
ENV = "KINETEXT_KERNELS"


class KernelFallbackWarning(UserWarning):
    """A module's structure is not the one its kernel implements: it runs module by module instead."""


_state = threading.local()
_default: list[str] = []
_warned: set[str] = set()


def _check(value: str, where: str) -> str:
    if value not in MODES:
        raise ValueError(f"{where}={value!r}: expected one of {', '.join(MODES)}")
    return value


def mode() -> str:
    """The kernels in effect: `use()`'s if inside one, else `$KINETEXT_KERNELS`, else the fastest already built."""
    override = getattr(_state, "mode", None)
    if override is not None:
        return override
    env = os.environ.get(ENV)
    if env:
        return _check(env, ENV)
    if not _default:
        _default.append("native" if native.built() else "python")
    return _default[0]


@contextlib.contextmanager
def use(kernels: str) -> Iterator[None]:
    """Run a block with the given kernels (`reference`, `python` or `native`), in this thread."""
    previous = getattr(_state, "mode", None)
    _state.mode = _check(kernels, "kernels")
    try:
        yield
    finally:
        _state.mode = previous


def gate_steps(like: Tensor) -> object | None:
    """The fused C++ gate steps for tensors like `like` (float32 on CPU, switch at `native`), else None."""
    if mode() != "native" or like.dtype != torch.float32 or like.device.type != "cpu":
        return None
    return native.gates()


def warn_fallback(module: nn.Module, reason: str) -> None:
    key = f"{type(module).__qualname__}: {reason}"
    if key not in _warned:
        _warned.add(key)
        warnings.warn(
            f"kinetext.kernels: {key}; not the structure its kernel implements, so it runs module by module "
            "(the reference path, slower but exact)",
            KernelFallbackWarning,
            stacklevel=3,
        )


def fast_path(module: nn.Module, like: Tensor) -> Callable | None:
    """The kernel standing for `module`'s forward for inputs like `like`, or None: run the module itself.

    - `nn.LSTM`: `f(x) -> outputs` (training on CPU: hand-written backward; without autograd: the plain recurrence)
    - `nn.ModuleList` of `nn.GRU`s of equal shapes: `f([x, ...]) -> [outputs, ...]` (training on CPU)
    - `nn.GRU`: `f(x) -> outputs` (training on CPU with the C++ gate steps only: ATen's GRU is faster otherwise)
    - a hierarchical two-stream decoder (kinetext.models.hierarchical): `f(codes, initial_pose, n_frames)`
    """
    if mode() == "reference" or torch.jit.is_scripting():
        return None
    from kinetext.kernels import decoder, recurrent

    training = torch.is_grad_enabled()
    if training and like.device.type != "cpu":
        return None  # training on other devices: the modules and autograd (cuDNN's recurrences on GPUs)
    if isinstance(module, (nn.RNNBase, nn.ModuleList)):
        if not training and not isinstance(module, nn.LSTM):
            return None  # without autograd the GRUs' own kernels are used
        reason = recurrent.mismatch(module)
        if reason is not None:
            warn_fallback(module, reason)
            return None
        gate_kernels = gate_steps(like) if training else None
        if isinstance(module, nn.GRU) and gate_kernels is None:
            return None  # one GRU: the hand-written kernel beats ATen's only with the fused steps
        return recurrent.path(module, gate_kernels, training)
    reason = decoder.mismatch(module)
    if reason is not None:
        warn_fallback(module, reason)
        return None
    return decoder.path(module, gate_steps(like) if training else None, training)
