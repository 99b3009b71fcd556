"""Nothing a user has is destroyed (issue 21): every command refuses to replace a file it did not create in this
run unless told (`--overwrite`), the refusal says what is there and which flag to use, and what a killed run left
half-written is cleaned up by the rerun."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from model_fixtures import ENCODER_INFO, bundle_of, synthetic_store, tiny_config, word_features
from synthetic_data import write_kitml_folder

from kinetext import cli
from kinetext.atomic import atomic_path, claim, remove_stale_temps
from kinetext.data.store import DatasetStore
from kinetext.models.bundle import save_bundle
from kinetext.models.registry import build_model
from kinetext.training.trainer import Trainer


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return synthetic_store(tmp_path_factory.mktemp("store") / "s", n_train=8, n_val=4)


def _model_file(path):
    cfg = tiny_config()
    cfg.model.text_dim = 24
    model = build_model(cfg)
    save_bundle(path, bundle_of(model, cfg, [0.0] * 64, [1.0] * 64, ENCODER_INFO, "medoid_first_frame"))
    return path


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # one line, no traceback
    return err


# ---- 1. evaluate --train-evaluator --out over a model ----------------------------------------------------------


def test_train_evaluator_refuses_to_replace_a_model(store, tmp_path, capsys):
    best = _model_file(tmp_path / "best.safetensors")
    before = best.read_bytes()
    rc = cli.main(["evaluate", "--train-evaluator", "--data", str(store.path), "--out", str(best), "--no-progress"])
    assert rc == 1
    err = _error(capsys)
    assert str(best) in err and "'ours' model checkpoint" in err and "--overwrite" in err
    assert best.read_bytes() == before
    (tmp_path / "folder").mkdir()
    assert cli.main(["evaluate", "--train-evaluator", "--data", str(store.path), "--out", str(tmp_path / "folder")])
    assert "is a folder" in _error(capsys)


# ---- 2. train --out over a finished run -------------------------------------------------------------------------


def _train_args(store, out, *extra):
    return ["train", "--data", str(store.path), "--out", str(out), "--preset", "cpu", "--batch-size", "4",
            "--no-progress", "--threads", "1", *extra]  # fmt: skip


@pytest.fixture
def fake_words(monkeypatch):
    from kinetext.training import trainer

    monkeypatch.setattr(trainer, "text_features", lambda spec, cache: (word_features(), ENCODER_INFO))


def test_train_refuses_a_finished_run_without_resume(store, tmp_path, capsys, fake_words):
    out = tmp_path / "run"
    assert cli.main(_train_args(store, out, "--max-steps", "2")) == 0
    capsys.readouterr()
    saved = {n: (out / n).read_bytes() for n in ("latest.safetensors", "best.safetensors", "config.json")}
    rows = (out / "metrics.csv").read_text()
    assert cli.main(_train_args(store, out, "--max-steps", "2", "--seed", "3")) == 1
    err = _error(capsys)
    assert "holds another run" in err and "latest.safetensors" in err and "--resume" in err and "--overwrite" in err
    assert {n: (out / n).read_bytes() for n in saved} == saved and (out / "metrics.csv").read_text() == rows
    # --overwrite starts afresh: one history in metrics.csv, the new seed in config.json
    assert cli.main(_train_args(store, out, "--max-steps", "2", "--seed", "3", "--overwrite")) == 0
    assert json.loads((out / "config.json").read_text())["seed"] == 3
    with open(out / "metrics.csv") as fh:
        assert [(r["epoch"], r["phase"]) for r in csv.DictReader(fh)] == [("0", "train"), ("0", "val")]
    # --resume where nothing can be resumed is refused, not a silent fresh start
    assert cli.main(_train_args(store, tmp_path / "empty", "--resume")) == 1
    assert "no latest.safetensors to --resume" in _error(capsys)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--max-steps", "0"], "--max-steps must be at least 1, got 0"),
        (["--epochs", "-1"], "--epochs must be at least 1, got -1"),
        (["--threads", "0"], "--threads must be in 1..1024, got 0"),
        (["--device", "banana"], "--device 'banana': use cpu, cuda or cuda:N"),
        (["--lr", "nan"], "--lr must be a positive number, got nan"),
    ],
)
def test_train_refuses_bad_values_in_one_line(store, tmp_path, capsys, flags, message):
    assert cli.main(_train_args(store, tmp_path / "r", *flags)) == 1
    assert message in _error(capsys)
    assert not (tmp_path / "r").exists()  # nothing written, nothing claimed


def test_train_device_cuda_without_cuda_is_one_line(store, tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert cli.main(_train_args(store, tmp_path / "r", "--device", "cuda")) == 1
    assert "--device cuda: no CUDA device is available" in _error(capsys)


def killed_claim(target, kind: str = "file", suffix: str = ".tmp", data: bytes = b"half"):
    """What SIGKILL leaves mid-write: a process claims an owned temp beside `target` (kinetext.atomic.claim), writes
    into it and is killed (no cleanup runs). Returns the temp's path."""
    code = (
        "import os, signal, sys; from pathlib import Path; from kinetext.atomic import claim\n"
        f"o = claim(Path({str(target)!r}), {suffix!r}, {kind!r})\n"
        "p = o.path / 'features.npy' if o.kind == 'dir' else o.path\n"
        f"p.write_bytes({data!r}) if o.kind != 'old' else None\n"
        "print(o.path, flush=True); os.kill(os.getpid(), signal.SIGKILL)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr
    return Path(r.stdout.strip())


def test_killed_training_leftovers_are_removed_and_metrics_not_repeated(store, tmp_path):
    out = tmp_path / "run"
    cfg = tiny_config(epochs=3)  # 8 items / batch 4: 2 steps per epoch
    Trainer(cfg, store, out, word_features(), ENCODER_INFO, progress=False).fit(epochs=1)
    # what SIGKILL during epoch 1 leaves: half-written temp checkpoints and rows written after the last checkpoint
    stale = [killed_claim(out / "best.safetensors"), killed_claim(out / "latest.safetensors")]
    assert all(p.exists() for p in stale)
    # the user's hidden files that merely look like temps (issue 33, 2): no owner record, never touched
    mine = {".metrics.csv.20240101": "k", ".config.json.abcdefgh": "k", ".best.safetensors.ab12cd34.tmp": "k"}
    for name, text in mine.items():
        (out / name).write_text(text)
    (out / "notes.txt").write_text("mine")
    with open(out / "metrics.csv", "a") as fh:
        fh.write("1,4,train,joint,0.001,0.1,1.0,1.0\n")
    result = Trainer(cfg, store, out, word_features(), ENCODER_INFO, progress=False).fit(resume=True)
    assert result.steps == 6
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == sorted(mine)
    assert all((out / n).read_text() == t for n, t in mine.items())
    assert (out / "notes.txt").read_text() == "mine"
    with open(out / "metrics.csv") as fh:
        keys = [(r["epoch"], r["phase"]) for r in csv.DictReader(fh)]
    assert len(keys) == len(set(keys)) == 6, keys  # each epoch's train and val row once


def test_remove_stale_temps_touches_only_owned_temps_of_ended_processes(tmp_path):
    stale = killed_claim(tmp_path / "latest.safetensors")
    other = killed_claim(tmp_path / "other")
    live = claim(tmp_path / "latest.safetensors")  # this (running) process's: kept
    (tmp_path / ".latest.safetensors.ab12cd34.tmp").write_text("looks like a temp, has no record")
    removed = remove_stale_temps(tmp_path, ["latest.safetensors"])
    assert removed == [stale] and not stale.exists() and other.exists() and live.path.exists()
    assert (tmp_path / ".latest.safetensors.ab12cd34.tmp").read_text() == "looks like a temp, has no record"
    # a forged record naming a file that is not its own temp removes nothing
    (tmp_path / "precious").write_text("x")
    forged = {"format": "kinetext-temp-owner/1", "temp": "precious", "target": "precious", "kind": "file", "pid": 1}
    (tmp_path / ".precious.abcdefgh.kinetext-owner").write_text(json.dumps(forged))
    assert remove_stale_temps(tmp_path) == [other]
    assert (tmp_path / "precious").read_text() == "x"
    live.discard()


def test_disk_full_names_the_users_path_not_the_temp(tmp_path):
    target = tmp_path / "model.safetensors"

    with pytest.raises(OSError) as e, atomic_path(target) as tmp:
        tmp.write_text("x")
        raise OSError(28, "No space left on device", str(tmp))
    assert str(target) in str(e.value) and "No space left" in str(e.value) and ".model.safetensors." not in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_checkpoint_write_failure_is_an_oserror_naming_the_file(tmp_path, monkeypatch):
    import safetensors.torch

    from kinetext.models import fileformat

    def full(tensors, filename, metadata=None):
        raise safetensors.SafetensorError(f"Error while serializing: IoError(No space left on device) {filename}")

    monkeypatch.setattr(fileformat, "save_file", full)
    with pytest.raises(OSError) as e:
        _model_file(tmp_path / "m.safetensors")
    assert "cannot write" in str(e.value) and str(tmp_path / "m.safetensors") in str(e.value)
    assert list(tmp_path.iterdir()) == []
    assert safetensors.torch  # the real module is untouched


# ---- 3. prepare --out over a folder that merely has an index.json ------------------------------------------------


def _prepare(src, out, *extra):
    return cli.main(["prepare", "--source", "kitml", "--input", str(src), "--out", str(out), "--no-progress", *extra])


def test_prepare_never_deletes_other_files(tmp_path, capsys):
    src = write_kitml_folder(tmp_path / "kit", n=3)
    d = tmp_path / "d"
    d.mkdir()
    (d / "index.json").write_text("{}")
    (d / "notes.txt").write_text("x")
    for extra in ([], ["--overwrite"]):
        assert _prepare(src, d, *extra) == 1
        assert "not a dataset store" in _error(capsys)
        assert (d / "notes.txt").read_text() == "x" and (d / "index.json").read_text() == "{}"
    # a real store: kept unless --overwrite; a store with the user's files in it: refused even with --overwrite
    assert _prepare(src, tmp_path / "s") == 0
    before = (tmp_path / "s" / "index.json").read_bytes()
    capsys.readouterr()
    assert _prepare(src, tmp_path / "s") == 1
    assert "--overwrite" in _error(capsys) and (tmp_path / "s" / "index.json").read_bytes() == before
    assert _prepare(src, tmp_path / "s", "--overwrite", "--fps", "10") == 0
    assert DatasetStore.open(tmp_path / "s").fps == 10
    (tmp_path / "s" / "evaluator.safetensors").write_text("an evaluator")
    capsys.readouterr()
    assert _prepare(src, tmp_path / "s", "--overwrite") == 1
    assert "evaluator.safetensors" in _error(capsys) and (tmp_path / "s" / "evaluator.safetensors").exists()


def test_killed_prepare_leftovers_are_removed_by_the_rerun(tmp_path):
    src = write_kitml_folder(tmp_path / "kit", n=3)
    stale = killed_claim(tmp_path / "s", "dir")
    assert (stale / "features.npy").exists()
    live = claim(tmp_path / "s", ".tmp", "dir")  # a running process's work in progress is kept
    # hidden folders named like an older version's work folders, made by the user (issue 33, 1): kept
    for name in (".s.old-20240101", f".s.tmp-{2**22 + 12345}-abc123", ".s.old-1"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "f").write_text("x")
    assert _prepare(src, tmp_path / "s") == 0
    left = {p.name for p in tmp_path.iterdir()}
    assert stale.name not in left and live.path.name in left and live.record.name in left
    assert {".s.old-20240101", f".s.tmp-{2**22 + 12345}-abc123", ".s.old-1"} <= left
    assert all((tmp_path / n / "f").read_text() == "x" for n in (".s.old-20240101", ".s.old-1"))
    live.discard()


def test_a_kill_between_the_store_swaps_is_undone_by_the_rerun(tmp_path):
    """SIGKILL after the old store was moved aside and before the new one took its place: the rerun puts the old
    store back (its owner record says so) instead of deleting it."""
    src = write_kitml_folder(tmp_path / "kit", n=3)
    assert _prepare(src, tmp_path / "s") == 0
    before = (tmp_path / "s" / "index.json").read_bytes()
    old = killed_claim(tmp_path / "s", "old", ".old")
    os.replace(tmp_path / "s", old)  # the first rename of the swap; the process is gone before the second
    assert _prepare(src, tmp_path / "t") == 0  # another store's write does not touch it
    assert old.exists() and not (tmp_path / "s").exists()
    from kinetext.data.store import remove_stale_work

    assert remove_stale_work(tmp_path / "s") == [old]
    assert (tmp_path / "s" / "index.json").read_bytes() == before and not old.exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--fps", "1e9"], "fps must be in 1..240, got 1000000000.0"),
        (["--fps", "inf"], "fps must be in 1..240, got inf"),
        (["--fps", "nan"], "fps must be in 1..240, got nan"),
        (["--limit", "-1"], "limit must be at least 1"),
        (["--limit", "0"], "limit must be at least 1"),
        (["--workers", "0"], "workers must be in 1..256"),
        (["--workers", "-1"], "workers must be in 1..256"),
    ],
)
def test_prepare_refuses_bad_values_in_one_line(tmp_path, capsys, flags, message):
    src = write_kitml_folder(tmp_path / "kit", n=1)
    assert _prepare(src, tmp_path / "s", *flags) == 1
    assert message in _error(capsys)
    assert not (tmp_path / "s").exists()
