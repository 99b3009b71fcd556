"""Checkpoints: save -> load is bit-identical; wrong format, version, kind and truncated files are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from model_fixtures import ENCODER_INFO, bundle_of, tiny_config
from safetensors import safe_open
from safetensors.torch import save_file

from kinetext import __version__
from kinetext.models.bundle import CheckpointError, TextEncoderSpec, load_bundle, read_header, save_bundle
from kinetext.models.registry import build_model

K = 24


def _model_and_file(tmp_path, ablation=None):
    cfg = tiny_config(ablation)
    cfg.model.text_dim = K
    torch.manual_seed(3)
    model = build_model(cfg)
    with torch.no_grad():
        model.default_initial_pose.copy_(torch.linspace(-1, 1, 64))
    mean, std = np.arange(64, dtype=np.float32), np.full(64, 2.0, np.float32)
    length = {"version": 1, "kind": "ridge-log-frames", "bias": 3.0}
    path = save_bundle(
        tmp_path / "m.safetensors", bundle_of(model, cfg, mean, std, ENCODER_INFO, cfg.initial_pose, length, 12.5)
    )
    return model, cfg, path


@pytest.mark.parametrize("ablation", [None, "wo-2st", "wo-lo"])
def test_save_load_bit_identical(tmp_path, ablation):
    model, cfg, path = _model_and_file(tmp_path, ablation)
    ck = load_bundle(path)
    words = torch.randn(2, 4, K)
    lengths = torch.tensor([4, 2])
    assert torch.equal(model.generate(words, lengths, 12), ck.model.generate(words, lengths, 12))
    for (n1, t1), (n2, t2) in zip(model.state_dict().items(), ck.model.state_dict().items(), strict=True):
        assert n1 == n2 and torch.equal(t1, t2)
    assert ck.config.to_dict() == cfg.to_dict()  # the full config round-trips (tuples included)
    assert ck.kind == "ours" and ck.kinetext_version == __version__ and ck.fps == 12.5
    assert np.array_equal(ck.normalisation.mean, np.arange(64)) and np.array_equal(
        ck.normalisation.std, np.full(64, 2.0)
    )
    assert ck.text_encoder == TextEncoderSpec.of(ENCODER_INFO)
    assert ck.length.stored["bias"] == 3.0
    assert ck.initial_pose.method == cfg.initial_pose == "standing_medoid_first_frame"
    assert np.allclose(ck.initial_pose.values, np.linspace(-1, 1, 64))
    assert not ck.model.training


def test_checkpoint_is_plain_safetensors_without_optimizer_state(tmp_path):
    _, _, path = _model_and_file(tmp_path)
    with safe_open(str(path), "pt") as f:
        keys = list(f.keys())
        meta = f.metadata()
    assert keys and all(k.startswith("model.") for k in keys)
    assert json.loads(meta["format"]) == "kinetext-checkpoint"
    assert "training_state" not in meta


def test_refuses_other_kind(tmp_path):
    _, _, path = _model_and_file(tmp_path)
    with pytest.raises(CheckpointError, match="holds a 'ours' model, expected 'jl2p'"):
        load_bundle(path, expected_kind="jl2p")


def _rewrite(path, out, **changes):
    with safe_open(str(path), "pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
        meta = dict(f.metadata())
    meta.update({k: json.dumps(v) for k, v in changes.items()})
    save_file(tensors, str(out), metadata=meta)
    return out


def test_refuses_other_format_version(tmp_path):
    _, _, path = _model_and_file(tmp_path)
    bad = _rewrite(path, tmp_path / "v99.safetensors", format_version=99, kinetext_version="9.0.0")
    with pytest.raises(CheckpointError, match="format version 99 .*kinetext 9.0.0"):
        load_bundle(bad)


def test_refuses_unknown_kind_and_mismatched_weights(tmp_path):
    _, cfg, path = _model_and_file(tmp_path)
    d = cfg.to_dict()
    d["model"]["kind"] = "nonexistent"
    bad = _rewrite(path, tmp_path / "k.safetensors", kind="nonexistent", config=d)
    with pytest.raises(CheckpointError, match="unknown model kind 'nonexistent'"):
        load_bundle(bad)
    d = cfg.to_dict()
    d["model"]["h"] = 17
    bad = _rewrite(path, tmp_path / "h.safetensors", config=d)
    with pytest.raises(CheckpointError, match="weights do not fit"):
        load_bundle(bad)


def test_refuses_truncated_and_foreign_files(tmp_path):
    _, _, path = _model_and_file(tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cut.safetensors: not a readable safetensors checkpoint"):
        load_bundle(cut)
    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(CheckpointError, match="not a kinetext checkpoint"):
        read_header(foreign)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_bundle(tmp_path / "missing.safetensors")
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_bundle(garbage)
