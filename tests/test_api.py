"""The Python API (kinetext/api.py): `kinetext.load().generate(...)` is `kinetext generate`'s road (the same
positions bit for bit, the same files byte for byte), `.save` round-trips, bad calls are refused with a reason,
and `import kinetext` alone stays light."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kinetext
from kinetext import cli
from kinetext.render.export import read_motion_file

SENTENCE = "a person walks forward, then waves with the right hand"


@pytest.fixture(scope="module")
def model():
    return kinetext.load()  # the bundled model, as the README's example


@pytest.fixture(scope="module")
def motion(model):
    return model.generate(SENTENCE, seconds=2, seed=3)


def test_the_api_is_the_command(motion, tmp_path):
    assert cli.main(["generate", SENTENCE, "--seconds", "2", "--seed", "3", "-o", str(tmp_path / "cmd.npy"),
                     "-o", str(tmp_path / "cmd.json")]) == 0  # fmt: skip
    cmd = np.load(tmp_path / "cmd.npy")
    assert motion.positions.dtype == np.float32 and motion.positions.shape == (25, 21, 3) == cmd.shape
    assert motion.positions.tobytes() == cmd.tobytes()  # bit for bit
    assert motion.save(tmp_path / "api.npy").read_bytes() == (tmp_path / "cmd.npy").read_bytes()
    assert motion.save(tmp_path / "api.json").read_bytes() == (tmp_path / "cmd.json").read_bytes()  # metadata too
    assert (motion.fps, motion.frames, motion.seconds, motion.sentence, motion.seed) == (12.5, 25, 2.0, SENTENCE, 3)
    assert len(motion.segments) == 2 and "kinetext-bandai-cmu-cpu" in motion.model_id


def test_save_round_trips_through_npy_and_json(motion, tmp_path):
    back = read_motion_file(motion.save(tmp_path / "m.npy"), fps=motion.fps)
    np.testing.assert_array_equal(back.positions, motion.positions)
    back = read_motion_file(motion.save(tmp_path / "m.json"))
    np.testing.assert_allclose(back.positions, motion.positions, atol=0.005 + 1e-3)  # 0.01 mm rounding
    assert back.fps == motion.fps and back.meta["sentence"] == SENTENCE
    assert json.loads((tmp_path / "m.json").read_text())["seed"] == 3
    html = motion.save(tmp_path / "m.html").read_text(encoding="utf-8")
    assert '"frames":25' in html and "kinetextViewer" in html


def test_options_pass_through_and_bad_calls_are_refused(model, motion, tmp_path):
    page = motion.save(tmp_path / "t.png", titles=("seed 3",))  # an ExportOptions field, handed on
    assert page.stat().st_size > 1000
    with pytest.raises(ValueError, match=r"save: unknown option 'colour' \(known: sentence, "):
        motion.save(tmp_path / "x.npy", colour="red")
    with pytest.raises(ValueError, match=r"x\.obj: unknown output format '\.obj'"):
        motion.save(tmp_path / "x.obj")
    with pytest.raises(ValueError, match=r"seed must be a whole number in 0\.\.2\*\*63-1, got -1"):
        model.generate(SENTENCE, seed=-1)
    with pytest.raises(ValueError, match="seconds or frames, not both"):
        model.generate(SENTENCE, seconds=2, frames=25)
    with pytest.raises(FileNotFoundError, match="nope.safetensors: no such checkpoint"):
        kinetext.load(tmp_path / "nope.safetensors")
    assert not list(tmp_path.glob("x.*"))


def test_takes_side_by_side(model, motion, tmp_path):
    other = model.generate(SENTENCE, seconds=2, seed=4)
    page = kinetext.save_takes(tmp_path / "takes.html", [motion, other]).read_text(encoding="utf-8")
    assert '"label":"seed 3"' in page and '"label":"seed 4"' in page and f'"title":"{SENTENCE}"' in page
    with pytest.raises(ValueError, match="no motions"):
        kinetext.save_takes(tmp_path / "none.html", [])


def test_the_readme_example_runs(tmp_path, monkeypatch, capsys):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", readme, re.S)
    code = [ln for ln in blocks[0].splitlines() if ln.strip()] if blocks else []
    assert "kinetext.load()" in blocks[0] and len(code) == 5  # five lines of code
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], "README.md", "exec"), {})
    assert capsys.readouterr().out.startswith("(50, 21, 3) 12.5 a person walks forward")
    assert read_motion_file(tmp_path / "walk.bvh").positions.shape == (50, 21, 3)


def test_import_kinetext_stays_light():
    code = (
        "import sys, kinetext; print(sorted({'kinetext.api', 'torch', 'numpy'} & set(sys.modules)));"
        "print(kinetext.load.__module__, 'load' in dir(kinetext))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.split("\n")[:2] == ["[]", "kinetext.api True"]
    with pytest.raises(AttributeError, match="module 'kinetext' has no attribute 'nope'"):
        kinetext.nope  # noqa: B018
