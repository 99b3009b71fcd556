"""The model bundle (kinetext.models.bundle): the file a bundle writes is the file the 14-argument
`save_checkpoint` wrote (every header value string-identical, every tensor equal), the bundled checkpoint
re-saves to its own header, and `load_bundle` upgrades an older file's missing parts in one place."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from model_fixtures import ENCODER_INFO, bundle_of, tiny_config
from safetensors import safe_open
from safetensors.torch import save_file

from kinetext import __version__
from kinetext.generation.generate import BUNDLED_CHECKPOINT
from kinetext.models.bundle import (
    Body,
    CheckpointError,
    TrainingSummary,
    load_bundle,
    save_bundle,
    weights_digest,
)
from kinetext.models.length import fit_length_model
from kinetext.models.registry import build_model
from kinetext.motion.representation import from_features
from kinetext.motion.skeleton_fit import bone_lengths_of

K = 24


def _old_save_checkpoint(
    path, model, config, mean, std, text_encoder, initial_pose_method, length_model=None, fps=None, body=None,
    training_state=None, optimizer=None, training_summary=None, vocabulary=None,
) -> Path:  # fmt: skip
    """The writer the bundle replaced (kinetext/models/checkpoint.py `save_checkpoint` before the bundle), kept here
    as the reference of the format: what it wrote is what old files hold."""
    tensors = {"model." + k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}
    meta = {
        "format": "kinetext-checkpoint",
        "format_version": 1,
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
        **({"body": body} if body is not None else {}),
        "weights_sha256": weights_digest({k[len("model.") :]: v for k, v in tensors.items()}),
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
                    tensors[f"optim.{pid}.{key}"] = t.detach().to("cpu").contiguous().clone()
        tensors["rng.torch"] = torch.get_rng_state()
        meta["training_state"] = state
    save_file(tensors, str(path), metadata={k: json.dumps(v) for k, v in meta.items()})
    return Path(path)


def _file(path: Path) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata()), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118


def _same_file(a: Path, b: Path) -> None:
    (ha, ta), (hb, tb) = _file(a), _file(b)
    assert ha == hb  # every header field, as the JSON string written
    assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)


def _model(cfg, seed: int = 0):
    torch.manual_seed(seed)
    model = build_model(cfg)
    with torch.no_grad():
        model.default_initial_pose.copy_(torch.linspace(-1, 1, 64))
    return model


def test_a_bundle_writes_the_header_and_tensors_the_old_writer_wrote(tmp_path):
    cfg = tiny_config()
    cfg.model.text_dim = K
    model = _model(cfg)
    rng = np.random.default_rng(0)
    mean, std = rng.normal(100, 30, 64).astype(np.float32), rng.uniform(1, 9, 64).astype(np.float32)
    length = fit_length_model(rng.normal(0, 1, (40, K)), rng.integers(10, 80, 40), fps=12.5).to_dict()
    body = {"bone_lengths_mm": [round(float(v), 3) for v in rng.uniform(50, 400, 20)], "source": "median over 9"}
    summary = {"epochs": 3, "steps": 9, "best_epoch": 2, "best_val": {"rec": 0.5}, "stopped_early": False}
    vocabulary = {"a": 4, "person": 4, "walks": 2}
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.generator_parameters()[0].grad = torch.ones_like(model.generator_parameters()[0])
    optimizer.step()  # moments to save
    state = {"epoch": 2, "step": 9, "scheduler": {"last_epoch": 2}}
    cases = {
        "minimal": ((mean, std, ENCODER_INFO, "zeros"), {"fps": 12.5}, {}),
        "full": (
            (mean, std, ENCODER_INFO, "standing_medoid_first_frame", length, 12.5),
            {"body": body, "training_summary": summary, "vocabulary": vocabulary},
            {"training_state": state, "optimizer": optimizer},
        ),
    }
    for name, (args, extra, resume) in cases.items():
        torch.manual_seed(7)  # the same torch RNG state in both files' `rng.torch`
        old = _old_save_checkpoint(tmp_path / f"{name}-old.safetensors", model, cfg, *args, **extra, **resume)
        parts = {k if k != "training_summary" else "training": v for k, v in extra.items()}
        torch.manual_seed(7)
        new = save_bundle(tmp_path / f"{name}-new.safetensors", bundle_of(model, cfg, *args, **parts), **resume)
        _same_file(old, new)
        again = save_bundle(tmp_path / f"{name}-again.safetensors", load_bundle(new))  # a loaded bundle re-saves
        h_new, h_again = _file(new)[0], _file(again)[0]
        assert {k: v for k, v in h_new.items() if k != "training_state"} == h_again


def test_the_bundled_checkpoint_loads_into_typed_parts_and_resaves_to_its_own_header(tmp_path):
    ck = load_bundle(BUNDLED_CHECKPOINT)
    assert ck.kind == "ours" and ck.fps == 12.5 and ck.normalisation.mean.shape == (64,)
    assert ck.body.stored and len(ck.body.lengths()) == 20 and ck.body.source.startswith("median over")
    assert ck.length.model is not None and ck.length.error == "" and ck.length.model.fps == 12.5
    assert ck.training is not None and ck.training.epochs == ck.training.values["epochs"] > 0
    assert ck.vocabulary is not None and ck.vocabulary.counts["walks"] > 100
    assert ck.text_encoder.spec == "minilm" and ck.text_encoder.dim == ck.config.model.text_dim
    out = save_bundle(tmp_path / "again.safetensors", ck)
    _same_file(BUNDLED_CHECKPOINT, out)


def _strip(path: Path, out: Path, drop: tuple[str, ...], **set_fields) -> Path:
    header, tensors = _file(path)
    header = {k: v for k, v in header.items() if k not in drop} | {k: json.dumps(v) for k, v in set_fields.items()}
    save_file(tensors, str(out), metadata=header)
    return out


def test_an_older_file_is_upgraded_in_one_place(tmp_path):
    cfg = tiny_config()
    cfg.model.text_dim = K
    model = _model(cfg)
    mean, std = np.full(64, 100.0, np.float32), np.full(64, 50.0, np.float32)
    full = save_bundle(
        tmp_path / "full.safetensors",
        bundle_of(model, cfg, mean, std, ENCODER_INFO, "zeros", body={"bone_lengths_mm": [100.0] * 20},
                  vocabulary={"a": 2}, training={"epochs": 1}),
    )  # fmt: skip
    old = _strip(
        full, tmp_path / "old.safetensors", ("fps", "body", "vocabulary", "training"),
        text_encoder={**ENCODER_INFO, "spec": None},
    )  # fmt: skip
    ck = load_bundle(old)
    assert ck.fps == 12.5 and ck.vocabulary is None and ck.training is None
    assert ck.text_encoder.spec == cfg.data.text_encoder  # no spec: the one its config trained with
    # no body: the bones of the default initial pose (its features are local joint positions)
    raw = torch.linspace(-1, 1, 64).double().numpy() * 50.0 + 100.0  # the buffer, float32
    np.testing.assert_allclose(ck.body.lengths(), bone_lengths_of(from_features(raw[None])[0]), rtol=1e-6)
    assert not ck.body.stored and ck.body.source == "default initial pose"
    header = _file(save_bundle(tmp_path / "resaved.safetensors", ck))[0]
    assert "body" not in header and json.loads(header["fps"]) == 12.5  # the derived body is never written back
    # a default pose with no usable bones (every joint at the origin): the bundle keeps why; generation then
    # writes the positions unfitted (Generator._fit_bones)
    with torch.no_grad():
        model.default_initial_pose.zero_()
    flat = save_bundle(tmp_path / "flat.safetensors", bundle_of(model, cfg, np.zeros(64), std, ENCODER_INFO, "zeros"))
    with pytest.raises(ValueError, match="default initial pose gives no usable bone lengths"):
        load_bundle(flat).body.lengths()
    assert load_bundle(flat).body == Body(None, None, stored=False, error=load_bundle(flat).body.error)


def test_new_part_checks_are_one_line_errors_naming_the_file(tmp_path):
    cfg = tiny_config()
    cfg.model.text_dim = K
    good = save_bundle(tmp_path / "g.safetensors", bundle_of(_model(cfg), cfg, np.zeros(64), np.ones(64),
                                                             ENCODER_INFO, "zeros"))  # fmt: skip
    bad = _strip(good, tmp_path / "t.safetensors", (), training=[1, 2])
    with pytest.raises(CheckpointError, match=r"t\.safetensors: header field 'training' must be an object, got list"):
        load_bundle(bad)
    bad = _strip(good, tmp_path / "s.safetensors", (), text_encoder={**ENCODER_INFO, "spec": 5})
    with pytest.raises(CheckpointError, match=r"s\.safetensors: text encoder in the header: spec and identity"):
        load_bundle(bad)
    assert TrainingSummary({"best_val": {"rec": 1.0}}).best_val == {"rec": 1.0}


def test_generation_and_evaluation_read_the_bundle_not_the_trainer():
    """The checkpoint's parts are decoded in models/bundle.py only: generation and evaluation import no training
    module (the body's bones once came from kinetext.training.body)."""
    import ast

    package = Path(__file__).resolve().parents[1] / "kinetext"
    found = []
    for room in ("generation", "evaluation"):
        for path in sorted((package / room).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
                if isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                found += [f"{path.name}: {n}" for n in names if n.startswith("kinetext.training")]
    assert found == []
