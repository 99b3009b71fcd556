"""Generation's own limits: the default length of a many-clause sentence stays within the 120 s cap, and a "$" in
a sentence is drawn as text (matplotlib would read "$$" as mathtext and fail with an empty message)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from kinetext.generation.generate import MAX_SECONDS, Generator


@pytest.fixture(scope="module")
def bundled():
    return Generator.load()


def test_default_length_is_capped(bundled):
    sentence = "a person walks then " * 50 + "stops"
    frames = bundled.planned_frames(sentence)
    assert 0 < frames <= MAX_SECONDS * bundled.fps
    assert bundled.planned_frames("a person walks forward") < 20 * bundled.fps  # one clause: its own prediction


def test_dollar_signs_in_a_sentence_render(tmp_path):
    out = tmp_path / "walk.png"
    r = subprocess.run([sys.executable, "-m", "kinetext.cli", "generate", "a person walks $$ fast", "--seconds", "2",
                        "-o", str(out)], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 1000
