"""The checkpoint that ships inside the package: it loads alone, and the README's command works offline."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from kinetext.generation.generate import BUNDLED_CHECKPOINT, Generator
from kinetext.io.bvh import parse_bvh
from kinetext.models.checkpoint import load_checkpoint
from kinetext.skeleton import NUM_JOINTS

README_SENTENCE = "a person walks forward, then waves with the right hand"


def test_bundled_checkpoint_is_shipped_small_and_self_contained():
    assert BUNDLED_CHECKPOINT.exists(), f"{BUNDLED_CHECKPOINT} is missing from the package"
    assert BUNDLED_CHECKPOINT.stat().st_size <= 25 * 2**20
    ck = load_checkpoint(BUNDLED_CHECKPOINT)
    assert ck.kind == "ours" and ck.config.preset == "cpu"
    assert ck.text_encoder["spec"].startswith("minilm")  # the offline default: nothing to download
    assert ck.length_model is not None and len(ck.mean) == len(ck.std) == 64
    # the default start pose stands still (root ground speed below 60 mm/s)
    raw = np.asarray(ck.initial_pose["values"]) * ck.std + ck.mean
    assert np.hypot(raw[61], raw[62]) * ck.fps < 60


def test_bundled_model_follows_the_sentence():
    g = Generator.load()
    walk = g.generate("a person walks forward", seconds=6, seed=0).positions
    wave = g.generate("a person waves with the right hand", seconds=6, seed=0).positions
    walked = np.linalg.norm(walk[-1, 0, [0, 2]] - walk[0, 0, [0, 2]])
    waved = np.linalg.norm(wave[-1, 0, [0, 2]] - wave[0, 0, [0, 2]])
    assert walked > 1500, f"walking 6 s covered only {walked:.0f} mm"
    assert walked > 3 * waved, f"waving travelled {waved:.0f} mm vs walking {walked:.0f} mm"
    # the right wrist (joint 10) goes higher when waving the right hand than when walking
    assert wave[:, 10, 1].max() > walk[:, 10, 1].max() + 200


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
