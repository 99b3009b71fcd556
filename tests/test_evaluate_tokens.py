"""`kinetext evaluate` with a token-generator file beside a paper-model file: both rows in one report, the token
family from its own start with a seed per take, CEE/SEE "n/a" for it, fidelity, and the one-line refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from masked_fixtures import HashEncoder, tiny_masked
from model_fixtures import tiny_glove_checkpoint

from kinetext import cli
from kinetext.evaluation import pipeline
from kinetext.evaluation.evaluate import load_methods
from kinetext.generation.families import get_family
from kinetext.motion.representation import initial_state

TOKEN_METHOD = get_family("tokens").method


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("evaltokens")
    tokens, _, store = tiny_masked(root)
    paper = tiny_glove_checkpoint(root / "paper.safetensors", store)
    cache = root / "cache"
    args = ["evaluate", "--train-evaluator", "--data", str(store.path), "--steps", "30", "--text-cache", str(cache)]
    assert cli.main([*args, "--no-progress"]) == 0
    yield store, paper, tokens, cache, root
    torch.set_num_threads(threads)


@pytest.fixture
def hash_encoder(monkeypatch):
    """The token family's sentence encoder as the tiny generator was trained with (no MiniLM to load)."""
    monkeypatch.setattr("kinetext.generation.masked.sentence_encoder", lambda name: HashEncoder())


def _args(store, cache, out, *files):
    return ["evaluate", *map(str, files), "--data", str(store.path), "--out", str(out), "--text-cache", str(cache),
            "--novel-split", "none", "--no-progress", "--replications", "3"]  # fmt: skip


def test_paper_and_token_rows_in_one_report(setup, hash_encoder, capsys):
    store, paper, tokens, cache, root = setup
    out = root / "both"
    args = _args(store, cache, out, paper, tokens) + ["--mm-texts", "4", "--mm-samples", "3"]
    assert cli.main(args) == 0
    capsys.readouterr()
    results = json.loads((out / "results.json").read_text())
    test = results["splits"][0]
    assert list(test["paper"]) == ["Ours", TOKEN_METHOD]
    ours, tok = test["paper"]["Ours"], test["paper"][TOKEN_METHOD]
    assert isinstance(ours["cee"], float) and isinstance(ours["see"], float)  # the paper's model has codes
    assert tok["cee"] == tok["see"] == "n/a"  # the token family has none: n/a, not 0, not missing
    assert all(np.isfinite(v) and v > 0 for v in tok["ape"].values())
    assert tok["ape"] != ours["ape"] and tok["ape_local"]  # its own numbers, the pose-only rows too
    assert set(test["modern"]) == {"Ground truth", "Ours", TOKEN_METHOD}
    assert test["modern"][TOKEN_METHOD]["MultiModality"]["mean"] > 0  # seeds 1..3: three different takes
    assert {"Ours", TOKEN_METHOD, f"{TOKEN_METHOD} {pipeline.FITTED_SUFFIX}"} <= set(test["plausibility"])
    # the tiny generator decodes at most 16 tokens x 4 = 64 frames: longer items are cut, for every row
    assert any("cut to their first 64 frames" in n for n in test["notes"])
    assert any("own start pose" in n for n in test["notes"])
    report = (out / "report.md").read_text()
    assert f"| | Ours | {TOKEN_METHOD} |".replace("| |", "|  |") in report
    assert "seed 0 for every item (MultiModality: 1..3)" in report  # the header
    assert "take seed 0 of every item; MultiModality's takes seeds 1..3" in report  # under the first table
    assert "CEE/SEE n/a" in report and '"iterations"' in report  # the decoding it was evaluated with


def test_paper_rows_do_not_depend_on_a_token_method_without_long_items(setup, hash_encoder, capsys):
    """Where no item is cut, the paper model's numbers beside a token file are its numbers alone."""
    store, paper, tokens, cache, root = setup
    alone, both = root / "alone", root / "beside"
    seed = next(
        s for s in range(50) if all(len(it.positions) <= 64 for it in pipeline.select_items(store, "val", "one", s, 2))
    )  # val has two clips of at most 64 frames
    extra = ["--split", "val", "--mm-samples", "0", "--max-items", "2", "--seed", str(seed)]
    assert cli.main(_args(store, cache, alone, paper) + extra) == 0
    assert cli.main(_args(store, cache, both, paper, tokens) + extra) == 0
    capsys.readouterr()
    a = json.loads((alone / "results.json").read_text())["splits"][0]
    b = json.loads((both / "results.json").read_text())["splits"][0]
    assert not any("cut to" in n for n in b["notes"]) and "notes" not in a  # the token family's note only
    assert a["paper"]["Ours"] == b["paper"]["Ours"] and a["plausibility"]["Ours"] == b["plausibility"]["Ours"]


def test_token_takes_are_seeded(setup, hash_encoder):
    """The token family's take of an item is its request's seed: the same seed the same motion, another another."""
    store, _, tokens, cache, _ = setup
    methods, words = load_methods([str(tokens)], None, cache)
    gen = methods[TOKEN_METHOD]
    assert words[TOKEN_METHOD] is None and gen.fit is None and not pipeline.takes_initial_pose(gen)
    items = [pipeline.crop_item(it, 60) for it in pipeline.select_items(store, "test", "one")[:2]]
    sentences, lengths = [it.sentence for it in items], [len(it.positions) for it in items]
    starts = [initial_state(it.positions) for it in items]
    a, _ = pipeline.generate_items(gen, sentences, lengths, None, starts, seeds=[0, 0])
    b, _ = pipeline.generate_items(gen, sentences, lengths, None, starts, seeds=[0, 0])
    c, _ = pipeline.generate_items(gen, sentences, lengths, None, starts, seeds=[1, 1])
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])
    assert [len(p) for p in a] == lengths
    np.testing.assert_allclose(a[0][0, 0, [0, 2]], starts[0][0], atol=1e-3)  # from the ground truth's position


def test_window_protocol_and_refusals(setup, hash_encoder, capsys):
    store, paper, tokens, cache, root = setup
    out = root / "code"
    args = _args(store, cache, out, paper, tokens) + ["--protocol", "ghosh2021-code", "--mm-samples", "0"]
    assert cli.main([*args, "--code-window", "100"]) == 1  # the tiny generator decodes 64 frames at most
    err = capsys.readouterr().err.strip()
    assert "--code-window 100" in err and "choose --code-window <= 64" in err and len(err.splitlines()) == 1
    assert cli.main([*args, "--code-window", "16"]) == 0
    capsys.readouterr()
    test = json.loads((out / "results.json").read_text())["splits"][0]
    assert test["paper"][TOKEN_METHOD]["cee"] == "n/a" and isinstance(test["paper"]["Ours"]["cee"], float)
    assert any("each window a fresh take" in n for n in test["notes"])


def test_token_file_without_its_sentence_encoder_is_one_line(setup, capsys, monkeypatch):
    """A token file whose sentence encoder is not this installation's: refused in one line naming the file."""
    store, _, tokens, cache, root = setup

    class Other(HashEncoder):
        identity = "test-hash:other"

    monkeypatch.setattr("kinetext.generation.masked.sentence_encoder", lambda name: Other())
    assert cli.main(_args(store, cache, root / "refused", tokens)) == 1
    err = capsys.readouterr().err.strip()
    assert str(tokens) in err and "test-hash:other" in err and len(err.splitlines()) == 1


def test_fidelity_scores_both_families(setup, hash_encoder, capsys):
    store, paper, tokens, _, root = setup
    out = root / "fidelity"
    args = ["evaluate", str(paper), str(tokens), "--fidelity", "--data", str(store.path), "--out", str(out)]
    assert cli.main([*args, "--names", "paper", "tokens", "--paths", "user-whole,paper"]) == 0
    capsys.readouterr()
    data = json.loads((out / "fidelity.json").read_text())
    got = {(r["name"], r["path"]) for r in data["results"]}
    assert got == {(n, p) for n in ("paper", "tokens") for p in ("user-whole", "paper")}
    assert "tokens: the token family" in data["meta"]["own_start"]
    assert "from its own start pose" in (out / "fidelity.md").read_text()
