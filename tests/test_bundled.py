"""The checkpoint that ships inside the package: it loads alone, and the README's command works offline."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from blender_run import bvh_in_blender, need_blender, y_up_mm

from kinetext.generation.generate import BUNDLED_CHECKPOINT, Generator
from kinetext.io.bvh import parse_bvh
from kinetext.models.bundle import load_bundle
from kinetext.skeleton import NUM_JOINTS

README_SENTENCE = "a person walks forward, then waves with the right hand"


def test_bundled_checkpoint_is_shipped_small_and_self_contained():
    assert BUNDLED_CHECKPOINT.exists(), f"{BUNDLED_CHECKPOINT} is missing from the package"
    assert BUNDLED_CHECKPOINT.stat().st_size <= 25 * 2**20
    ck = load_bundle(BUNDLED_CHECKPOINT)
    assert ck.kind == "ours" and ck.config.preset == "cpu-follow" and ck.model.has_start_head
    assert ck.text_encoder.spec.startswith("minilm")  # the offline default: nothing to download
    assert ck.length.model is not None and len(ck.normalisation.mean) == len(ck.normalisation.std) == 64
    assert (
        ck.vocabulary is not None and ck.vocabulary.counts["walks"] > 100
    )  # the training words (kinetext.text.lexicon)
    # the default start pose stands still (root ground speed below 60 mm/s)
    raw = np.asarray(ck.initial_pose.values) * ck.normalisation.std + ck.normalisation.mean
    assert np.hypot(raw[61], raw[62]) * ck.fps < 60


def test_bundled_model_follows_the_sentence():
    """The sentence steers the motion, measured as the corpus measures its own clips (6 s each)."""
    from kinetext.data.corpus.measure import measure

    g = Generator.load()

    def m(sentence):
        return measure(g.generate(sentence, seconds=6).positions, g.fps)

    walk, back, run = m("a person walks forward"), m("a person walks backwards"), m("a person runs forward")
    assert walk.forward_mm > 3000, f"walking 6 s covered only {walk.forward_mm:.0f} mm forward"
    assert back.forward_mm < -2000, f"walking backwards went {back.forward_mm:.0f} mm along the facing"
    assert run.mean_speed_mm_s > 1.5 * walk.mean_speed_mm_s, (run.mean_speed_mm_s, walk.mean_speed_mm_s)
    left, right = m("a person walks and turns to the left"), m("a person walks and turns to the right")
    assert left.heading_change_deg > 45 and right.heading_change_deg < -45, (left, right)
    wave = m("a person waves with the right hand")
    assert wave.net_mm < 500 and wave.right_hand_raise_mm > 200 and wave.right_hand_mm > 2 * wave.left_hand_mm
    assert m("a person bows").head_lowering_mm > 50
    # a sentence that leaves the side open still turns (data.canonical_side: to the left)
    assert m("a person turns around").max_abs_heading_deg > 90
    # a verb it never saw is read through WordNet (as a synonym its vocabulary holds: "moseys"), and then walks
    amble = g.generate("a woman ambles ahead", seconds=6)
    assert [w for w, _ in amble.rewrites] == ["ambles"] and measure(amble.positions, g.fps).forward_mm > 3000


def test_readme_command_offline(tmp_path: Path):
    env = dict(os.environ, HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1", MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "kinetext.cli", "generate", README_SENTENCE, "-o", "walk.mp4", "-o", "walk.bvh",
           "-o", "walk.npy"]  # fmt: skip
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "walk.mp4").stat().st_size > 10_000
    pos = np.load(tmp_path / "walk.npy")
    assert pos.ndim == 3 and pos.shape[1:] == (NUM_JOINTS, 3) and pos.shape[0] > 25
    bvh = parse_bvh(tmp_path / "walk.bvh")
    assert bvh.motion.shape[0] == pos.shape[0] and abs(bvh.fps - 12.5) < 1e-3


def test_blender_imports_a_generated_bvh_as_the_npy(tmp_path: Path):
    """The bundled model's `.bvh` and `.npy` of one `kinetext generate` call are the same motion in Debian's Blender,
    run headless (tests/blender_run.py; issue: formats agree)."""
    need_blender()  # before the 5 s generate
    cmd = [sys.executable, "-m", "kinetext.cli", "generate", "a person walks forward and turns left", "--seconds",
           "4", "-o", "g.bvh", "-o", "g.npy"]  # fmt: skip
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    pos = np.load(tmp_path / "g.npy")
    frames = [int(t) for t in np.linspace(0, len(pos) - 1, 7).astype(int)]
    blender = bvh_in_blender(tmp_path / "g.bvh", frames, tmp_path / "blender")
    assert blender.result == ["FINISHED"]
    assert blender.fps == pytest.approx(parse_bvh(tmp_path / "g.bvh").fps, rel=1e-6)
    got = y_up_mm(blender.heads)
    for k, t in enumerate(frames):
        assert np.linalg.norm(got[k] - pos[t], axis=-1).max() < 1.0, t
