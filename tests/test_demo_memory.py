"""The demo's memory stays bounded (issue 21): a loopback loop of requests, each from a new session (as from many
clients), that stops by itself; the server's RSS growth per request must stay well under 2 MB. Also: uploads
are off, and requests with garbage or missing values get a message (not `{"error": null}` and a traceback)."""

from __future__ import annotations

import json
import logging
import statistics
import urllib.error
import urllib.request

import pytest
from demo_fixtures import served_demo
from model_fixtures import toy_glove_checkpoint

from kinetext.demo.app import DemoConfig
from kinetext.render.stick import StickConfig


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return toy_glove_checkpoint(tmp_path_factory.mktemp("ckpt") / "toy.safetensors")


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS")) / 1024


def _call(url: str, data: list, timeout: float = 120) -> tuple[str, object]:
    """One request through Gradio's REST API (POST, then read the event stream): a new session each time.
    Returns (event, payload) of the final event: ("complete", outputs) or ("error", message)."""
    req = urllib.request.Request(
        f"{url}gradio_api/call/generate", data=json.dumps({"data": data}).encode(), method="POST",
        headers={"Content-Type": "application/json"},
    )  # fmt: skip
    with urllib.request.urlopen(req, timeout=timeout) as r:
        event_id = json.loads(r.read())["event_id"]
    event, payload = "", None
    with urllib.request.urlopen(f"{url}gradio_api/call/generate/{event_id}", timeout=timeout) as r:
        for raw in r:
            line = raw.decode().strip()
            if line.startswith("event:"):
                event = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and event in ("complete", "error"):
                payload = json.loads(line.split(":", 1)[1])
                break
    return event, payload


def _growth_per_request(checkpoint, tmp_path, n: int) -> tuple[float, list[float]]:
    cfg = DemoConfig(
        checkpoint=checkpoint, workdir=tmp_path / "demo", max_seconds=2.0, default_seconds=1.0, keep_requests=4,
        max_sessions=4,
        stick=StickConfig(width_in=2.4, height_in=1.8, dpi=40),
    )  # fmt: skip
    with served_demo(cfg) as (_, url):
        samples = []
        warmup = 6  # the first requests fill caches once (fonts, Gradio, the text encoder): not growth
        for i in range(warmup + n):  # a bounded loop: it stops by itself
            event, out = _call(url, ["a person walks forward, then waves", 0.5, i % 3])
            assert event == "complete", (event, out)
            if i >= warmup - 1:
                samples.append(_rss_mb())
    # RSS saw-tooths by 20-50 MB from request to request (allocator arenas, Gradio's queue), so single samples and
    # peaks are noise (a peak-to-peak comparison failed a clean run at 3.6 MB per request): compare the medians of
    # the first and the second half, which a leak raises steadily (11 MB per request before the fix) and a bounded
    # saw-tooth does not
    half = len(samples) // 2
    return (statistics.median(samples[half:]) - statistics.median(samples[:half])) / half, samples


def test_demo_memory_is_bounded_fast(checkpoint, tmp_path):
    # 24 requests: in the suite's process a one-off 20 MB step between the halves reads 1.7 MB per request (over
    # 12 it read 3.3 and failed a clean run once); an injected 11 MB-per-request leak reads 6.8
    per_request, samples = _growth_per_request(checkpoint, tmp_path, 24)
    print(f"RSS over 24 requests (MB): {[round(x) for x in samples]} ({per_request:.2f} MB per request)")
    # in the suite's long-lived process other tests' allocations add 10-20 MB steps; the leak this guards against
    # was ~11 MB per request, and the 60-request run (-m slow) holds growth under 0.5 MB per request
    assert per_request < 3.0, samples


@pytest.mark.slow
def test_demo_memory_is_bounded_60_requests(checkpoint, tmp_path):
    per_request, samples = _growth_per_request(checkpoint, tmp_path, 60)
    print(f"RSS over 60 requests: {samples[0]:.1f} -> {samples[-1]:.1f} MB ({per_request:.2f} MB per request)")
    assert per_request < 0.5, samples


def test_uploads_are_off_and_bad_values_get_a_message(checkpoint, tmp_path, caplog):
    cfg = DemoConfig(checkpoint=checkpoint, workdir=tmp_path / "demo", max_seconds=2.0, default_seconds=1.0)
    with served_demo(cfg) as (backend, url):
        for path in ("gradio_api/upload", "upload"):
            boundary = "xx"
            body = f'--{boundary}\r\nContent-Disposition: form-data; name="files"; filename="a.txt"\r\n\r\nhi\r\n'
            body += f"--{boundary}--\r\n"
            headers = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
            req = urllib.request.Request(f"{url}{path}", data=body.encode(), method="POST", headers=headers)
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(req, timeout=10)
            assert e.value.code == 404, path
        assert not list((backend.workdir / "gradio-cache").rglob("a.txt"))
        with caplog.at_level(logging.ERROR):
            cases = [
                (["a person walks", 1.0, "abc"], "seed must be a whole number"),
                ([["a person walks"], 1.0, 0], "sentence must be a str"),
                (["a person walks", "long", 0], "length must be a number of seconds"),
                (["a person walks", 1.0], "the request has 2 of the 3 inputs"),
                ([None, 1.0, 0], "type a sentence"),
            ]
            for data, message in cases:
                event, payload = _call(url, data)
                assert event == "error" and payload is not None and message in str(payload), (data, payload)
        assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"
        assert _call(url, ["a person bows", 1.0, 5])[0] == "complete"  # and it keeps serving
