"""Run folders and resumes (issue 33: 10 and the option lines): a resumed run refuses another dataset store and
a state it cannot restore in one line; prepare reads its --out's index.json bounded (a FIFO is not waited on) and
names the store on a full disk; --from-file lines end at newlines only; the demo caps an automatic length before
generating."""

from __future__ import annotations

import json
import os

import pytest
from model_fixtures import ENCODER_INFO, synthetic_store, word_features
from safetensors import safe_open
from safetensors.torch import save_file
from synthetic_data import write_kitml_folder

from kinetext import cli


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    root = tmp_path_factory.mktemp("stores")
    return synthetic_store(root / "a", n_train=8, n_val=4), synthetic_store(root / "b", n_train=8, n_val=4, seed=1)


@pytest.fixture
def fake_words(monkeypatch):
    from kinetext.training import trainer

    monkeypatch.setattr(trainer, "text_features", lambda spec, cache: (word_features(), ENCODER_INFO))


def _train(store, out, *extra):
    return cli.main(["train", "--data", str(store.path), "--out", str(out), "--preset", "cpu", "--batch-size", "4",
                     "--no-progress", "--threads", "1", "--max-steps", "2", *extra])  # fmt: skip


def _tamper_state(path, **changes):
    with safe_open(str(path), framework="pt") as f:
        meta = dict(f.metadata())
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    state = json.loads(meta["training_state"])
    for k, v in changes.items():
        if v is None:
            state.pop(k, None)
        else:
            state[k] = v
    meta["training_state"] = json.dumps(state)
    save_file(tensors, str(path), metadata=meta)


def test_resume_refuses_another_store_and_an_unrestorable_state(stores, tmp_path, capsys, fake_words):
    a, b = stores
    out = tmp_path / "run"
    assert _train(a, out) == 0
    capsys.readouterr()
    before = (out / "latest.safetensors").read_bytes()
    assert _train(b, out, "--resume", "--max-steps", "4") == 1
    err = _error(capsys)
    assert "was trained on another dataset store" in err and str(b.path) in err
    assert (out / "latest.safetensors").read_bytes() == before
    _tamper_state(out / "latest.safetensors", scheduler=None)
    assert _train(a, out, "--resume", "--max-steps", "4") == 1
    assert "training_state lacks 'scheduler'" in _error(capsys)
    _tamper_state(out / "latest.safetensors", scheduler={"bogus": 1}, optimizer_groups=[{"lr": 1}])
    assert _train(a, out, "--resume", "--max-steps", "4") == 1
    assert "cannot be restored" in _error(capsys)


def test_prepare_does_not_wait_on_a_fifo_index_and_names_the_store_on_a_full_disk(tmp_path, capsys, monkeypatch):
    src = write_kitml_folder(tmp_path / "kit", n=3)
    out = tmp_path / "s"
    out.mkdir()
    os.mkfifo(out / "index.json")
    argv = ["prepare", "--source", "kitml", "--input", str(src), "--no-progress", "--workers", "1"]
    assert cli.main([*argv, "--out", str(out)]) == 1
    assert "not a dataset store" in _error(capsys)
    from kinetext.data import store as store_mod

    def full(path, arr):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store_mod, "_save_npy", full)
    assert cli.main([*argv, "--out", str(tmp_path / "t")]) == 1
    err = _error(capsys)
    assert f"cannot write the dataset store {tmp_path / 't'}" in err and "No space left" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kit", "s"]  # the work folder and its record removed


def test_from_file_lines_end_at_newlines_only(tmp_path):
    from kinetext.generation.batch import read_sentences

    src = tmp_path / "s.txt"
    src.write_text("a person walks\u2028forward slowly\r\n\n# a comment\na person\x85runs\x0c fast\x1c\n")
    assert read_sentences(src) == ["a person walks\u2028forward slowly", "a person\x85runs\x0c fast"]  # two, not five


def test_demo_caps_an_automatic_length_before_generating(tmp_path):
    from kinetext.demo.app import DemoBackend, DemoConfig

    calls = []

    class Gen:
        fps = 12.5

        def planned_frames(self, sentence):
            return 50_000  # a tampered length model's prediction

        def generate(self, sentence, seconds=None, seed=0):
            calls.append(seconds)
            return type("R", (), {"frames": int((seconds or 4000) * 12.5), "fps": 12.5})()

    backend = DemoBackend(DemoConfig(workdir=str(tmp_path)), generator=Gen())
    backend._generate("a person walks", 0.0, 0)
    assert calls == [backend.config.max_seconds]  # one generation, at the cap: never the full 50,000 frames


def test_demo_length_message_shows_the_value_given():
    from kinetext.demo.app import DemoInputError, clean_seconds

    with pytest.raises(DemoInputError, match=r"got 12.0000001"):
        clean_seconds(12.0000001, 12.0)


def test_resume_does_not_wait_on_a_fifo_metrics_file(stores, tmp_path, capsys, fake_words):
    a, _ = stores
    out = tmp_path / "run"
    assert _train(a, out) == 0
    capsys.readouterr()
    (out / "metrics.csv").unlink()
    os.mkfifo(out / "metrics.csv")
    assert _train(a, out, "--resume", "--max-steps", "4") == 1
    err = _error(capsys)
    assert "metrics.csv: cannot read metrics file (it is a FIFO" in err


def test_a_second_train_into_a_running_runs_folder_is_refused(stores, tmp_path, capsys, fake_words):
    from kinetext.atomic import folder_lock

    a, _ = stores
    out = tmp_path / "run"
    out.mkdir()
    with folder_lock(out, "this run folder"):  # as a first `train` holds it while it runs
        assert _train(a, out) == 1
        err = _error(capsys)
        assert f"another kinetext command (pid {os.getpid()}) is writing this run folder" in err
        assert sorted(p.name for p in out.iterdir()) == [".kinetext.lock"]  # nothing of the second run
    assert _train(a, out) == 0 and not (out / ".kinetext.lock").exists()


def test_train_with_a_bad_store_leaves_no_folder(tmp_path, capsys):
    assert (
        cli.main(["train", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "run"), "--no-progress"]) == 1
    )
    assert f"{tmp_path / 'nowhere'}: not a dataset store" in _error(capsys)
    assert not (tmp_path / "run").exists()
