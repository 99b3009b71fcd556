"""The fused C++ gate steps (kinetext/kernels/gates.cpp via kernels/native.py, KINETEXT_KERNELS=native): built
here, equal to the PyTorch operations they replace (outputs and every gradient, on the kernels' real strided
layouts), clear errors, the fallback when they cannot be built, and the default that uses them only once built."""

from __future__ import annotations

import logging
import os
import shutil

import pytest
import torch

from kinetext import kernels
from kinetext.kernels import native
from kinetext.kernels.recurrent import GRUSequence, LSTMSequence

needs_compiler = pytest.mark.skipif(shutil.which("c++") is None, reason="no C++ compiler: the fallback runs instead")


@pytest.fixture
def fresh_state(monkeypatch):
    """native's per-process state, emptied for the test and restored after it."""
    monkeypatch.setattr(native, "_loaded", {})


@needs_compiler
def test_kernels_build_and_transpose_exactly():
    ops = native.gates()
    assert ops is not None, "the fused gate kernels failed to build (see the logged reason)"
    # 16 x 16 register blocks in 32 x 128 tiles (AVX-512) with scalar edges, or 32 x 32 scalar tiles: sizes below,
    # at and past every block and tile edge; the last two are over 1 MiB, the first of them with dst rows a
    # multiple of 16 floats (streaming stores)
    shapes = [(3, 70, 45), (2, 16, 16), (1, 64, 64), (2, 130, 97), (1, 15, 17), (4, 1, 33), (1, 256, 48)]
    for shape in [*shapes, (1, 512, 528), (2, 520, 512)]:
        w = torch.randn(shape)
        out = torch.empty(shape[0], shape[2], shape[1])
        ops.transpose_into(w, out)
        assert torch.equal(out, w.transpose(1, 2)), shape


def run_sequence(fn, x, weights, enabled):
    leaves = [t.detach().clone().requires_grad_() for t in (x, *weights)]
    out = fn.apply(*leaves, native.gates() if enabled else None)
    w = torch.linspace(-1, 1, out.numel()).view_as(out)
    (out * w).sum().backward()
    return out.detach(), [t.grad for t in leaves]


@needs_compiler
@pytest.mark.parametrize(("fn", "gates"), [(GRUSequence, 3), (LSTMSequence, 4)])
def test_fused_steps_equal_the_pytorch_operations(fn, gates):
    g = torch.Generator().manual_seed(0)
    s, t, i, b, c = 2, 7, 5, 6, 9
    x = torch.randn(s, t, i, b, generator=g) * 2  # large enough to reach the saturating parts of the gates
    weights = [torch.randn(s, gates * c, n, generator=g) for n in (i, c)]
    weights += [torch.randn(s, gates * c, generator=g) for _ in range(2)]
    fused_out, fused_grads = run_sequence(fn, x, weights, True)
    ref_out, ref_grads = run_sequence(fn, x, weights, False)
    assert ref_out.abs().max() > 0.5
    torch.testing.assert_close(fused_out, ref_out, rtol=1e-5, atol=2e-6)
    for a, r in zip(fused_grads, ref_grads, strict=True):
        torch.testing.assert_close(a, r, rtol=1e-4, atol=1e-5)


@needs_compiler
def test_bad_operands_give_a_clear_error():
    ops = native.gates()
    h, gates, bias = torch.zeros(2, 4, 3), torch.zeros(2, 12, 3), torch.zeros(2, 12)
    with pytest.raises(RuntimeError, match=r"operand .* has shape"):  # h_new has 5 rows, not 4
        ops.gru_forward(gates, gates, bias, bias, h, torch.zeros(2, 8, 3), h, h, torch.zeros(2, 5, 3), 1)
    with pytest.raises(RuntimeError, match=r"b_ih: expected a float32 \(S, 12\) bias"):
        ops.gru_forward(gates, gates, torch.zeros(2, 9), bias, h, torch.zeros(2, 8, 3), h, h, h, 1)
    with pytest.raises(RuntimeError, match="float32"):
        ops.transpose_into(torch.zeros(1, 2, 3, dtype=torch.float64), torch.zeros(1, 3, 2, dtype=torch.float64))


def test_default_uses_them_only_once_built(monkeypatch):
    monkeypatch.delenv("KINETEXT_KERNELS", raising=False)
    for built, expected in ((False, "python"), (True, "native")):
        monkeypatch.setattr(kernels, "_default", [])
        monkeypatch.setattr(native, "built", lambda b=built: b)
        assert kernels.mode() == expected
    monkeypatch.setattr(native, "_build", lambda: pytest.fail("the default must not build"))
    monkeypatch.setattr(native, "_loaded", {})
    monkeypatch.setattr(kernels, "_default", ["python"])
    assert kernels.gate_steps(torch.zeros(1)) is None


def test_build_failure_falls_back_with_one_logged_reason(fresh_state, monkeypatch, caplog):
    def broken():
        raise RuntimeError("Error building extension 'kinetext_gates'\ng++: not found")

    monkeypatch.setattr(native, "_build", broken)
    with caplog.at_level(logging.WARNING, logger="kinetext.kernels.native"), kernels.use("native"):
        assert kernels.gate_steps(torch.zeros(1)) is None
        assert native.gates() is None  # decided once per process
    assert [r.getMessage() for r in caplog.records] == [
        "kinetext: fused gate kernels unavailable, using PyTorch operations (g++: not found)"
    ]


def test_only_float32_on_cpu_in_native_mode_uses_them():
    with kernels.use("native"):
        assert kernels.gate_steps(torch.zeros(1, dtype=torch.float64)) is None
    with kernels.use("python"):
        assert kernels.gate_steps(torch.zeros(1)) is None


def test_a_stale_build_lock_is_cleared(fresh_state, tmp_path, monkeypatch):
    """A build killed mid-way leaves torch's lock file behind; the next build must not wait on it for ever."""
    monkeypatch.setenv("KINETEXT_NATIVE_CACHE", str(tmp_path))
    path = native.build_dir()
    path.mkdir(parents=True)
    lock = path / "lock"
    lock.write_text("")
    old = lock.stat().st_mtime - 2 * native._STALE_LOCK_S
    os.utime(lock, (old, old))
    built = {}

    def fake_load(name, sources, extra_cflags, build_directory, is_python_module):
        built["lock_present"] = lock.exists()
        raise RuntimeError("stop here")

    monkeypatch.setattr("torch.utils.cpp_extension.load", fake_load)
    with pytest.raises(RuntimeError, match="stop here"):
        native._build()
    assert built == {"lock_present": False}
