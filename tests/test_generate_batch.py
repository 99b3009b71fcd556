"""`kinetext generate` never replaces what it did not write (issue 21): batch mode streams its files to disk a chunk
at a time (bounded memory), a killed batch continues on rerun, another batch or a user's file is refused, and the
input file is never an output. Bad option values are one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from model_fixtures import toy_glove_checkpoint

from kinetext import cli
from kinetext.commands import generate_cmd
from kinetext.generation import batch
from kinetext.generation.generate import Generator

SENTENCES = [f"a person {verb} {how}" for verb in ("walks", "waves", "jumps") for how in ("slowly", "quickly")]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return toy_glove_checkpoint(tmp_path_factory.mktemp("ckpt") / "toy.safetensors")


@pytest.fixture
def sentences(tmp_path):
    src = tmp_path / "sentences.txt"
    src.write_text("\n".join(SENTENCES) + "\n")
    return src


def _batch(checkpoint, src, out, *extra):
    argv = ["generate", "--from-file", str(src), "-o", str(out), "--checkpoint", str(checkpoint), "--frames", "12",
            "--quiet", "--batch-size", "2", *extra]  # fmt: skip
    return cli.main(argv)


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_batch_streams_chunks_and_a_killed_run_continues(checkpoint, sentences, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(batch, "CHUNK_SENTENCES", 2)
    sizes = []
    real = Generator.generate_batch

    def spy(self, s, **kw):
        sizes.append(len(s))
        return real(self, s, **kw)

    monkeypatch.setattr(Generator, "generate_batch", spy)
    whole = tmp_path / "whole"
    assert _batch(checkpoint, sentences, whole) == 0
    assert sizes == [2, 2, 2]  # never more than a chunk in memory
    reference = json.loads((whole / "manifest.json").read_text())
    assert [m["sentence"] for m in reference["items"]] == SENTENCES and not (whole / batch.JOURNAL).exists()

    # killed while writing sentence 3: chunk 0's files and journal lines stay, no manifest yet
    out = tmp_path / "out"
    calls = {"n": 0}
    write = generate_cmd.write_outputs

    def dies(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return write(*a, **kw)

    monkeypatch.setattr(generate_cmd, "write_outputs", dies)
    assert _batch(checkpoint, sentences, out) == 130
    assert not (out / "manifest.json").exists()
    journal = (out / batch.JOURNAL).read_text().splitlines()
    assert len(journal) == 5  # the job, chunk 0, its 2 sentences, chunk 1 begun
    monkeypatch.setattr(generate_cmd, "write_outputs", write)
    capsys.readouterr()
    sizes.clear()
    assert _batch(checkpoint, sentences, out) == 0
    assert "continuing after 2 of 6 sentences" in capsys.readouterr().err
    assert sizes == [2, 2]
    assert json.loads((out / "manifest.json").read_text())["items"] == reference["items"]
    for item in reference["items"]:
        for name in item["files"]:
            assert np.array_equal(np.load(out / name), np.load(whole / name)), name
    # the same batch again: nothing to do; another batch there: refused, then replaced with --overwrite
    assert _batch(checkpoint, sentences, out) == 0
    assert "already complete" in capsys.readouterr().err
    gone = out / reference["items"][4]["files"][0]
    kept = gone.read_bytes()
    gone.unlink()  # the user deleted one output: the rerun says so instead of calling the batch complete
    assert _batch(checkpoint, sentences, out) == 1
    err = _error(capsys)
    assert "1 of its files are gone" in err and gone.name in err and "--overwrite" in err
    gone.write_bytes(kept)
    assert _batch(checkpoint, sentences, out, "--seed", "3") == 1
    err = _error(capsys)
    assert "manifest.json: exists" in err and "--overwrite" in err
    assert _batch(checkpoint, sentences, out, "--seed", "3", "--overwrite") == 0
    assert json.loads((out / "manifest.json").read_text())["seed"] == 3


def test_batch_never_overwrites_its_input_or_a_users_file(checkpoint, sentences, tmp_path, capsys):
    out = tmp_path / "out"
    assert _batch(checkpoint, sentences, out) == 0
    manifest = (out / "manifest.json").read_bytes()
    capsys.readouterr()
    assert _batch(checkpoint, out / "manifest.json", out, "--overwrite") == 1
    assert "would be overwritten" in _error(capsys)
    assert (out / "manifest.json").read_bytes() == manifest
    other = tmp_path / "other"
    other.mkdir()
    mine = other / "0001_a-person-walks-quickly.npy"
    mine.write_bytes(b"the user's file")
    assert _batch(checkpoint, sentences, other) == 1
    err = _error(capsys)
    assert str(mine) in err and "not written by this batch" in err and "--overwrite" in err
    assert mine.read_bytes() == b"the user's file"


def test_single_output_is_not_replaced_without_overwrite(checkpoint, tmp_path, capsys):
    target = tmp_path / "walk.npy"
    target.write_bytes(b"keep")
    argv = ["generate", "a person walks", "--checkpoint", str(checkpoint), "--frames", "12", "-o", str(target)]
    assert cli.main(argv) == 1
    assert "exists" in _error(capsys) and target.read_bytes() == b"keep"
    assert cli.main([*argv, "--overwrite"]) == 0
    assert np.load(target).shape == (12, 21, 3)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--dpi", "20000"], "--dpi must be in 10..600, got 20000"),
        (["--dpi", "3000"], "--dpi must be in 10..600, got 3000"),
        (["--seed", "99999999999999999999999"], "--seed must be a whole number in 0..2**63-1"),
        (["--device", "banana"], "--device 'banana': use cpu, cuda or cuda:N"),
        (["--threads", "0"], "--threads must be in 1..1024, got 0"),
        (["--batch-size", "0"], "--batch-size must be in 1..4096, got 0"),
    ],
)
def test_bad_generate_values_are_one_line(checkpoint, tmp_path, capsys, flags, message):
    argv = ["generate", "a person walks", "--checkpoint", str(checkpoint), "-o", str(tmp_path / "x.npy"), *flags]
    assert cli.main(argv) == 1
    assert message in _error(capsys)
    assert not (tmp_path / "x.npy").exists()


def test_device_cuda_without_cuda_is_one_line(checkpoint, tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    argv = ["generate", "a person walks", "--checkpoint", str(checkpoint), "-o", str(tmp_path / "x.npy")]
    assert cli.main([*argv, "--device", "cuda"]) == 1
    assert "no CUDA device is available" in _error(capsys)


def test_from_file_refusals_name_the_line(checkpoint, tmp_path, capsys):
    src = tmp_path / "s.txt"
    src.write_text("a person walks\n\n# comment\n12 34\n")
    assert _batch(checkpoint, src, tmp_path / "out") == 1
    err = _error(capsys)
    assert f"{src}: line 4: " in err and "no letters" in err
    assert not (tmp_path / "out").exists()


def test_the_batch_module_runs_on_its_own_with_any_writer(tmp_path, monkeypatch, capsys):
    """kinetext.generation.batch without the command: a stand-in generator, a writer of text files; a run killed in
    its second chunk continues on rerun after the first, and the manifest lists every sentence once."""
    from types import SimpleNamespace

    monkeypatch.setattr(batch, "CHUNK_SENTENCES", 2)
    asked: list[list[str]] = []

    class Gen:
        fps, model_id, ckpt = 10.0, "stand-in", SimpleNamespace(metadata={"weights_sha256": "abc"})

        def generate_batch(self, sentences, **kw):
            asked.append(list(sentences))
            return [SimpleNamespace(sentence=s, frames=kw["frames"]) for s in sentences]

    def write(result, targets):
        for t in targets:
            t.write_text(result.sentence)
        return targets, result.frames

    spec = batch.BatchSpec(SENTENCES[:5], ["txt"], frames=7, batch_size=1, options={"dpi": 100})
    out = tmp_path / "out"
    calls = {"n": 0}

    def dies(result, targets):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return write(result, targets)

    with pytest.raises(KeyboardInterrupt):
        batch.run_batch(Gen(), spec, out, dies, progress=False)
    assert not (out / batch.MANIFEST).exists() and (out / "0002_a-person-waves-slowly.txt").exists()
    asked.clear()
    assert batch.run_batch(Gen(), spec, out, write, progress=False) == 0
    assert asked == [SENTENCES[2:4], SENTENCES[4:5]]  # the first chunk kept, the cut one made again
    assert "continuing after 2 of 5 sentences" in capsys.readouterr().err
    manifest = json.loads((out / batch.MANIFEST).read_text())
    assert manifest["job"] == batch.job_record(spec, Gen()) and manifest["job"]["dpi"] == 100
    assert manifest["fps"] == 10.0 and manifest["job"]["weights"] == "abc"
    assert [(m["sentence"], m["frames"], m["files"]) for m in manifest["items"]] == [
        (s, 7, [f"{i:04d}_{batch.slug(s)}.txt"]) for i, s in enumerate(SENTENCES[:5])
    ]
    assert not (out / batch.JOURNAL).exists()
    assert batch.run_batch(Gen(), spec, out, write, progress=False) == 0  # the same job again: nothing to do
    assert "already complete" in capsys.readouterr().err
