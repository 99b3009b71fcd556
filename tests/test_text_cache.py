"""The word-feature cache: computed once, memory-mapped, keyed by encoder identity; and `kinetext features`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinetext.cli import main
from kinetext.commands.features_cmd import store_sentences
from kinetext.text.cache import FeatureCache, cache_key
from kinetext.text.encoders import GloveEncoder, make_encoder


class CountingEncoder:
    """Wraps a real encoder and records what it was asked to compute."""

    def __init__(self, inner):
        self.inner = inner
        self.calls: list[list[str]] = []

    @property
    def identity(self):
        return self.inner.identity

    @property
    def dim(self):
        return self.inner.dim

    def encode(self, sentences):
        self.calls.append(list(sentences))
        return self.inner.encode(sentences)


SENTENCES = [
    "a person walks forward slowly",
    "someone turns left",
    "the man jumps twice.",
    "a person walks forward slowly",
]


@pytest.fixture(scope="module")
def minilm():
    return make_encoder("minilm")


def test_cache_matches_model_and_computes_once(tmp_path, minilm):
    enc = CountingEncoder(minilm)
    cache = FeatureCache(tmp_path, enc, chunk=2)
    got = cache.get(SENTENCES)
    # each distinct sentence computed once, in shards of chunk=2
    assert sorted(s for c in enc.calls for s in c) == sorted(set(SENTENCES))
    assert [len(c) for c in enc.calls] == [2, 1]
    direct = {s: f for c in enc.calls for s, f in zip(c, minilm.encode(c), strict=True)}
    together = minilm.encode(SENTENCES)
    for s, g, t in zip(SENTENCES, got, together, strict=True):
        assert g.dtype == np.float32
        np.testing.assert_array_equal(g, direct[s])  # the model, same batch -> bit-identical
        np.testing.assert_allclose(g, t, rtol=1e-4, atol=1e-5)  # other batching: float rounding only
    # a fresh cache object (another process) reads everything back from disk, memory-mapped, computing nothing
    enc2 = CountingEncoder(minilm)
    again = FeatureCache(tmp_path, enc2).get(SENTENCES[::-1])
    assert enc2.calls == []
    for g, d in zip(again, got[::-1], strict=True):
        np.testing.assert_array_equal(g, d)
        assert isinstance(g.base, np.memmap) or isinstance(g, np.memmap)
    # only new sentences are computed
    cache.get(["someone turns left", "a person sits down"])
    assert enc.calls[-1] == ["a person sits down"]
    assert len(cache) == 4


def test_identity_change_never_reuses(tmp_path, minilm):
    a = FeatureCache(tmp_path, minilm)
    a.get(SENTENCES[:1])
    other = CountingEncoder(make_encoder("minilm:1,2"))
    b = FeatureCache(tmp_path, other)
    assert b.dir != a.dir and SENTENCES[0] not in b
    (fb,) = b.get(SENTENCES[:1])
    assert other.calls == [SENTENCES[:1]] and fb.shape == (5, 768)
    assert cache_key(minilm.identity) != cache_key(minilm.identity, "float16")


def test_folder_identity_mismatch_is_an_error(tmp_path, minilm):
    cache = FeatureCache(tmp_path, minilm)
    meta = json.loads((cache.dir / "identity.json").read_text())
    meta["identity"] = "something else"
    (cache.dir / "identity.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="cache folder belongs to 'something else'"):
        FeatureCache(tmp_path, minilm)


def test_float16_cache_and_glove(tmp_path):
    glove = GloveEncoder()
    cache = FeatureCache(tmp_path, glove, dtype="float16")
    (f,) = cache.get(["The person walks"])
    assert f.dtype == np.float32 and f.shape == (3, 51)
    np.testing.assert_allclose(f, glove.encode(["The person walks"])[0], rtol=1e-3, atol=1e-3)


def test_empty_sentence_fails_before_writing(tmp_path, minilm):
    cache = FeatureCache(tmp_path, minilm)
    with pytest.raises(ValueError, match="empty sentence"):
        cache.get(["a person walks", " "])
    assert len(cache) == 0


def _store(path, clips):
    path.mkdir()
    (path / "index.json").write_text(json.dumps({"version": 1, "fps": 12.5, "source": "test", "clips": clips}))


def test_features_command(tmp_path, capsys):
    clips = [
        {"id": "a", "sentences": ["a person walks", "someone walks"], "test_sentences": ["a human walks"]},
        {"id": "b", "sentences": ["a person walks"], "test_sentences": [], "segments": [{"sentence": "then sits"}]},
    ]
    store = tmp_path / "store"
    _store(store, clips)
    assert store_sentences(store) == ["a person walks", "someone walks", "a human walks", "then sits"]
    cache_dir = tmp_path / "cache"
    argv = ["features", "--store", str(store), "--encoder", "glove", "--cache", str(cache_dir)]
    assert main(argv) == 0
    assert "4 to compute" in capsys.readouterr().out
    assert main(argv) == 0
    assert "0 to compute" in capsys.readouterr().out
    assert len(FeatureCache(cache_dir, GloveEncoder())) == 4
    assert main(["features", "--store", str(tmp_path / "nope"), "--cache", str(cache_dir)]) == 1
    assert "no index.json" in capsys.readouterr().err


def _worker(root, sentences, queue):
    cache = FeatureCache(root, GloveEncoder(), chunk=3)
    cache.get(sentences)
    queue.put(len(sentences))


def test_concurrent_writers_merge(tmp_path):
    import multiprocessing as mp

    words = ["walks", "runs", "jumps", "sits", "waves", "kicks", "bows", "turns", "dances", "stops"]
    a = [f"a person {w}" for w in words]
    b = [f"a person {w}" for w in words[5:]] + [f"someone {w}" for w in words]
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(tmp_path, s, q)) for s in (a, b)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    glove = GloveEncoder()
    cache = FeatureCache(tmp_path, glove)
    assert len(cache) == len(set(a) | set(b))
    for s, f in zip(a + b, cache.get(a + b), strict=True):
        np.testing.assert_array_equal(f, glove.encode([s])[0])


def test_store_sentences_name_the_clip_of_a_bad_sentence(tmp_path):
    """A store whose index holds a sentence the encoders refuse: one line naming the index, the clip and the field."""
    import json

    from kinetext.commands.features_cmd import store_sentences

    clips = [{"id": "ok", "sentences": ["a person walks"]}, {"id": "bad_01", "sentences": ["fine", "42 7"]}]
    (tmp_path / "index.json").write_text(json.dumps({"clips": clips}))
    with pytest.raises(ValueError, match=r"index.json: clips\[1\] \(bad_01\)\.sentences\[1\]: .*no letters") as e:
        store_sentences(tmp_path)
    assert "\n" not in str(e.value)
