"""The web demo: the request function on a tiny trained checkpoint, its limits, and 20 concurrent requests over
loopback HTTP (gradio_client)."""

from __future__ import annotations

import json
import re
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from demo_fixtures import served_demo, tiny_checkpoint

from kinetext import cli
from kinetext.commands import demo_cmd
from kinetext.demo.app import DemoBackend, DemoConfig, DemoInputError, build_app, clean_sentence, view_iframe
from kinetext.io.bvh import parse_bvh
from kinetext.render.export import read_motion_file


@pytest.fixture(scope="module")
def checkpoint(bandai_dir, tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    return tiny_checkpoint(bandai_dir, tmp_path_factory.mktemp("demo-ckpt"))


@pytest.fixture(scope="module")
def backend(checkpoint, tmp_path_factory):
    cfg = DemoConfig(checkpoint=checkpoint, workdir=tmp_path_factory.mktemp("demo"), max_seconds=6.0, keep_requests=8)
    return DemoBackend(cfg)


def test_a_request_gives_video_view_and_downloads(backend):
    r = backend.run("a person walks forward, then waves with the right hand", 2.0, 7)
    assert r.folder.parent == backend.requests
    assert r.video.suffix == ".mp4" and r.video.stat().st_size > 1000
    assert r.video.read_bytes()[4:8] == b"ftyp"
    assert r.view_html.lstrip().lower().startswith("<!doctype html>") and "kinetextViewer" in r.view_html
    frame = view_iframe(r.view_html)
    assert frame.startswith("<iframe") and 'sandbox="allow-scripts"' in frame and "<script" not in frame
    assert sorted(p.suffix for p in r.files) == [".bvh", ".json", ".npy"]
    assert all(p.parent == r.folder for p in [r.video, *r.files])
    bvh = next(p for p in r.files if p.suffix == ".bvh")
    parsed = parse_bvh(bvh)
    assert len(parsed.motion) == 25 and abs(parsed.frame_time - 0.08) < 1e-6
    npy = np.load(next(p for p in r.files if p.suffix == ".npy"))
    assert npy.shape == (25, 21, 3) and np.isfinite(npy).all()
    m = read_motion_file(next(p for p in r.files if p.suffix == ".json"))
    np.testing.assert_allclose(m.positions, npy, atol=0.01)
    meta = json.loads(next(p for p in r.files if p.suffix == ".json").read_text())
    assert meta["seed"] == 7 and len(meta["segments"]) == 2 and "2 segment(s)" in r.status
    again = backend.run("a person walks forward, then waves with the right hand", 2.0, 7)
    np.testing.assert_array_equal(np.load(next(p for p in again.files if p.suffix == ".npy")), npy)


def test_automatic_length_is_capped(backend):
    r = backend.run("a person bows", 0, 0)
    assert 1 <= len(np.load(r.files[1])) <= backend.config.max_seconds * 12.5


@pytest.mark.parametrize(
    ("sentence", "seconds", "seed", "message"),
    [
        ("", 2, 0, "type a sentence"),
        ("   \n\t ", 2, 0, "type a sentence"),
        (None, 2, 0, "type a sentence"),
        ("x" * 301, 2, 0, "301 characters long, at most 300"),
        ("walk " * 2000, 2, 0, "characters long, at most 300"),
        ("?!... ,;", 2, 0, "type a sentence with words"),
        ("\u200b\x00\u200d", 2, 0, "type a sentence with words"),
        ("12 34 🚶", 2, 0, "no letters"),
        ("a \ud800 walk", 2, 0, "lone surrogate"),
        ("a person walks", 7, 0, "between 0 (automatic) and 6 seconds"),
        ("a person walks", -1, 0, "between 0"),
        ("a person walks", float("nan"), 0, "between 0"),
        ("a person walks", "soon", 0, "number of seconds"),
        ("a person walks", 2, 1.5, "whole number"),
        ("a person walks", 2, -3, "whole number"),
        ("a person walks", 2, 2**40, "whole number"),
    ],
)
def test_bad_input_is_refused_with_a_message(backend, sentence, seconds, seed, message):
    with pytest.raises(DemoInputError, match=re.escape(message)):
        backend.run(sentence, seconds, seed)


def test_sentence_cleaning():
    assert clean_sentence("  a person\n walks\tforward ", 300) == "a person walks forward"
    assert clean_sentence("a per\u200bson\x00 walks", 300) == "a person walks"
    assert clean_sentence("une personne marche 🚶", 300) == "une personne marche 🚶"


def test_page_shows_errors_not_tracebacks(backend, monkeypatch):
    import gradio as gr

    demo = build_app(backend)
    fn = next(f.fn for f in demo.fns.values() if f.api_name == "generate")
    with pytest.raises(gr.Error, match="type a sentence"):
        fn("", 2, 0)
    with pytest.raises(gr.Error, match="characters long"):
        fn("a" * 5000, 2, 0)

    def boom(*a, **k):
        raise RuntimeError("secret internals")

    monkeypatch.setattr(backend, "_generate", boom)
    with pytest.raises(gr.Error) as e:
        fn("a person walks", 2, 0)
    assert "internal error" in str(e.value) and "secret" not in str(e.value)


def test_file_names_cannot_leave_the_request_folder(backend):
    folder = backend.new_folder()
    assert backend.file_in(folder, "kinetext.bvh") == folder / "kinetext.bvh"
    for name in ("../kinetext.bvh", "/etc/passwd", "a/b.bvh", ".."):
        with pytest.raises(DemoInputError):
            backend.file_in(folder, name)


def test_old_request_folders_are_pruned(backend):
    for _ in range(12):
        backend.new_folder()
    assert len(list(backend.requests.iterdir())) <= backend.config.keep_requests


def test_demo_command_defaults_to_loopback(checkpoint, monkeypatch):
    seen = {}
    monkeypatch.setattr("kinetext.demo.app.launch", lambda cfg, host, port, block: seen.update(cfg=cfg, host=host))
    assert cli.main(["demo", "--checkpoint", str(checkpoint), "--max-seconds", "8"]) == 0
    assert seen["host"] == "127.0.0.1" and seen["cfg"].max_seconds == 8.0
    assert demo_cmd._is_loopback("::1") and not demo_cmd._is_loopback("0.0.0.0")
    assert cli.main(["demo", "--checkpoint", str(checkpoint), "--max-seconds", "500"]) == 1


def test_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["demo", "--checkpoint", str(tmp_path / "none.safetensors")]) == 1
    assert "no such checkpoint" in capsys.readouterr().err


def test_twenty_concurrent_requests_over_loopback(checkpoint, tmp_path):
    from gradio_client import Client

    cfg = DemoConfig(checkpoint=checkpoint, workdir=tmp_path / "demo", max_seconds=4.0, concurrency=2, max_queue=32)
    with served_demo(cfg) as (backend, url):
        assert url.startswith("http://127.0.0.1:")
        client = Client(url, verbose=False, download_files=str(tmp_path / "client"))
        sentences = [f"a person walks forward {i} steps, then bows" for i in range(20)]
        t0 = time.perf_counter()
        jobs = [client.submit(s, 1.0, i, api_name="/generate") for i, s in enumerate(sentences)]
        results = [j.result(timeout=120) for j in jobs]
        elapsed = time.perf_counter() - t0
        assert len(results) == 20
        for i, (video, view, files, status) in enumerate(results):
            assert Path(video["video"] if isinstance(video, dict) else video).stat().st_size > 1000
            assert "<iframe" in view and f"seed {i}," in status
            bvh = next(Path(f) for f in files if str(f).endswith(".bvh"))
            assert len(parse_bvh(bvh).motion) == 13
        print(f"20 concurrent requests of 1 s each: {elapsed:.1f} s")
        # the server only hands out files it wrote; paths outside are refused
        for bad in ("/etc/passwd", str(backend.workdir / ".." / "x"), str(Path(__file__).resolve())):
            try:
                code = urllib.request.urlopen(f"{url}gradio_api/file={bad}", timeout=10).status
            except urllib.error.HTTPError as e:
                code = e.code
            assert code in (403, 404), (bad, code)
        # an oversized request body is refused before it reaches gradio
        big = urllib.request.Request(f"{url}gradio_api/queue/join", data=b"x" * 100_000, method="POST",
                                     headers={"Content-Type": "application/json"})  # fmt: skip
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(big, timeout=10)
        assert e.value.code == 413
        # error requests are answered in-band, and the server keeps serving
        with pytest.raises(Exception, match="type a sentence"):
            client.predict("", 1.0, 0, api_name="/generate")
        with pytest.raises(Exception, match="10000 characters long"):
            client.predict("a" * 10_000, 1.0, 0, api_name="/generate")
        assert "seed 5," in client.predict("a person bows", 1.0, 5, api_name="/generate")[3]
        assert threading.active_count() < 200


def test_parallel_backend_calls_give_the_same_motion(backend):
    with ThreadPoolExecutor(4) as pool:
        runs = list(pool.map(lambda s: backend.run("a person kicks", 1.0, s), [3, 3, 4, 4]))
    arrays = [np.load(r.files[1]) for r in runs]
    for other in arrays[1:]:  # no race between threads; the seed has no effect on this deterministic model
        np.testing.assert_array_equal(arrays[0], other)


# ---- a generative (token-family) checkpoint: several takes side by side ------------------------------------------


@pytest.fixture(scope="module")
def takes_backend(tmp_path_factory):
    from masked_fixtures import tiny_masked_generator

    gen = tiny_masked_generator(tmp_path_factory.mktemp("masked"))
    cfg = DemoConfig(workdir=tmp_path_factory.mktemp("demo-takes"), max_seconds=6.0, takes=3)
    return DemoBackend(cfg, generator=gen)


def test_a_generative_checkpoint_shows_its_takes_side_by_side(takes_backend):
    sentence = "a person walks, then a person jumps"
    r = takes_backend.run(sentence, 2.0, 7)
    assert r.seeds == [7, 8, 9] and "3 takes, seeds 7..9" in r.status and "2 segment(s)" in r.status
    data = json.loads(re.search(r'id="kinetext-data">(.*?)</script>', r.view_html).group(1))
    assert [t["label"] for t in data["takes"]] == ["seed 7", "seed 8", "seed 9"]
    assert all(t["frames"] == 25 for t in data["takes"])
    assert r.video.name == "kinetext-seed7.mp4" and r.video.read_bytes()[4:8] == b"ftyp"
    names = sorted(p.name for p in r.files)
    assert names == sorted(f"kinetext-seed{s}{e}" for s in (7, 8, 9) for e in (".bvh", ".json", ".npy"))
    arrays = {}
    for seed in (7, 8, 9):
        npy = np.load(r.folder / f"kinetext-seed{seed}.npy")
        arrays[seed] = npy
        alone = takes_backend.generator.generate(sentence, seconds=2.0, seed=seed)
        np.testing.assert_allclose(npy, alone.positions, atol=1e-3)  # the take its seed gives alone
        meta = json.loads((r.folder / f"kinetext-seed{seed}.json").read_text())
        assert meta["seed"] == seed and len(meta["segments"]) == 2
    assert not np.allclose(arrays[7], arrays[8])  # the takes differ
    again = takes_backend.run(sentence, 2.0, 7)
    np.testing.assert_array_equal(np.load(again.folder / "kinetext-seed8.npy"), arrays[8])
    with pytest.raises(DemoInputError, match="seed must be at most 2147483645"):
        takes_backend.run(sentence, 2.0, 2**31 - 2)


def test_the_page_says_how_many_takes_and_the_paper_model_gets_one(takes_backend, backend, checkpoint, monkeypatch):
    assert takes_backend.takes == 3 and backend.takes == 1
    demo = build_app(takes_backend)
    assert any("shows 3 takes" in str(getattr(b, "value", "")) for b in demo.blocks.values())
    fn = next(f.fn for f in demo.fns.values() if f.api_name == "generate")
    video, view, files, status = fn("a person jumps", 1.0, 3)
    assert Path(video).name == "kinetext-seed3.mp4" and len(files) == 9 and "seeds 3..5" in status
    with pytest.raises(ValueError, match="takes must be in 1..12"):
        DemoConfig(takes=13).validate()
    seen = {}
    monkeypatch.setattr("kinetext.demo.app.launch", lambda cfg, host, port, block: seen.update(cfg=cfg))
    assert cli.main(["demo", "--checkpoint", str(checkpoint), "--takes", "5"]) == 0 and seen["cfg"].takes == 5
    assert cli.main(["demo", "--checkpoint", str(checkpoint), "--takes", "0"]) == 1
