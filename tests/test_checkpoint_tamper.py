"""Untrusted checkpoints: `load_bundle` refuses truncated and tampered files and files from another model
kind, format version, preset or text encoder with one clear CheckpointError naming the file, and never unpickles.

The checkpoint is the `cpu` preset's model (2.8 M parameters, 11 MB), saved with `save_bundle`.
The gaps once marked xfail here (config types, encoder dim, stats length, weight checksum) are closed.
"""

from __future__ import annotations

import json
import os
import pickle
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from model_fixtures import bundle_of
from safetensors import safe_open
from safetensors.torch import save_file

from kinetext.config import make_config
from kinetext.models import bundle as bundle_mod
from kinetext.models import fileformat
from kinetext.models.bundle import CheckpointError, TextEncoderSpec, load_bundle, save_bundle
from kinetext.models.registry import build_model

ENCODER = {"spec": "minilm", "identity": "minilm-test-identity", "dim": 1536}


def _save(path: Path, text_dim: int = 1536, encoder: dict = ENCODER, model: str = "ours") -> Path:
    cfg = make_config("cpu", model=model)
    cfg.model.text_dim = text_dim
    torch.manual_seed(0)
    model = build_model(cfg)
    mean, std = np.zeros(64, np.float32), np.ones(64, np.float32)
    return save_bundle(path, bundle_of(model, cfg, mean, std, encoder, cfg.initial_pose, None, 12.5))


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    return _save(tmp_path_factory.mktemp("ck") / "good.safetensors")


def _parts(path: Path) -> tuple[dict, bytes]:
    """(header dict, tensor bytes) of a safetensors file: 8-byte little-endian header length, JSON, data."""
    raw = path.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    return json.loads(raw[8 : 8 + n]), raw[8 + n :]


def _write(path: Path, header: dict, data: bytes) -> Path:
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    path.write_bytes(struct.pack("<Q", len(h)) + h + data)
    return path


def _with_meta(good: Path, out: Path, **changes) -> Path:
    header, data = _parts(good)
    header["__metadata__"].update({k: json.dumps(v) for k, v in changes.items()})
    return _write(out, header, data)


def refused(path: Path, match: str, **kw) -> str:
    with pytest.raises(CheckpointError, match=match) as e:
        load_bundle(path, **kw)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg, msg
    return msg


def test_good_file_loads(good):
    ck = load_bundle(good)
    assert ck.kind == "ours" and ck.config.model.h == 128 and ck.text_encoder == TextEncoderSpec.of(ENCODER)


def test_truncated_anywhere(good, tmp_path):
    raw = good.read_bytes()
    n_header = 8 + struct.unpack("<Q", raw[:8])[0]
    cuts = [0, 1, 7, 8, 9, n_header // 2, n_header - 1, n_header, n_header + 1, len(raw) // 2, len(raw) - 1]
    cuts += list(np.linspace(n_header + 4, len(raw) - 4, 12).astype(int))
    p = tmp_path / "cut.safetensors"
    for k in cuts:
        p.write_bytes(raw[:k])
        refused(p, "not a readable safetensors checkpoint|cannot read tensors")


def test_tampered_header_bytes(good, tmp_path):
    raw = good.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    p = tmp_path / "t.safetensors"
    p.write_bytes(struct.pack("<Q", 2**62) + raw[8:])  # header length far beyond the file
    refused(p, "not a readable safetensors checkpoint")
    p.write_bytes(struct.pack("<Q", n + 8) + raw[8:])  # header length pointing into the data
    refused(p, "not a readable safetensors checkpoint")
    p.write_bytes(raw[:8] + b"[" + raw[9:])  # the header JSON broken
    refused(p, "not a readable safetensors checkpoint")
    header, data = _parts(good)
    name = next(k for k in header if k != "__metadata__")
    h = dict(header)
    h[name] = dict(h[name], dtype="F16")  # the tensor table no longer matches the data
    refused(_write(p, h, data), "not a readable safetensors checkpoint")
    h = dict(header)
    h[name] = dict(h[name], data_offsets=[0, len(data) + 4])
    refused(_write(p, h, data), "not a readable safetensors checkpoint")
    h = dict(header)
    h["__metadata__"] = dict(h["__metadata__"], config="{not json")
    refused(_write(p, h, data), "header is not valid JSON")
    h["__metadata__"] = {k: v for k, v in header["__metadata__"].items() if k != "format"}
    refused(_write(p, h, data), "not a kinetext checkpoint")
    h["__metadata__"] = {k: v for k, v in header["__metadata__"].items() if k != "stats"}
    refused(_write(p, h, data), "header lacks field 'stats'")


def test_other_kind_version_preset(good, tmp_path):
    meta = json.loads(_parts(good)[0]["__metadata__"]["config"])
    refused(good, "holds a 'ours' model, expected 'jl2p'", expected_kind="jl2p")
    refused(_with_meta(good, tmp_path / "k.safetensors", kind="jl2p"), "header kind 'jl2p' disagrees with config")
    refused(_with_meta(good, tmp_path / "v.safetensors", format_version=2, kinetext_version="9.9"),
            r"format version 2 \(kinetext 9.9\), this kinetext .* reads version 1 only")  # fmt: skip
    paper = make_config("paper")
    paper.model.text_dim = 1536
    refused(_with_meta(good, tmp_path / "p.safetensors", config=paper.to_dict()), "weights do not fit a 'ours' model")
    # the weights of ours under the header of a JL2P checkpoint
    jl2p = _save(tmp_path / "jl2p.safetensors", model="jl2p")
    assert load_bundle(jl2p).kind == "jl2p"
    cfg = json.loads(_parts(jl2p)[0]["__metadata__"]["config"])
    refused(_with_meta(good, tmp_path / "j.safetensors", kind="jl2p", config=cfg), "weights do not fit a 'jl2p' model")
    bad = dict(meta, model=dict(meta["model"], h=17))
    refused(_with_meta(good, tmp_path / "c.safetensors", config=bad), "weights do not fit")


def test_huge_config_is_refused_before_anything_is_allocated(good, tmp_path, monkeypatch):
    import kinetext.models.registry as registry

    devices = []
    real = registry.build_model

    def spy(config):
        devices.append(torch.get_default_device().type)
        return real(config)

    monkeypatch.setattr(registry, "build_model", spy)
    meta = json.loads(_parts(good)[0]["__metadata__"]["config"])
    huge = dict(meta, model=dict(meta["model"], h=4096))  # several GB of weights if it were built for real
    refused(_with_meta(good, tmp_path / "h.safetensors", config=huge), "weights do not fit .* needs")
    assert devices == ["meta"], f"model built on {devices} before the shapes were compared"


def test_config_field_of_wrong_type_is_refused(good, tmp_path):
    meta = json.loads(_parts(good)[0]["__metadata__"]["config"])
    bad = dict(meta, model=dict(meta["model"], h="many"))
    refused(_with_meta(good, tmp_path / "c.safetensors", config=bad), "config")


def test_other_text_encoder_dim(good, tmp_path):
    # weights made for 51-d GloVe words under a header that says MiniLM: the first layer's shape gives it away
    glove = _save(tmp_path / "g.safetensors", text_dim=51, encoder={"spec": "glove", "identity": "g", "dim": 51})
    header = _parts(good)[0]["__metadata__"]
    fake = _with_meta(glove, tmp_path / "g2.safetensors", config=json.loads(header["config"]), text_encoder=ENCODER)
    refused(fake, "weights do not fit")


def test_text_encoder_header_disagreeing_with_config_is_refused(good, tmp_path):
    p = _with_meta(good, tmp_path / "e.safetensors", text_encoder={"spec": "glove", "identity": "glove", "dim": 51})
    refused(p, "text encoder")


def test_stats_of_wrong_length_are_refused(good, tmp_path):
    refused(_with_meta(good, tmp_path / "s.safetensors", stats={"mean": [0.0] * 3, "std": [1.0] * 3}), "stats")


def test_tampered_weights_are_refused(good, tmp_path):
    header, data = _parts(good)
    data = bytearray(data)
    data[100:104] = np.array([np.nan], np.float32).tobytes()
    refused(_write(tmp_path / "w.safetensors", header, bytes(data)), "weights")


def test_extra_or_missing_tensors(good, tmp_path):
    with safe_open(str(good), "pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
        meta = f.metadata()
    p = tmp_path / "x.safetensors"
    save_file(dict(tensors, **{"model.evil": torch.zeros(3)}), str(p), metadata=meta)
    refused(p, "weights do not fit .*Unexpected key")
    save_file({k: v for k, v in tensors.items() if "decoder" not in k}, str(p), metadata=meta)
    refused(p, "weights do not fit .*Missing key")


# ---- no pickle, ever ---------------------------------------------------------------------------------------


class _Payload:
    """Unpickling this creates the marker file."""

    def __reduce__(self):
        return (Path.touch, (Path(os.environ["KINETEXT_PICKLE_MARKER"]),))


@pytest.fixture
def marker(tmp_path, monkeypatch) -> Path:
    m = tmp_path / "pickle-was-executed"
    monkeypatch.setenv("KINETEXT_PICKLE_MARKER", str(m))
    return m


def test_pickle_files_are_not_executed(tmp_path, marker):
    p = tmp_path / "evil.safetensors"
    torch.save({"model.x": _Payload()}, p)  # torch's zip+pickle format under a .safetensors name
    refused(p, "not a readable safetensors checkpoint")
    p.write_bytes(pickle.dumps(_Payload()))
    refused(p, "not a readable safetensors checkpoint")
    assert not marker.exists()


def test_pickle_bytes_inside_a_safetensors_file_stay_data(good, tmp_path, marker):
    payload = torch.frombuffer(bytearray(pickle.dumps(_Payload())), dtype=torch.uint8)
    with safe_open(str(good), "pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
        meta = dict(f.metadata())
    meta["length_model"] = json.dumps(pickle.dumps(_Payload()).hex())  # a pickle in the header, as text
    p = tmp_path / "p.safetensors"
    save_file(dict(tensors, **{"model.payload": payload}), str(p), metadata=meta)
    refused(p, "Unexpected key")
    save_file(tensors, str(p), metadata=meta)
    ck = load_bundle(p)
    assert (
        isinstance(ck.length.stored, str) and ck.length.model is None
    )  # data, never unpickled (and unusable as a length model: see below)
    assert not marker.exists()


def test_loading_uses_no_pickle(good, monkeypatch):
    def forbidden(*a, **k):
        raise AssertionError("pickle used while loading a checkpoint")

    for mod, name in [(pickle, "load"), (pickle, "loads"), (pickle, "Unpickler"), (torch, "load")]:
        monkeypatch.setattr(mod, name, forbidden)
    ck = load_bundle(good)
    assert ck.kind == "ours"
    for mod in (bundle_mod, fileformat):
        source = Path(mod.__file__).read_text()
        assert "torch.load" not in source and "import pickle" not in source


# ---- issue 33: tampered but checksum-valid header values --------------------------------------------------------


def _length_model(**changes) -> dict:
    lm = {"version": 1, "kind": "ridge-log-frames", "mean": [0.0] * 4, "scale": [1.0] * 4, "weights": [0.0] * 4,
          "bias": 3.0, "min_frames": 10, "max_frames": 100, "alpha": 1.0, "fps": 12.5, "meta": {}}  # fmt: skip
    return {**lm, **changes}


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"config": "MODEL_LIST"}, "section 'model' must be an object, got list"),
        ({"body": {"bone_lengths_mm": [1e6] * 20}}, "bone_lengths_mm, numbers in 1..1000 mm"),
        ({"body": {"bone_lengths_mm": [1e-300] * 20}}, "bone_lengths_mm"),
        ({"body": {"bone_lengths_mm": [True] * 20}}, "bone_lengths_mm"),
        ({"stats": {"mean": [1e30] * 64, "std": [1.0] * 64}}, "a non-finite mean, or one beyond 1e\\+06"),
        ({"stats": {"mean": [0.0] * 64, "std": [1e30] * 64}}, "or one outside 1e-06..1e\\+06"),
        ({"format_version": True}, "format version True"),
    ],
)
def test_tampered_header_values_are_refused_in_one_line(good, tmp_path, changes, match):
    if changes.get("config") == "MODEL_LIST":
        header, _ = _parts(good)
        changes = {"config": {**json.loads(header["__metadata__"]["config"]), "model": [1]}}
    refused(_with_meta(good, tmp_path / "t.safetensors", **changes), match, trust=True)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("abc", "length model: must be an object, got str"),
        ([1, 2], "length model: must be an object, got list"),
        (_length_model(meta=5), "field 'meta' must be an object"),
        (_length_model(max_frames=10**9), r"'max_frames' must be a whole number in 1\.\.1500"),
        (_length_model(min_frames=0), "'min_frames' must be a whole number"),
        (_length_model(max_frames=-5), "'max_frames' must be a whole number"),
        (_length_model(max_frames=1e300), "'max_frames' must be a whole number"),
        (_length_model(scale=[0.0] * 4), "'scale' must be positive"),
        (_length_model(min_frames=50, max_frames=20), "min_frames 50 is more than max_frames 20"),
        (_length_model(weights=[True] * 4), "'weights' must hold numbers only"),
        (_length_model(fps=1e9), "'fps' must be in"),
    ],
)
def test_tampered_length_models_are_refused_in_one_line(value, match):
    from kinetext.models.length import LengthModel

    with pytest.raises(ValueError, match=match) as e:
        LengthModel.from_dict(value)
    assert "\n" not in str(e.value)


def test_a_tampered_length_model_never_gives_a_default_length(tmp_path):
    """The issue's case: bias log(5e4), max_frames 1e9 (50,000 frames by default). The checkpoint loads (a length
    can still be given) but a default length is refused in one line, never generated."""
    from model_fixtures import toy_glove_checkpoint

    from kinetext.generation.generate import Generator

    good = toy_glove_checkpoint(tmp_path / "toy.safetensors")
    bad = _with_meta(good, tmp_path / "t.safetensors", length_model=_length_model(bias=10.82, max_frames=10**9))
    gen = Generator.load(bad, fit=None)
    with pytest.raises(ValueError, match="its length model is unusable .*'max_frames'.*; give seconds or frames"):
        gen.generate("a person walks")
    assert gen.generate("a person walks", frames=5).frames == 5


def test_a_bounded_length_model_bounds_the_default_length():
    from kinetext.models.length import LengthModel

    lm = LengthModel.from_dict(_length_model(bias=float(np.log(5e4))))  # predicts 50,000 frames
    assert lm.predict(np.zeros((1, 4)))[0] == 100  # clipped to its max_frames, which is at most 120 s
    assert lm.predict(np.full((1, 4), np.nan))[0] in range(10, 101)
