"""The motion tokenizer (kinetext.models.rvq) and its training (kinetext.training.tokenizer): shapes, the quantizer's
properties, a tiny training run, bit-for-bit resume, the file format's refusals, the report, the command."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from synthetic_motion import walking_turning, yaw

from kinetext.data.store import ClipRecord, DatasetStore
from kinetext.models.fileformat import CheckpointError, model_shapes
from kinetext.models.rvq import (
    RVQVAE,
    Codebook,
    TokenizerConfig,
    load_tokenizer,
    save_tokenizer,
    tokenizer_preset,
)
from kinetext.training.tokenizer import (
    BEST,
    LATEST,
    METRICS,
    losses,
    reconstruction_report,
    root_path,
    train_tokenizer,
)


def _clip(rng: np.random.Generator, frames: int, jump: bool) -> np.ndarray:
    p = walking_turning(frames).astype(np.float64)
    p = yaw(p, float(rng.uniform(-np.pi, np.pi)))
    if jump:  # the whole body rises 60, 200, 60 mm in three frames in the middle
        c = frames // 2
        p[c - 1 : c + 2, :, 1] += np.array([60.0, 200.0, 60.0])[:, None]
    return p.astype(np.float32)


def motion_store(path: Path, seed: int = 0) -> DatasetStore:
    """20 clips of walking turns (every other one with a jump), split 12 / 4 / 4; features from the positions."""
    rng = np.random.default_rng(seed)
    records, positions = [], []
    for i in range(20):
        split = "train" if i < 12 else "val" if i < 16 else "test"
        jump = i % 2 == 0
        positions.append(_clip(rng, int(rng.integers(20, 49)), jump))
        labels = {"content": "jump" if jump else "walk"}
        records.append(ClipRecord(f"c{i:02d}", f"c{i}.bvh", ["a person walks"], split, labels=labels))
    return DatasetStore.write(path, records, positions, 12.5, "synthetic")


def tiny(**train) -> TokenizerConfig:
    cfg = tokenizer_preset("tiny")
    for k, v in train.items():
        setattr(cfg.train, k, v)
    return cfg.validate()


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> DatasetStore:
    return motion_store(tmp_path_factory.mktemp("store") / "s")


@pytest.fixture(scope="module")
def trained(store, tmp_path_factory) -> Path:
    """The tiny preset trained for its 100 steps."""
    out = tmp_path_factory.mktemp("run") / "r"
    torch.set_num_threads(1)
    train_tokenizer(tiny(), store, out, threads=1)
    return out


def _batch(store: DatasetStore, frames: int = 16) -> torch.Tensor:
    clips = [store.normalise(store.clip_features(i))[:frames] for i in store.split("train")[:6]]
    return torch.from_numpy(np.stack(clips))


def test_round_trip_shapes():
    cfg = tokenizer_preset("tiny").model
    torch.manual_seed(0)
    model = RVQVAE(cfg)
    model.train()
    model(torch.randn(4, 32, 64))  # initialises the codebooks from the data
    model.eval()
    x = torch.randn(2, 30, 64)  # 30 frames: padded to 32, 8 tokens
    codes = model.encode(x)
    assert codes.shape == (2, 8, cfg.num_quantizers) and codes.dtype == torch.int64
    assert int(codes.min()) >= 0 and int(codes.max()) < cfg.codebook_size
    assert model.decode(codes, 30).shape == (2, 30, 64)
    assert model.decode(codes).shape == (2, 32, 64)
    assert model.decode(codes[..., :1], 30).shape == (2, 30, 64)  # any prefix of the layers decodes
    assert model.encode(x, n_layers=2).shape == (2, 8, 2)
    with pytest.raises(ValueError, match="features must be"):
        model.encode(torch.randn(2, 30, 63))
    with pytest.raises(ValueError, match="codes must be integers in 0..7"):
        model.decode(codes + cfg.codebook_size)


def test_codes_index_the_codebook(trained, store):
    model = load_tokenizer(trained / BEST).model
    x = _batch(store)
    z = model.latents(x).reshape(-1, model.cfg.code_dim)
    q = model.quantizer(z, model.num_quantizers, update=False)
    # the quantized latent is the sum of the vectors the codes name, and each code is its residual's nearest vector
    assert torch.allclose(q.quantized, model.quantizer.lookup(q.codes), atol=1e-5)
    residual = z
    for k, layer in enumerate(model.quantizer.layers):
        brute = torch.cdist(residual, layer.vectors).argmin(1)
        assert torch.equal(q.codes[:, k], brute)
        residual = residual - layer.vectors[q.codes[:, k]]
    assert torch.equal(model.encode(x).reshape(-1, model.num_quantizers), q.codes)


def test_residual_layers_reduce_the_error(trained, store):
    model = load_tokenizer(trained / BEST).model
    x = _batch(store)
    z = model.latents(x).detach()
    codes = model.encode(x)
    latent_err, feature_err = [], []
    with torch.no_grad():
        for n in range(1, model.num_quantizers + 1):
            latent_err.append(float((z - model.quantizer.lookup(codes[..., :n])).norm(dim=-1).mean()))
            feature_err.append(float((model.decode(codes[..., :n], x.shape[1]) - x).abs().mean()))
    assert all(b < a for a, b in zip(latent_err, latent_err[1:], strict=False)), latent_err
    assert feature_err[-1] < feature_err[0], feature_err


def test_quantizer_dropout_uses_fewer_layers():
    cfg = tokenizer_preset("tiny").model
    cfg.quantizer_dropout = 1.0
    torch.manual_seed(0)
    model = RVQVAE(cfg).train()
    x = torch.randn(2, 16, 64)
    used = []
    for _ in range(30):
        out = model(x)
        assert out.codes.shape == (2, 4, out.n_layers) and len(out.perplexity) == out.n_layers
        used.append(out.n_layers)
    assert set(used) == {1, 2, 3}
    cfg.quantizer_dropout = 0.0
    assert {RVQVAE(cfg).train()(x).n_layers for _ in range(5)} == {3}
    model.eval()
    assert model(x).n_layers == 3  # never in evaluation


def test_moving_average_and_dead_code_reset():
    torch.manual_seed(0)
    book = Codebook(4, 2, decay=0.5, dead_usage=0.3)
    x = torch.tensor([[1.0, 0.0], [1.2, 0.0], [0.0, 5.0]])
    book.initialise(x)
    assert book.ready.item() == 1 and all(any(torch.equal(v, r) for r in x) for v in book.vectors)
    book.vectors.copy_(torch.tensor([[1.0, 0.0], [0.0, 5.0], [9.0, 9.0], [-9.0, -9.0]]))
    book.summed.copy_(book.vectors)
    book.usage.copy_(torch.tensor([1.0, 1.0, 1.0, 0.5]))
    reset = book.update(x, book.nearest(x))
    # code 0 took x0 and x1: usage 0.5 + 0.5 * 2, sum 0.5 * (1, 0) + 0.5 * (2.2, 0)
    assert torch.allclose(book.usage[:2], torch.tensor([1.5, 1.0]))
    assert torch.allclose(book.vectors[0], torch.tensor([1.6 / 1.5, 0.0]))
    # code 3 (usage 0.25 < 0.3, unused) was dead: reset to one of the latents; code 2 (0.5) kept
    assert reset == 1 and any(torch.equal(book.vectors[3], r) for r in x) and book.usage[3] == 1.0
    assert torch.equal(book.vectors[2], torch.tensor([9.0, 9.0]))


def test_tiny_training_lowers_the_loss(trained, store):
    x = _batch(store)
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    stats = (torch.from_numpy(store.stats.mean), torch.from_numpy(store.stats.std))
    torch.manual_seed(0)
    before = losses(RVQVAE(tiny().model).eval(), x, mask, tiny(), stats)[1]  # the model the run started from
    after = losses(load_tokenizer(trained / BEST).model, x, mask, tiny(), stats)[1]
    assert after["loss"] < 0.8 * before["loss"] and after["rec"] < 0.6 * before["rec"], (before, after)
    rows = [json.loads(line) for line in (trained / METRICS).read_text().splitlines()]
    val_rows = [r for r in rows if "val_rec" in r]
    assert [r["step"] for r in val_rows] == [25, 50, 75, 100]
    assert val_rows[-1]["val_rec"] < val_rows[0]["val_rec"]
    assert "finished: 100 steps" in (trained / "train.log").read_text()
    ck = load_tokenizer(trained / BEST)
    assert ck.training["best_step"] in (25, 50, 75, 100) and ck.fps == 12.5 and ck.metadata["store"]["clips"] == 20
    assert ck.mean.shape == (64,) and "training_state" not in ck.metadata


def _tensors(path: Path) -> dict[str, torch.Tensor]:
    with safe_open(str(path), framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118


def test_resume_continues_bit_for_bit(store, tmp_path):
    cfg = tiny(steps=12, val_every=4, log_every=2)
    cfg.model.quantizer_dropout = 0.5  # the torch RNG decides the layers: it must be restored too
    whole = train_tokenizer(cfg, store, tmp_path / "whole", threads=1)
    half = train_tokenizer(cfg, store, tmp_path / "half", threads=1, max_steps=6)
    assert half.steps == 6 and not half.finished
    resumed = train_tokenizer(tokenizer_preset("tiny"), store, tmp_path / "half", threads=1, resume=True)
    assert whole.finished and resumed.finished and resumed.steps == 12
    a, b = _tensors(tmp_path / "whole" / LATEST), _tensors(tmp_path / "half" / LATEST)
    assert set(a) == set(b) and any(k.startswith("optim.") for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    losses = [[r for r in map(json.loads, (tmp_path / d / METRICS).read_text().splitlines()) if "loss" in r]
              for d in ("whole", "half")]  # fmt: skip
    assert [(r["step"], r["loss"]) for r in losses[0]] == [(r["step"], r["loss"]) for r in losses[1]]
    assert "session 2: resumed at step 6/12" in (tmp_path / "half" / "train.log").read_text()


def _parts(path: Path) -> tuple[dict, bytes]:
    raw = path.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    return json.loads(raw[8 : 8 + n]), raw[8 + n :]


def _with_meta(good: Path, out: Path, drop: str | None = None, **changes) -> Path:
    header, data = _parts(good)
    meta = {k: v for k, v in header["__metadata__"].items() if k != drop}
    meta.update({k: json.dumps(v) for k, v in changes.items()})
    header["__metadata__"] = meta
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    out.write_bytes(struct.pack("<Q", len(h)) + h + data)
    return out


def test_load_rejects_a_tampered_header(tmp_path):
    cfg = tokenizer_preset("tiny")
    torch.manual_seed(0)
    good = save_tokenizer(tmp_path / "good.safetensors", RVQVAE(cfg.model), cfg, np.zeros(64), np.ones(64), 12.5)
    assert load_tokenizer(good).config == cfg
    meta = json.loads(_parts(good)[0]["__metadata__"]["config"])

    def refused(path: Path, match: str) -> None:
        with pytest.raises(CheckpointError, match=match) as e:
            load_tokenizer(path)
        assert str(path) in str(e.value) and "\n" not in str(e.value), str(e.value)

    p = tmp_path / "bad.safetensors"
    wide = dict(meta, model=dict(meta["model"], width=33))
    refused(_with_meta(good, p, config=wide), r"tensor 'encoder.net.0.weight' has shape \[32, 64, 3\]")
    refused(_with_meta(good, p, config=dict(meta, model=dict(meta["model"], width="32"))), "must be a int")
    refused(_with_meta(good, p, config=dict(meta, extra=1)), r"unknown field\(s\) \['extra'\]")
    refused(_with_meta(good, p, weights_sha256="0" * 64), "weights do not match the header's checksum")
    refused(_with_meta(good, p, stats={"mean": [0.0] * 63, "std": [1.0] * 64}), "must hold 64 numbers")
    refused(_with_meta(good, p, stats={"mean": [0.0] * 64, "std": [0.0] * 64}), "every std > 0")
    refused(_with_meta(good, p, fps=-1), "'fps' must be a number")
    refused(_with_meta(good, p, format_version=2), "tokenizer format version 2")
    refused(_with_meta(good, p, drop="format"), "not a kinetext tokenizer")
    refused(_with_meta(good, p, drop="weights_sha256"), "header lacks field 'weights_sha256'")
    p.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    refused(p, "not a readable safetensors file")
    raw = bytearray(good.read_bytes())
    header_len = struct.unpack("<Q", raw[:8])[0]
    raw[8 + header_len + 100] ^= 0xFF  # one flipped byte in the weights
    p.write_bytes(bytes(raw))
    refused(p, "weights do not match the header's checksum")


def test_report_measures_mpjpe_and_jumps(trained, store):
    report = reconstruction_report(trained / BEST, store, "test")
    assert report["clips"] == 4 and report["layers"] == 3
    assert report["mpjpe_root_relative_mm"] > 0 and np.isfinite(report["mpjpe_mm"])
    assert report["per_source"]["synthetic"]["frames"] == report["frames"]
    jump = report["events"]["jump"]
    assert jump["clips"] == 2 and jump["quantity"] == "root_rise_mm" and jump["captured_median"] > 100
    one_layer = reconstruction_report(trained / BEST, store, "test", n_layers=1)
    assert one_layer["layers"] == 1 and one_layer["mpjpe_root_relative_mm"] != report["mpjpe_root_relative_mm"]


def test_command_trains_reports_and_refuses_to_overwrite(store, tmp_path, capsys):
    from kinetext.cli import main

    out = tmp_path / "cmd"
    args = ["train-tokenizer", "--data", str(store.path), "--out", str(out), "--preset", "tiny", "--threads", "1"]
    assert main([*args, "--steps", "8"]) == 0
    report = json.loads((out / "report-test.json").read_text())
    assert report["clips"] == 4 and "finished at step 8" in capsys.readouterr().out
    assert main(args) == 1
    assert "holds another run" in capsys.readouterr().err
    assert main([*args, "--resume", "--steps", "9"]) == 1
    assert main(["train-tokenizer", "--data", str(store.path), "--out", str(tmp_path / "none"), "--resume"]) == 1
    assert "no latest.safetensors to --resume" in capsys.readouterr().err


def test_root_path_integrates_like_the_representation(store):
    from kinetext.motion.representation import trajectory

    f = np.asarray(store.clip_features(3), np.float64)
    xz, heading = trajectory(f)
    path = root_path(torch.from_numpy(f[None, :, 61:64]))[0].numpy()
    assert np.abs(path[:, :2] - xz).max() < 1e-6 and np.ptp(xz[:, 1]) > 500  # the clip walks
    ahead = np.stack([xz[:, 0] + 1000 * np.sin(heading), xz[:, 1] + 1000 * np.cos(heading)], -1)
    assert np.abs(path[:, 2:] - ahead).max() < 1e-6


def test_model_shapes_are_the_built_models_without_allocating_or_drawing_random_values():
    """The loaders' shape check (`fileformat.model_shapes`) builds on the meta device with the random factories and
    initialisers skipped: the same names and shapes as a real build, and the global RNG untouched."""
    from kinetext.models.masked import TokenGenerator, masked_preset

    for build in (lambda: RVQVAE(tokenizer_preset("cpu").model), lambda: TokenGenerator(masked_preset("cpu").model)):
        state = torch.random.get_rng_state()
        shapes = model_shapes(build)
        assert torch.equal(torch.random.get_rng_state(), state)
        assert shapes == {k: tuple(v.shape) for k, v in build().state_dict().items()}
        assert len(shapes) > 20


def test_arm_weights_scale_only_the_elbows_and_wrists_and_keep_the_loss_size(store):
    from kinetext.training.tokenizer import TokenizerData, _masked, channel_weights

    w = channel_weights(4.0)
    arm = {16, 17, 18, 19, 20, 21, 25, 26, 27, 28, 29, 30}  # LE, LW, RE, RW local xyz (joints 6, 7, 9, 10)
    assert set((w > 1).nonzero().flatten().tolist()) == arm and torch.isclose(w.mean(), torch.tensor(1.0))
    assert torch.allclose(w[sorted(arm)], 4 * w[0]) and torch.equal(channel_weights(1.0), torch.ones(64))
    x, mask = TokenizerData(store, tiny()).batch(0)
    m = mask.float()
    with torch.no_grad():
        pred = RVQVAE(tiny().model).eval()(x).features
    y = x.clone()
    y[..., 28:31] += 0.5  # an error on the right wrist alone: it weighs w[28] = 4 / 1.5625 times as much
    plain = float(_masked(pred, y, m, 1.0) - _masked(pred, x, m, 1.0))
    weighted = float(_masked(pred, y, m, 1.0, w) - _masked(pred, x, m, 1.0, w))
    assert plain > 0 and weighted == pytest.approx(float(w[28]) * plain, rel=1e-4)
    stats = (torch.tensor(store.stats.mean), torch.tensor(store.stats.std))
    torch.manual_seed(0)
    model = RVQVAE(tiny().model).eval()
    one = losses(model, x, mask, tiny(), stats)[1]
    four = losses(model, x, mask, tiny(arm_weight=4.0), stats)[1]
    assert one["rec"] != four["rec"] and 0.3 < four["rec"] / one["rec"] < 3  # weighted, the same size


def test_mirrored_crops_come_from_the_mirror_images_and_p0_keeps_the_stream(store):
    from kinetext.motion.mirror import mirror_features
    from kinetext.training.tokenizer import TokenizerData

    plain, always = TokenizerData(store, tiny()), TokenizerData(store, tiny(mirror=1.0))
    assert plain.train_mirrored == [] and len(always.train_mirrored) == len(always.train)
    for a, b in zip(always.train, always.train_mirrored, strict=True):
        raw = a * always.std + always.mean
        np.testing.assert_allclose(b, (mirror_features(raw) - always.mean) / always.std, atol=1e-4)
    x, _ = always.batch(3)
    crops = {tuple(np.round(f[0], 4)) for f in always.train_mirrored} | {
        tuple(np.round(f[s], 4)) for f in always.train_mirrored for s in range(len(f))
    }
    assert all(tuple(np.round(row, 4)) in crops for row in x[:, 0].numpy())
    assert torch.equal(plain.batch(3)[0], TokenizerData(store, tiny(mirror=0.0)).batch(3)[0])
    with pytest.raises(ValueError, match="mirror must be in"):
        tiny(mirror=2.0)
    with pytest.raises(ValueError, match="arm_weight must be in"):
        tiny(arm_weight=0.0)


def test_tokenizer_presets_round_trip_and_cpu_v2_changes_only_arm_weight_and_mirror():
    from kinetext.models.rvq import TOKENIZER_PRESETS

    for name in TOKENIZER_PRESETS:
        cfg = tokenizer_preset(name)
        assert TokenizerConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg and cfg.preset == name
    cpu, v2 = tokenizer_preset("cpu").to_dict(), tokenizer_preset("cpu-v2").to_dict()
    changed = {(s, k) for s in ("model", "train") for k in cpu[s] if cpu[s][k] != v2[s][k]}
    assert changed == {("train", "arm_weight"), ("train", "mirror")}, changed
    old = tokenizer_preset("cpu").to_dict()
    del old["train"]["arm_weight"], old["train"]["mirror"]  # a file from before the fields: as the cpu run trained
    assert TokenizerConfig.from_dict(old) == tokenizer_preset("cpu")
