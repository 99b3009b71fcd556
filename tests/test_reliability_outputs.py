"""Outputs are never replaced by surprise (issue 33, data loss 3-5): the final existence check is made at the
atomic rename (a hard link, which fails on an existing name), a batch folder is locked while a batch writes it,
and evaluate refuses its report files before evaluating and again at each rename. Races are played in-process:
the "other writer" runs inside a hook at the moment the real one would be racing it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from model_fixtures import toy_glove_checkpoint

from kinetext import cli
from kinetext.atomic import OWNER_SUFFIX, atomic_path, atomic_write_text, folder_lock, no_replace
from kinetext.evaluation import report
from kinetext.generation import batch
from kinetext.generation.generate import Generator


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return toy_glove_checkpoint(tmp_path_factory.mktemp("ckpt") / "toy.safetensors")


def _error(capsys) -> str:
    """The one error line (warnings about the toy checkpoint's pose may come before it), no traceback."""
    err = capsys.readouterr().err.strip()
    errors = [line for line in err.splitlines() if "warning:" not in line]
    assert len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


# ---- the rename is the check ---------------------------------------------------------------------------------


def test_two_writers_to_one_file_one_wins_and_the_other_is_told(tmp_path):
    target = tmp_path / "walk.npy"
    # the inner (second) commits first; the outer then finds the name taken
    with (
        pytest.raises(FileExistsError) as e,
        atomic_path(target, exclusive=True) as first,
        atomic_path(target, exclusive=True) as second,
    ):
        first.write_bytes(b"first")
        second.write_bytes(b"second")
    assert target.read_bytes() == b"second"
    assert str(target) in str(e.value) and "--overwrite" in str(e.value) and "appeared while" in str(e.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.npy"]  # no temp, no owner record left


def test_no_replace_keeps_a_file_made_meanwhile_and_a_dangling_link(tmp_path):
    target = tmp_path / "r.md"
    with no_replace(), pytest.raises(FileExistsError), atomic_path(target) as tmp:
        tmp.write_text("ours")
        target.write_text("the user's, made while we wrote")
    assert target.read_text() == "the user's, made while we wrote"
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere")
    with pytest.raises(FileExistsError):
        atomic_write_text(link, "x", exclusive=True)
    assert link.is_symlink() and not (tmp_path / "nowhere").exists()
    with no_replace(False):  # --overwrite: replaced as before
        atomic_write_text(target, "replaced")
    assert target.read_text() == "replaced"


def test_generate_keeps_a_file_created_after_its_early_check(checkpoint, tmp_path, monkeypatch, capsys):
    out = tmp_path / "walk.npy"
    real = Generator.generate

    def and_meanwhile(self, *a, **kw):  # another run writes the file between the early check and our rename
        result = real(self, *a, **kw)
        out.write_bytes(b"another run's output")
        return result

    monkeypatch.setattr(Generator, "generate", and_meanwhile)
    argv = ["generate", "a person walks", "-o", str(out), "--checkpoint", str(checkpoint), "--frames", "12"]
    assert cli.main(argv) == 1
    err = _error(capsys)
    assert str(out) in err and "appeared while this command ran" in err and "--overwrite" in err
    assert out.read_bytes() == b"another run's output"
    assert [p.name for p in tmp_path.iterdir()] == ["walk.npy"]
    assert cli.main([*argv, "--overwrite"]) == 0 and out.read_bytes() != b"another run's output"


def test_generate_removes_what_a_killed_run_left(checkpoint, tmp_path):
    code = (
        "import os, signal; from kinetext.atomic import atomic_path\n"
        f"cm = atomic_path({str(tmp_path / 'walk.gif')!r}); tmp = cm.__enter__(); tmp.write_bytes(b'GIF8 half')\n"
        "os.kill(os.getpid(), signal.SIGKILL)"
    )
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == -signal.SIGKILL
    left = sorted(p.name for p in tmp_path.iterdir())
    assert len(left) == 2 and any(n.endswith(OWNER_SUFFIX) for n in left)  # the temp and its owner record
    (tmp_path / ".walk.gif.20240101.gif").write_text("the user's")  # looks like a temp; no record
    argv = ["generate", "a person walks", "-o", str(tmp_path / "walk.npy"), "--checkpoint", str(checkpoint)]
    assert cli.main([*argv, "--frames", "12"]) == 0
    # the killed run's target was walk.gif: only a run writing walk.gif removes it
    assert len(list(tmp_path.iterdir())) == 4
    assert cli.main(["generate", "a person walks", "-o", str(tmp_path / "walk.gif"), "--checkpoint", str(checkpoint),
                     "--frames", "4", "--dpi", "20"]) == 0  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == [".walk.gif.20240101.gif", "walk.gif", "walk.npy"]


# ---- a batch folder is locked while a batch writes it -------------------------------------------------------


SENTENCES = [f"a person {v} {h}" for v in ("walks", "waves", "jumps") for h in ("slowly", "quickly")]


def _batch(checkpoint, src, out, *extra):
    argv = ["generate", "--from-file", str(src), "-o", str(out), "--checkpoint", str(checkpoint), "--frames", "12",
            "--quiet", "--batch-size", "2", *extra]  # fmt: skip
    return cli.main(argv)


def test_a_second_batch_in_the_same_folder_is_refused_while_the_first_writes(checkpoint, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(batch, "CHUNK_SENTENCES", 2)
    src = tmp_path / "s.txt"
    src.write_text("\n".join(SENTENCES) + "\n")
    out = tmp_path / "out"
    real = Generator.generate_batch
    second: list[int] = []

    def with_a_second_run(self, s, **kw):
        if not second:  # the second run starts mid-run of the first, here in the same process
            second.append(_batch(checkpoint, src, out))
            second.append(len([ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]))
        return real(self, s, **kw)

    monkeypatch.setattr(Generator, "generate_batch", with_a_second_run)
    assert _batch(checkpoint, src, out) == 0
    assert second == [1, 1]  # refused, in one line
    manifest = json.loads((out / "manifest.json").read_text())
    assert [m["sentence"] for m in manifest["items"]] == SENTENCES  # all 6, not the few of an interleaved run
    assert not (out / ".kinetext.lock").exists()
    monkeypatch.setattr(Generator, "generate_batch", real)
    assert _batch(checkpoint, src, out) == 0 and "already complete" in capsys.readouterr().err


def test_folder_lock_names_the_holder_and_a_killed_holder_frees_it(tmp_path):
    with folder_lock(tmp_path), pytest.raises(BlockingIOError) as e, folder_lock(tmp_path):
        pass
    assert f"(pid {os.getpid()})" in str(e.value) and str(tmp_path) in str(e.value)
    holder = subprocess.Popen(
        [sys.executable, "-c", f"from kinetext.atomic import folder_lock\nwith folder_lock({str(tmp_path)!r}):\n"
         "    print('held', flush=True); import time; time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(BlockingIOError), folder_lock(tmp_path):
            pass
        holder.send_signal(signal.SIGKILL)
        holder.wait(30)
        with folder_lock(tmp_path):  # the kernel dropped the dead holder's lock
            pass
    finally:
        holder.kill()
        holder.wait(30)


def test_a_fifo_or_dev_zero_in_the_batch_folder_is_refused_not_waited_on(checkpoint, tmp_path, capsys):
    src = tmp_path / "s.txt"
    src.write_text("a person walks\n")
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "manifest.json")
    assert _batch(checkpoint, src, out) == 1
    assert "manifest.json: exists" in _error(capsys)
    os.unlink(out / "manifest.json")
    (out / batch.JOURNAL).symlink_to("/dev/zero")
    assert _batch(checkpoint, src, out) == 1
    err = _error(capsys)
    assert batch.JOURNAL in err and "character device" in err


# ---- evaluate's reports --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["report.md", "results.json", "test_ape.csv", "figure5_test.png"])
def test_evaluate_refuses_an_earlier_report_before_evaluating(tmp_path, capsys, name):
    (tmp_path / name).write_text("the user's")
    argv = ["evaluate", str(tmp_path / "never-loaded.safetensors"), "--data", str(tmp_path / "no-store")]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 1
    err = _error(capsys)
    assert f"{tmp_path / name}: exists" in err and "--overwrite" in err
    assert (tmp_path / name).read_text() == "the user's"


def test_evaluate_fidelity_refuses_before_evaluating(tmp_path, capsys):
    (tmp_path / "fidelity.md").write_text("mine")
    argv = ["evaluate", str(tmp_path / "x.safetensors"), "--fidelity", "--data", str(tmp_path / "none")]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 1
    assert "fidelity.md: exists" in _error(capsys)
    assert cli.main([*argv, "--out", str(tmp_path / "fidelity.md")]) == 1
    assert "is not a folder" in _error(capsys)


def test_report_writes_refuse_at_the_rename_and_leave_no_fixed_temp(tmp_path):
    table = report.Table("t", "T", ["a"], [["1"]])
    (tmp_path / "report.md.tmp").write_text("a user's file with the old fixed temp name")
    with no_replace():
        report.write_report(tmp_path, [table])
        with pytest.raises(FileExistsError):
            report.write_report(tmp_path, [table])
    assert (tmp_path / "report.md.tmp").read_text() == "a user's file with the old fixed temp name"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md", "report.md.tmp", "t.csv"]


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--threads", "-1"], "--threads must be in 1..1024, got -1"),
        (["--code-window", "0"], "--code-window must be in 1..10000 frames, got 0"),
        (["--seed", "-1"], "--seed must be a whole number in 0..2**63-1, got -1"),
    ],
)
def test_evaluate_refuses_bad_numbers_in_one_line(tmp_path, capsys, flags, message):
    assert cli.main(["evaluate", "x.safetensors", "--data", str(tmp_path), *flags]) == 1
    assert message in _error(capsys)


def test_a_users_file_named_like_the_lock_is_locked_but_kept(tmp_path):
    (tmp_path / ".kinetext.lock").write_text("my notes")
    with folder_lock(tmp_path):
        assert (tmp_path / ".kinetext.lock").read_text() == "my notes"
    assert (tmp_path / ".kinetext.lock").read_text() == "my notes"
    (tmp_path / "x").mkdir()
    with folder_lock(tmp_path / "x") as lock:
        assert lock.read_text() == str(os.getpid())
    assert not (tmp_path / "x" / ".kinetext.lock").exists()  # its own lock file removed


def test_demo_prunes_only_its_own_request_folders(tmp_path):
    from kinetext.demo.app import DemoBackend, DemoConfig

    backend = DemoBackend(DemoConfig(workdir=str(tmp_path), keep_requests=2), generator=object())
    mine = backend.requests / "my-results"
    mine.mkdir()
    (mine / "take.mp4").write_bytes(b"x")
    made = [backend.new_folder() for _ in range(4)]
    assert (mine / "take.mp4").exists()
    assert sum(p.exists() for p in made) == 2
