"""The text-conditioned token generator (kinetext.models.masked) and its training (kinetext.training.masked): the
masking schedule, guidance off = the conditional logits, seeds, batched = alone, a tiny training run, bit-for-bit
resume, the file format's refusals, the command."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from masked_fixtures import HashEncoder
from safetensors import safe_open
from safetensors.torch import save_file
from synthetic_motion import walking_turning, yaw

from kinetext.cli import main
from kinetext.data.store import ClipRecord, DatasetStore
from kinetext.models.fileformat import CheckpointError
from kinetext.models.masked import (
    TokenGenerator,
    load_masked,
    mask_ratio,
    masked_count,
    masked_preset,
    tokens_for_frames,
)
from kinetext.models.rvq import load_tokenizer, tokenizer_preset
from kinetext.training.masked import BEST, LATEST, METRICS, MaskedData, losses, train_masked, validate
from kinetext.training.tokenizer import BEST as TOKENIZER_BEST
from kinetext.training.tokenizer import train_tokenizer


def _store(path: Path) -> DatasetStore:
    """24 clips: walking turns, or the same with the body bobbing up 150 mm every 8 frames (jumps); 16/4/4."""
    rng = np.random.default_rng(0)
    records, positions = [], []
    for i in range(24):
        split = "train" if i < 16 else "val" if i < 20 else "test"
        frames = int(rng.integers(24, 90))
        p = yaw(walking_turning(frames).astype(np.float64), float(rng.uniform(-np.pi, np.pi)))
        jump = i % 2 == 0
        if jump:
            p[:, :, 1] += 150.0 * (np.arange(frames) % 8 < 3)[:, None]
        sentences = ["a person jumps", "someone hops up and down"] if jump else ["a person walks", "someone strolls"]
        records.append(ClipRecord(f"c{i:02d}", f"c{i}.bvh", sentences, split))
        positions.append(p.astype(np.float32))
    return DatasetStore.write(path, records, positions, 12.5, "synthetic")


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> DatasetStore:
    return _store(tmp_path_factory.mktemp("store") / "s")


@pytest.fixture(scope="module")
def tokenizer(store, tmp_path_factory) -> Path:
    """The tiny tokenizer preset (8 codes x 3 layers, x4 down-sampling) trained for 30 steps."""
    cfg = tokenizer_preset("tiny")
    cfg.train.steps = 30
    out = tmp_path_factory.mktemp("tok") / "t"
    torch.set_num_threads(1)
    train_tokenizer(cfg.validate(), store, out, threads=1)
    return out / TOKENIZER_BEST


def tiny(**train):
    cfg = masked_preset("tiny")
    for k, v in train.items():
        setattr(cfg.train, k, v)
    return cfg.validate()


@pytest.fixture(scope="module")
def trained(store, tokenizer, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "r"
    train_masked(tiny(), store, tokenizer, out, encoder=HashEncoder(), threads=1)
    return out


def _model(seed: int = 0) -> TokenGenerator:
    torch.manual_seed(seed)
    return TokenGenerator(masked_preset("tiny").model).eval()


# ---- schedule and lengths ------------------------------------------------------------------------------------


def test_cosine_schedule_masks_all_at_the_start_none_at_the_end_and_never_rises():
    assert float(mask_ratio(0.0)) == 1.0 and float(mask_ratio(1.0)) == 0.0
    grid = mask_ratio(torch.linspace(0, 1, 101))
    assert (grid.diff() <= 0).all() and float(mask_ratio(0.5)) == pytest.approx(np.cos(np.pi / 4))
    for steps in (1, 4, 10, 17):
        for length in (1, 7, 32, 64):
            counts = [masked_count(i, steps, length) for i in range(steps + 1)]
            assert counts[0] == length and counts[-1] == 0
            assert all(a >= b for a, b in zip(counts, counts[1:], strict=False)), counts
    assert [masked_count(i, 10, 32) for i in range(11)] == [32, 31, 30, 28, 25, 22, 18, 14, 9, 5, 0]
    with pytest.raises(ValueError, match="step must be in 0..10"):
        masked_count(11, 10, 32)


def test_lengths_in_tokens_from_frames():
    assert [tokens_for_frames(f, 4, 64) for f in (1, 4, 5, 125, 256)] == [1, 1, 2, 32, 64]
    with pytest.raises(ValueError, match="257 frames need 65 tokens; this generator makes at most 64"):
        tokens_for_frames(257, 4, 64)
    with pytest.raises(ValueError, match="frames must be a whole number >= 1"):
        tokens_for_frames(0, 4, 64)


# ---- guidance, seeds, batches ----------------------------------------------------------------------------------


def test_guidance_off_is_the_conditional_logits_exactly():
    g = _model()
    torch.manual_seed(1)
    ids = torch.randint(10, (2, 9))  # codes 0..7, 8 = [MASK], 9 = [PAD]
    text, lengths = torch.randn(2, 8), torch.tensor([9, 6])
    with torch.no_grad():
        cond = g.base(ids, text, lengths)
        assert torch.equal(g.guided(g.base, (ids,), text, lengths, 0.0), cond)
        guided = g.guided(g.base, (ids,), text, lengths, 2.0)
        uncond = g.base(ids, text, lengths, torch.ones(2, dtype=torch.bool))
        assert not torch.allclose(guided, cond)
        torch.testing.assert_close(guided, cond + 2.0 * (cond - uncond), rtol=1e-5, atol=1e-5)
        codes = torch.randint(8, (2, 9, 3))
        res = g.residual(codes, 2, text, lengths)
        assert torch.equal(g.guided(g.residual, (codes, 2), text, lengths, 0.0), res)
    # and decoding with guidance 0 never runs the null condition: it matches a model whose null token is garbage
    h = _model()
    with torch.no_grad():
        h.base.trunk.null.fill_(1e6)
        h.residual.trunk.null.fill_(1e6)
    a = g.sample(text, [9, 6], [3, 4], iterations=4, guidance=0.0)
    b = h.sample(text, [9, 6], [3, 4], iterations=4, guidance=0.0)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_seeds_are_reproducible_bit_for_bit_and_different_seeds_give_different_takes():
    g = _model()
    text = torch.randn(1, 8)
    kw = {"iterations": 5, "temperature": 1.0, "guidance": 1.5, "residual_temperature": 1.0}
    first = g.sample(text, [14], [7], **kw)[0]
    again = _model().sample(text, [14], [7], **kw)[0]
    assert first.shape == (14, 3) and first.dtype == torch.int64 and int(first.max()) < 8
    assert torch.equal(first, again)
    others = [g.sample(text, [14], [s], **kw)[0] for s in (8, 9, 10)]
    assert all(not torch.equal(first, o) for o in others)
    greedy = [g.sample(text, [14], [s], temperature=0.0, iterations=5)[0] for s in (1, 2)]
    assert torch.equal(*greedy)  # no sampling: the seed does not matter


def test_a_batch_gives_each_request_the_codes_it_gets_alone():
    g = _model()
    torch.manual_seed(5)
    text = torch.randn(4, 8)
    lengths, seeds = [5, 16, 9, 1], [11, 12, 13, 14]
    kw = {"iterations": 6, "temperature": 1.0, "top_k": 5, "guidance": 2.0, "residual_temperature": 0.7,
          "residual_guidance": 1.0}  # fmt: skip
    batched = g.sample(text, lengths, seeds, **kw)
    for r in range(4):
        alone = g.sample(text[r : r + 1], [lengths[r]], [seeds[r]], **kw)[0]
        assert alone.shape == (lengths[r], 3)
        assert torch.equal(batched[r], alone), r
    assert len({tuple(b[:5, 0].tolist()) for b in batched[:3]}) > 1


def _reference_sample(g, text, n, seed, iterations, temperature, top_k, guidance, residual_temperature):
    """The decoding rule written out for one request alone, step by step (what `sample` must give bit for bit):
    per iteration the guided logits, n x K uniform draws from the request's generator, Gumbel-max among the top-k,
    the confidence of each chosen code, and the `masked_count` least confident positions left masked."""
    gen = torch.Generator().manual_seed(seed)
    lens = torch.tensor([n])

    def pick(logits, temp):
        if 0 < top_k < logits.shape[-1]:
            logits = logits.masked_fill(logits < logits.topk(top_k, dim=-1).values[:, -1:], -float("inf"))
        if temp > 0:
            u = torch.rand(logits.shape, generator=gen)
            return (logits / temp - torch.log(-torch.log(u.clamp(1e-20, 1.0 - 1e-7)))).argmax(-1), logits
        return logits.argmax(-1), logits

    with torch.no_grad():
        ids = torch.full((1, n), g.base.mask_id)
        masked = torch.ones(n, dtype=torch.bool)
        for i in range(iterations):
            codes, logits = pick(g.guided(g.base, (ids,), text, lens, guidance)[0], temperature)
            conf = logits.softmax(-1).gather(-1, codes[:, None])[:, 0].masked_fill(~masked, float("inf"))
            stay = torch.zeros(n, dtype=torch.bool)
            stay[torch.sort(conf, stable=True).indices[: masked_count(i + 1, iterations, n)]] = True
            ids[0] = torch.where(masked & ~stay, codes, ids[0])
            masked = stay
        out = ids[..., None]
        for q in range(1, g.cfg.num_quantizers):
            step = pick(g.guided(g.residual, (out, q), text, lens, 0.0)[0], residual_temperature)[0]
            out = torch.cat([out, step[None, :, None]], dim=-1)
    return out[0]


def test_the_batched_sampler_is_the_decoding_rule_request_by_request_bit_for_bit():
    """`sample` runs a whole batch as tensors (noise drawn up front, sampling on the masked positions only); each
    request's codes are those of the rule applied to it alone, for several models, settings and lengths."""
    for model_seed in (0, 1, 2):
        g = _model(model_seed)
        torch.manual_seed(10 + model_seed)
        text = torch.randn(5, 8)
        lengths, seeds = [5, 16, 9, 1, 12], [31, 32, 33, 34, 35 + model_seed]
        settings = [(6, 1.0, 5, 2.0, 0.7), (10, 1.0, 0, 3.0, 0.0), (3, 0.0, 0, 0.0, 0.0)]
        for values in settings:
            kw = dict(
                zip(("iterations", "temperature", "top_k", "guidance", "residual_temperature"), values, strict=True)
            )
            batched = g.sample(text, lengths, seeds, **kw)
            for r in range(5):
                want = _reference_sample(g, text[r : r + 1], lengths[r], seeds[r], **kw)
                assert torch.equal(batched[r], want), (model_seed, kw, r)
    codes = g.sample(text, lengths, seeds)[0]
    codes[0, 0] = 1  # ordinary tensors come back (made outside inference mode): they can be written to


def test_known_codes_stay_fixed_and_the_rest_is_sampled_around_them():
    """Inpainting (`sample(known=...)`): known positions come back unchanged and are never masked, the free ones
    differ from a sample without them, seeds stay reproducible, and a batch still gives each request its own codes."""
    g = _model()
    torch.manual_seed(6)
    text = torch.randn(3, 8)
    kw = {"iterations": 6, "temperature": 1.0, "top_k": 5, "guidance": 2.0, "residual_temperature": 0.7}
    lengths, seeds = [12, 7, 16], [21, 22, 23]
    plain = g.sample(text, lengths, seeds, **kw)
    prefix = torch.full((12, 3), -1, dtype=torch.long)
    prefix[:2] = torch.tensor([[7, 6, 5], [7, 6, 5]])  # a whole 2-token prefix (every layer)
    base_only = torch.full((16,), -1, dtype=torch.long)
    base_only[[0, 5, 15]] = torch.tensor([1, 2, 3])  # base codes anywhere; the residual layers are sampled
    known = [prefix, None, base_only]
    got = g.sample(text, lengths, seeds, known=known, **kw)
    assert torch.equal(got[0][:2], prefix[:2]) and torch.equal(got[2][[0, 5, 15], 0], torch.tensor([1, 2, 3]))
    assert torch.equal(got[1], plain[1])  # a request without known codes is the plain sample
    assert not torch.equal(got[0][2:], plain[0][2:]) and not torch.equal(got[2][:, 0], plain[2][:, 0])
    assert torch.equal(got[0], g.sample(text, lengths, seeds, known=known, **kw)[0])  # reproducible
    for r in range(3):  # batched = alone
        alone = g.sample(text[r : r + 1], [lengths[r]], [seeds[r]], known=[known[r]], **kw)[0]
        assert torch.equal(alone, got[r]), r
    everything = g.sample(text[:1], [12], [0], known=[plain[0]], **kw)[0]
    assert torch.equal(everything, plain[0])  # all known: nothing to sample
    bad = (([torch.zeros(5, dtype=torch.long)], "known\\[0\\] must be \\(12, 1..3\\)"),
           ([torch.full((12,), 8)], "whole numbers in 0..7 or -1"),
           ([torch.tensor([[-1, 3]] * 12)], "needs its base code known"),
           ([None, None], "one entry"))  # fmt: skip
    for value, message in bad:
        with pytest.raises(ValueError, match=message):
            g.sample(text[:1], [12], [0], known=value, **kw)


def test_bad_sampling_arguments_are_refused_with_one_line():
    g = _model()
    text = torch.randn(1, 8)
    cases = (({"iterations": 0}, "iterations must be"), ({"temperature": -1.0}, "temperature must be"),
             ({"top_k": -2}, "top_k must be"), ({"guidance": float("nan")}, "guidance must be"))  # fmt: skip
    for kw, message in cases:
        with pytest.raises(ValueError, match=message):
            g.sample(text, [4], [0], **kw)
    with pytest.raises(ValueError, match="lengths must be whole numbers in 1..16"):
        g.sample(text, [17], [0])
    with pytest.raises(ValueError, match="one seed per request"):
        g.sample(text, [4], [0, 1])


# ---- training ------------------------------------------------------------------------------------------------


def test_tiny_training_lowers_the_validation_loss_and_writes_its_files(trained, store, tokenizer):
    cfg = tiny()
    data = MaskedData(store, load_tokenizer(tokenizer), "x" * 64, HashEncoder(), cfg.fit(8, 3, 4, 8), trained)
    torch.manual_seed(cfg.seed)
    initial = validate(TokenGenerator(cfg.model), data, cfg)
    ckpt = load_masked(trained / LATEST)
    final = validate(ckpt.model, data, cfg)
    assert final["val_base_loss"] < initial["val_base_loss"] - 0.3, (initial, final)
    assert final["val_res_loss"] < initial["val_res_loss"] - 0.3, (initial, final)
    assert final["val_base_acc"] > initial["val_base_acc"]
    rows = [json.loads(ln) for ln in (trained / METRICS).read_text().splitlines()]
    train_rows = [r for r in rows if "loss" in r]
    assert train_rows[-1]["loss"] < train_rows[0]["loss"]
    assert [r["step"] for r in rows if "val_loss" in r] == [20, 40, 60]
    header = ckpt.metadata
    assert header["tokenizer"]["sha256"] == hashlib.sha256(tokenizer.read_bytes()).hexdigest()
    assert header["text_encoder"] == {"identity": "test-hash:8", "dim": 8}
    assert header["training"]["steps"] == 60 and "training_state" in header
    assert "training_state" not in load_masked(trained / BEST).metadata
    ckpt.check_tokenizer(tokenizer)
    with pytest.raises(CheckpointError, match="not the tokenizer this generator was trained on"):
        ckpt.check_tokenizer(trained / BEST)
    # the trained generator's codes decode to motion with the tokenizer
    codes = ckpt.model.sample(torch.from_numpy(HashEncoder().encode(["a person jumps"])), [10], [0])[0]
    assert load_tokenizer(tokenizer).detokenize(codes.numpy(), 38).shape == (38, 64)


def test_one_loss_step_masks_only_real_positions(store, tokenizer, trained):
    from kinetext.training.masked import _step_generator, base_inputs

    cfg = tiny().fit(8, 3, 4, 8)
    data = MaskedData(store, load_tokenizer(tokenizer), "y" * 64, HashEncoder(), cfg, trained)
    batch = data.batch(3)
    ids, masked = base_inputs(batch, cfg, _step_generator(0, 3))
    real = torch.arange(ids.shape[1]) < batch["lengths"][:, None]
    assert (masked <= real).all() and (masked.sum(1) >= 1).all()
    assert (ids[~real] == 9).all() and (ids[real] <= 8).all()
    assert (ids[masked] != 8).any()  # training mixes in random and kept codes (BERT's recipe) ...
    pure, same = base_inputs(batch, cfg, _step_generator(0, 3), mix=False)
    assert torch.equal(same, masked) and (pure[masked] == 8).all()  # ... validation masks them all, as decoding
    assert torch.equal(pure[~masked], ids[~masked])
    assert torch.equal(data.batch(3)["codes"], batch["codes"])  # the step alone says what the batch is
    total, parts = losses(TokenGenerator(cfg.model), batch, cfg, _step_generator(0, 3))
    assert total.requires_grad and set(parts) == {"loss", "base", "base_acc", "res", "res_acc"}


def test_resume_continues_bit_for_bit(store, tokenizer, trained, tmp_path):
    out = tmp_path / "r"
    train_masked(tiny(), store, tokenizer, out, encoder=HashEncoder(), threads=1, max_steps=20)
    result = train_masked(tiny(), store, tokenizer, out, encoder=HashEncoder(), threads=1, resume=True)
    assert result.finished and result.steps == 60
    with safe_open(str(trained / LATEST), "pt") as a, safe_open(str(out / LATEST), "pt") as b:
        keys = [k for k in a.keys() if k.startswith(("model.", "optim."))]  # noqa: SIM118
        assert keys and all(torch.equal(a.get_tensor(k), b.get_tensor(k)) for k in keys)
    assert [json.loads(ln)["step"] for ln in (out / METRICS).read_text().splitlines()] == [
        json.loads(ln)["step"] for ln in (trained / METRICS).read_text().splitlines()
    ]
    other_store = _store(tmp_path / "other")  # the same clips, but written elsewhere: the same content is accepted
    assert train_masked(tiny(), other_store, tokenizer, out, encoder=HashEncoder(), resume=True).steps == 60
    with pytest.raises(CheckpointError, match="another store"):
        records = [ClipRecord(c.id, c.source_file, [*c.sentences, "x"], c.split) for c in other_store.clips]
        changed = DatasetStore.write(tmp_path / "changed", records, [other_store.clip_positions(i) for i in
                                     range(len(records))], 12.5, "synthetic")  # fmt: skip
        train_masked(tiny(), changed, tokenizer, out, encoder=HashEncoder(), threads=1, resume=True)
    with pytest.raises(CheckpointError, match="text encoder"):

        class Other(HashEncoder):
            identity = "test-other:8"

        train_masked(tiny(), store, tokenizer, out, encoder=Other(), threads=1, resume=True)


# ---- the file ------------------------------------------------------------------------------------------------


def _rewrite(src: Path, dst: Path, raw: dict | None = None, **changes) -> Path:
    """A copy of `src` with header fields replaced: `changes` as JSON, `raw` as given (not JSON)."""
    with safe_open(str(src), "pt") as f:
        meta = dict(f.metadata())
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    meta |= {key: json.dumps(value) for key, value in changes.items()} | (raw or {})
    save_file(tensors, str(dst), metadata=meta)
    return dst


def test_a_tampered_header_is_refused_with_one_line(trained, tmp_path):
    src = trained / BEST
    config = load_masked(src).config.to_dict()
    wide = json.loads(json.dumps(config))
    wide["model"]["width"] = 48
    bad_tok = dict(load_masked(src).tokenizer, codebook_size=16)
    cases = {
        "width": ({"config": wide}, "tensor .* has shape"),
        "digest": ({"weights_sha256": "0" * 64}, "do not match the header's checksum"),
        "format": ({"format": "kinetext-checkpoint"}, "not a kinetext token generator"),
        "version": ({"format_version": 2}, "format version 2"),
        "json": ({"raw": {"config": "{not json"}}, "not valid JSON"),
        "unknown": ({"config": dict(config, extra=1)}, "unknown field"),
        "tokenizer": ({"tokenizer": bad_tok}, "tokenizer.codebook_size"),
        "encoder": ({"text_encoder": {"identity": "x", "dim": 3}}, "text_encoder"),
    }
    for name, (changes, message) in cases.items():
        path = _rewrite(src, tmp_path / f"{name}.safetensors", **changes)
        with pytest.raises(CheckpointError, match=message) as e:
            load_masked(path)
        assert "\n" not in str(e.value) and str(path) in str(e.value), name
    half = tmp_path / "half.safetensors"
    half.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_masked(half)


# ---- the command ---------------------------------------------------------------------------------------------


def test_the_command_trains_with_minilm_sentence_vectors_and_refuses_to_overwrite(store, tokenizer, tmp_path, capsys):
    out = tmp_path / "cmd"
    args = ["train-masked", "--data", str(store.path), "--tokenizer", str(tokenizer), "--out", str(out), "--preset",
            "tiny", "--steps", "3", "--threads", "1"]  # fmt: skip
    assert main(args) == 0
    ckpt = load_masked(out / BEST)
    assert ckpt.config.model.text_dim == 384 and ckpt.text_encoder["identity"].startswith("sentence:all-MiniLM-L6-v2")
    assert "finished at step 3" in capsys.readouterr().out
    assert main(args) == 1
    assert "holds another run" in capsys.readouterr().err
    assert main([*args[:-4], "--resume", "--threads", "1"]) == 0  # finished: resumes and stops at once
    from kinetext.models.masked import MiniLMSentenceEncoder

    enc = MiniLMSentenceEncoder()
    v = enc.encode(["a person jumps", "someone hops up and down", "the bank raised its interest rates"])
    assert v.shape == (3, 384) and np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-5)
    assert float(v[0] @ v[1]) > float(v[0] @ v[2]) + 0.2  # a sentence space: jumping is nearer hopping than banks
    assert np.allclose(enc.encode(["a person jumps"])[0], v[0], atol=1e-5)


# ---- on the road to positions (kinetext.generation.masked) ------------------------------------------------------


@pytest.fixture(scope="module")
def masked_gen(trained, tokenizer):
    from kinetext.generation.generate import Generator
    from kinetext.generation.masked import MaskedGenerator

    return MaskedGenerator.load(trained / BEST, tokenizer=tokenizer, lengths=Generator.load(), fit=None,
                                encoder=HashEncoder())  # fmt: skip


def test_generator_takes_are_seeded_batched_alike_and_positions(masked_gen):
    sentences = ["a person walks", "a person jumps", "someone strolls"]
    batch = masked_gen.generate_batch(sentences, frames=40, seeds=[0, 1, 2])
    for s, seed, g in zip(sentences, [0, 1, 2], batch, strict=True):
        alone = masked_gen.generate(s, frames=40, seed=seed)
        assert g.seed == seed and g.positions.shape == (40, 21, 3) and g.fps == 12.5
        np.testing.assert_array_equal(alone.positions, g.positions)  # a take is its sentence's and seed's alone
    other = masked_gen.generate("a person walks", frames=40, seed=7)
    assert not np.array_equal(other.features, batch[0].features)  # another seed, another take
    default = masked_gen.generate("a person walks", seconds=2.0)
    assert default.frames == 25
    with pytest.raises(ValueError, match="takes no initial pose"):
        masked_gen.generate_batch(["a person walks"], frames=10, initial_poses=np.zeros((1, 64), np.float32))


def test_generator_load_plugs_the_family_in_at_one_place(trained, tokenizer, tmp_path):
    """`Generator.load` of a token-generator file returns a MaskedGenerator (here refusing the MiniLM sentence encoder,
    since the test's generator was trained on another); its tokenizer is found beside it, else where it was."""
    import shutil

    from kinetext.generation.generate import DEFAULT_FIT, Generator
    from kinetext.generation.masked import find_tokenizer

    shutil.copy(trained / BEST, tmp_path / "gen.safetensors")
    recorded = {"file": "best.safetensors", "path": str(tokenizer)}
    assert find_tokenizer(tmp_path / "gen.safetensors", recorded) == tokenizer  # where it was at training
    with pytest.raises(FileNotFoundError, match="its tokenizer 'best.safetensors' is neither beside it nor at"):
        find_tokenizer(tmp_path / "gen.safetensors", {"file": "best.safetensors", "path": str(tmp_path / "gone")})
    shutil.copy(tokenizer, tmp_path / "best.safetensors")
    assert find_tokenizer(tmp_path / "gen.safetensors", recorded) == tmp_path / "best.safetensors"  # beside it
    with pytest.raises(ValueError, match="trained with sentence encoder"):
        Generator.load(tmp_path / "gen.safetensors")
    from kinetext.generation.families import family_of

    family = family_of(tmp_path / "gen.safetensors")
    assert family is not None and family.name == "tokens"
    unfitted = family.load(tmp_path / "gen.safetensors", fit=None, encoder=HashEncoder())
    fitted = family.load(tmp_path / "gen.safetensors", fit=DEFAULT_FIT, encoder=HashEncoder())
    assert unfitted.fit is None and fitted.fit == DEFAULT_FIT  # fit=None: unfitted, as for the paper family


def test_the_token_family_is_on_the_one_road(masked_gen):
    """A MaskedGenerator is a `MotionGenerator`: `run` takes requests (each its own length, seed and start), equals
    `generate_batch`, and the evaluation pipeline generates with it as with the paper model's Generator."""
    from kinetext.evaluation import pipeline
    from kinetext.generation.request import GenerationRequest
    from kinetext.generation.road import MotionGenerator

    assert isinstance(masked_gen, MotionGenerator)
    requests = [
        GenerationRequest("a person walks", frames=40, seed=1),
        GenerationRequest("a person jumps", frames=24, seed=2, start=((300.0, 100.0), 0.5)),
    ]
    takes = masked_gen.run(requests, batch_size=1)
    assert [g.frames for g in takes] == [40, 24] and [g.seed for g in takes] == [1, 2]
    same = masked_gen.generate_batch(["a person walks"], frames=40, seeds=[1])[0]
    np.testing.assert_array_equal(takes[0].positions, same.positions)
    pos, feats = pipeline.generate_items(masked_gen, ["a person jumps"], [24], None, [((300.0, 100.0), 0.5)])
    masked_gen_seeded = masked_gen.run([GenerationRequest("a person jumps", 24, start=((300.0, 100.0), 0.5))])[0]
    np.testing.assert_array_equal(pos[0], masked_gen_seeded.positions)
    np.testing.assert_array_equal(feats[0], masked_gen_seeded.features)
    with pytest.raises(ValueError, match="takes no initial pose"):
        masked_gen.run([GenerationRequest("a person walks", 10, initial_pose=np.zeros(64, np.float32))])


def test_then_segments_are_decoded_in_turn_each_from_the_last_tokens_of_the_one_before(masked_gen, trained, tokenizer):
    """`A, then B`: segment 1 is clause A's own take (the sentence's seed, its share of the frames) up to the frames
    both segments decode, which are cross-faded; segment 2 is inpainted from segment 1's last 2 tokens, so it
    differs from B decoded on its own and from a join without overlap; the segments are recorded as the paper
    Generator records them, and a take is the same alone or in a batch."""
    from kinetext.generation.generate import Generator
    from kinetext.generation.masked import MaskedGenerator

    sentence = "a person walks, then a person jumps"
    g = masked_gen.generate(sentence, frames=40, seed=3)
    (a, b) = g.segments
    assert (a["start"], b["end"]) == (0, 40) and a["end"] == b["start"] and 0 < a["end"] < 40
    assert (a["upper"], a["lower"], b["upper"]) == ("a person walks", "a person walks", "a person jumps")
    n1 = a["end"]
    first = masked_gen.generate("a person walks", frames=n1, seed=3)
    m = 4 * 2 - (4 * -(-n1 // 4) - n1)  # the frames both decode: segment 1's last 2 tokens, within its n1 frames
    np.testing.assert_array_equal(g.features[: n1 - m], first.features[: n1 - m])
    assert not np.allclose(g.features[n1 - m : n1], first.features[n1 - m :])  # cross-faded into segment 2
    alone = masked_gen.generate("a person jumps", frames=40 - n1, seed=3)
    assert not np.allclose(g.features[n1:], alone.features)
    kw = {"tokenizer": tokenizer, "lengths": Generator.load(), "fit": None, "encoder": HashEncoder()}
    plain = MaskedGenerator.load(trained / BEST, overlap=0, **kw).generate(sentence, frames=40, seed=3)
    np.testing.assert_array_equal(plain.features[:n1], first.features)  # no overlap: nothing cross-faded
    assert not np.allclose(plain.features[n1:], g.features[n1:])  # the overlap changes segment 2
    unblended = MaskedGenerator.load(trained / BEST, blend=False, **kw).generate(sentence, frames=40, seed=3)
    np.testing.assert_array_equal(unblended.features[:n1], first.features)
    np.testing.assert_array_equal(unblended.features[n1:], g.features[n1:])  # the same segment 2, not faded in
    batch = masked_gen.generate_batch(["a person jumps", sentence, sentence], frames=40, seeds=[1, 3, 4])
    np.testing.assert_array_equal(batch[1].positions, g.positions)
    assert not np.array_equal(batch[2].features, g.features)
    whole = masked_gen.generate(sentence, frames=40, seed=3, split=False)
    assert len(whole.segments) == 1 and whole.segments[0]["upper"] == sentence


def test_a_while_pair_takes_the_arms_from_the_upper_clause_and_the_rest_from_the_lower(masked_gen):
    from kinetext.generation.masked import clause_seed
    from kinetext.motion.representation import part_channels

    g = masked_gen.generate("a person walks while waving", frames=30, seed=5)
    (seg,) = g.segments
    assert (seg["upper"], seg["lower"]) == ("a person is waving", "a person walks")
    parts = part_channels()
    arms = np.concatenate([parts["left_arm"], parts["right_arm"]])
    rest = np.setdiff1d(np.arange(64), arms)
    lower = masked_gen.generate("a person walks", frames=30, seed=5, split=False)
    upper = masked_gen.generate("a person is waving", frames=30, seed=clause_seed(5, 0, 1), split=False)
    np.testing.assert_array_equal(g.features[:, rest], lower.features[:, rest])
    np.testing.assert_array_equal(g.features[:, arms], upper.features[:, arms])
    assert not np.allclose(upper.features[:, arms], lower.features[:, arms])
    then = masked_gen.generate("a person walks while waving, then a person jumps", frames=50, seed=5)
    assert [s["upper"] for s in then.segments] == ["a person is waving", "a person jumps"]
    assert np.isfinite(then.positions).all() and then.frames == 50
    assert len({clause_seed(5, k, c) for k in range(3) for c in range(2)}) == 6 and clause_seed(5, 0, 0) == 5


def test_unseen_words_are_read_through_the_lexicon_with_the_training_vocabulary(masked_gen, store):
    from kinetext.generation.masked import training_vocabulary

    vocab, source = training_vocabulary(masked_gen.masked.metadata)  # the header's store, still there
    assert source == f"the training split of {store.path}" and {"walks", "jumps", "person"} <= set(vocab)
    assert training_vocabulary({"vocabulary": {"walks": 3}}) == ({"walks": 3}, "the generator file's header")
    assert training_vocabulary({})[0] is None
    g = masked_gen.generate("a person ambles", frames=20, seed=2)
    assert g.rewrites == [("ambles", "walks")] and g.sentence == "a person ambles"
    read = masked_gen.generate("a person walks", frames=20, seed=2)
    np.testing.assert_array_equal(g.features, read.features)  # read as the word the model knows
    literal = masked_gen.generate("a person ambles", frames=20, seed=2, lexicon=False)
    assert literal.rewrites == [] and literal.segments[0]["upper"] == "a person ambles"
    assert g.segments[0]["upper"] == "a person walks"  # what was decoded


def test_takes_of_one_sentence_are_its_seeds(masked_gen):
    takes = masked_gen.generate_takes("a person walks, then a person jumps", 3, seed=10, frames=30)
    assert [t.seed for t in takes] == [10, 11, 12]
    for t in takes:
        np.testing.assert_array_equal(t.positions, masked_gen.generate(t.sentence, frames=30, seed=t.seed).positions)
    assert not np.allclose(takes[0].features, takes[1].features)
    with pytest.raises(ValueError, match="takes must be in 1..64"):
        masked_gen.generate_takes("a person walks", 0)
    assert masked_gen.generate_batch([]) == []


# ---- augmentation and presets --------------------------------------------------------------------------------


def test_mirroring_pairs_the_mirrored_clip_codes_with_the_swapped_sentence(tmp_path):
    from kinetext.motion.mirror import mirror_features
    from kinetext.text.words import mirror_sentence

    records, positions = [], []
    for i in range(6):  # walks that turn left; their sentence names the side
        p = walking_turning(40 + 4 * i).astype(np.float32)
        sentences = [f"a person walks and turns left {i}", f"someone strolls to the left {i}"]
        records.append(ClipRecord(f"m{i}", f"m{i}.bvh", sentences, "train" if i < 4 else "val"))
        positions.append(p)
    store = DatasetStore.write(tmp_path / "s", records, positions, 12.5, "synthetic")
    cfg = tokenizer_preset("tiny")
    cfg.train.steps = 5
    train_tokenizer(cfg.validate(), store, tmp_path / "t", threads=1)
    tok = load_tokenizer(tmp_path / "t" / TOKENIZER_BEST)
    enc = HashEncoder()
    plain = MaskedData(store, tok, "z" * 64, enc, tiny().fit(8, 3, 4, 8), tmp_path / "plain")
    assert plain.train_mirrored == [] and len(plain.vectors) == 8 + 2  # own sentences + the val clips' first ones
    always = MaskedData(store, tok, "z" * 64, enc, tiny(mirror=1.0).fit(8, 3, 4, 8), tmp_path / "mirror")
    assert len(always.train_mirrored) == len(always.train) == 4
    for k in range(4):
        codes, rows = always.train_mirrored[k]
        want = torch.from_numpy(tok.tokenize(mirror_features(store.clip_features(k)))).long()
        assert torch.equal(codes, want)
        swapped = [mirror_sentence(s) for s in store.clips[k].sentences]
        assert swapped[0].endswith(f"turns right {k}") and swapped[1] == f"someone strolls to the right {k}"
        np.testing.assert_allclose(always.vectors[rows].numpy(), enc.encode(swapped), atol=1e-6)
    # with p = 1 every drawn clip is a mirror image; with p = 0 the batches are the cpu preset's, draw for draw
    batch, base = always.batch(5), plain.batch(5)

    def texts(data, pairs):
        return {tuple(np.round(data.vectors[r].numpy(), 5)) for _, rows in pairs for r in rows}

    assert all(tuple(np.round(v, 5)) in texts(always, always.train_mirrored) for v in batch["text"].numpy())
    assert all(tuple(np.round(v, 5)) in texts(plain, plain.train) for v in base["text"].numpy())
    assert torch.equal(plain.batch(5)["codes"], base["codes"])
    again = MaskedData(store, tok, "z" * 64, enc, tiny(mirror=1.0).fit(8, 3, 4, 8), tmp_path / "mirror")  # cached
    assert torch.equal(again.batch(5)["codes"], batch["codes"])
    with pytest.raises(ValueError, match="mirror must be in"):
        tiny(mirror=1.5)


def test_presets_round_trip_and_cpu_v2_differs_from_cpu_only_in_its_regularisers():
    from kinetext.models.masked import MASKED_PRESETS, MaskedConfig

    for name in MASKED_PRESETS:
        cfg = masked_preset(name)
        assert MaskedConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg and cfg.preset == name
    cpu, v2 = masked_preset("cpu").to_dict(), masked_preset("cpu-v2").to_dict()
    assert cpu["train"]["mirror"] == 0.0 and cpu["model"]["dropout"] == 0.1  # the cpu run stays reproducible
    changed = {(s, k) for s in ("model", "train", "decode") for k in cpu[s] if cpu[s][k] != v2[s][k]}
    assert changed == {("model", "dropout"), ("train", "mirror")}, changed  # cpu-v3: + model.text (below)
    old = masked_preset("cpu").to_dict()
    del old["train"]["mirror"]  # a file written before the field existed reads as no mirroring
    assert MaskedConfig.from_dict(old).train.mirror == 0.0


def test_the_sided_sentence_vector_keeps_the_side_and_flips_under_mirroring():
    from kinetext.models.masked import MaskedConfig, SidedSentenceEncoder, sentence_encoder
    from kinetext.text.words import mirror_sentence

    base = HashEncoder()
    enc = SidedSentenceEncoder(base)
    assert enc.dim == 16 and enc.identity == "test-hash:8:sided=mirror-diff*4"
    sentences = ["a person turns left", "a person turns right", "a person jumps", "Wave your Right hand."]
    v = enc.encode(sentences)
    assert v.shape == (4, 16) and v.dtype == np.float32
    np.testing.assert_allclose(v[:, :8], base.encode(sentences), atol=1e-6)  # the first half is the base vector
    np.testing.assert_array_equal(v[2, 8:], 0)  # no side named: no side half
    np.testing.assert_allclose(v[0, 8:], -v[1, 8:], atol=1e-6)  # the mirror sentence's side half is the negation
    mirrored = enc.encode([mirror_sentence(s) for s in sentences])
    np.testing.assert_allclose(mirrored[:, 8:], -v[:, 8:], atol=1e-6)
    assert np.linalg.norm(v[3, 8:]) > 0.1
    assert isinstance(sentence_encoder("minilm-sided"), SidedSentenceEncoder)
    with pytest.raises(ValueError, match="unknown sentence encoder"):
        sentence_encoder("glove")
    v3 = masked_preset("cpu-v3").to_dict()
    with pytest.raises(ValueError, match="model.text|MaskedModelConfig.text"):
        MaskedConfig.from_dict({**v3, "model": {**v3["model"], "text": "bert"}})
    v2 = masked_preset("cpu-v2").to_dict()
    changed = {(s, k) for s in ("model", "train", "decode") for k in v2[s] if v2[s][k] != v3[s][k]}
    assert changed == {("model", "text")}, changed


def test_a_sided_run_trains_and_resumes_with_its_own_encoder(store, tokenizer, tmp_path):
    from kinetext.models.masked import SidedSentenceEncoder

    cfg = tiny(steps=6, val_every=3)
    cfg.model.text = "minilm-sided"
    enc = SidedSentenceEncoder(HashEncoder())
    train_masked(cfg, store, tokenizer, tmp_path / "r", encoder=enc, threads=1, max_steps=3)
    result = train_masked(cfg, store, tokenizer, tmp_path / "r", encoder=enc, threads=1, resume=True)
    ckpt = load_masked(tmp_path / "r" / LATEST)
    assert result.finished and ckpt.config.model.text_dim == 16 and ckpt.config.model.text == "minilm-sided"
    assert ckpt.text_encoder == {"identity": enc.identity, "dim": 16}
    with pytest.raises(CheckpointError, match="text encoder"):
        train_masked(cfg, store, tokenizer, tmp_path / "r", encoder=HashEncoder(), threads=1, resume=True)


def test_the_token_family_snaps_clauses_onto_its_training_sentences(store, trained, tokenizer, tmp_path, monkeypatch):
    """With the bank of its training store, a clause is generated as its nearest training sentence (the sided MiniLM
    encoder's choice), exactly as that sentence read as written; requests with lexicon=False are never snapped."""
    from kinetext.data.store import training_vocabulary
    from kinetext.generation import snap
    from kinetext.generation.generate import Generator
    from kinetext.generation.masked import MaskedGenerator
    from kinetext.models.masked import SidedSentenceEncoder

    bank = snap.build_bank(store, SidedSentenceEncoder())
    assert bank.vocabulary_sha256 == snap.vocabulary_digest(training_vocabulary(store))
    monkeypatch.setenv(snap.BANK_ENV, str(snap.save_bank(tmp_path / "bank.safetensors", bank)))
    gen = MaskedGenerator.load(trained / BEST, tokenizer=tokenizer, lengths=Generator.load(), fit=None,
                               encoder=HashEncoder())  # fmt: skip
    g = gen.generate("a man leaps high into the air", frames=40, seed=2)
    target = g.rewrites[-1][1]  # the clause's snap follows any word the lexicon rewrote
    assert target in bank.texts and g.segments[0]["lower"] == target
    np.testing.assert_array_equal(g.positions, gen.generate(target, frames=40, seed=2, lexicon=False).positions)
    assert gen.generate("a man leaps high into the air", frames=40, seed=2, lexicon=False).rewrites == []
