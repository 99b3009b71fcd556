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


def test_takes_write_one_file_per_seed(tmp_path):
    """--takes K: NAME-seedN.EXT for seeds --seed .. --seed+K-1, each recording its seed; refused with --from-file."""
    import json

    base = [sys.executable, "-m", "kinetext.cli", "generate"]
    r = subprocess.run([*base, "a person walks", "--seconds", "2", "--seed", "5", "--takes", "2", "-o",
                        str(tmp_path / "walk.json")], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    for seed in (5, 6):
        assert json.loads((tmp_path / f"walk-seed{seed}.json").read_text())["seed"] == seed
    assert not (tmp_path / "walk.json").exists()
    (tmp_path / "s.txt").write_text("a person walks\n")
    r = subprocess.run([*base, "--from-file", str(tmp_path / "s.txt"), "--takes", "2", "-o", str(tmp_path / "out")],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode != 0 and "--takes applies to one sentence" in r.stderr
