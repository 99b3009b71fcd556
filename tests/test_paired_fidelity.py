"""experiments/paired_fidelity.py: the paired difference of two checkpoints' fidelity results, with a clip bootstrap."""

from __future__ import annotations

import json

import pytest
from paired_fidelity import judgements, paired_difference  # experiments/


def _write(folder, results: dict[str, list[bool]]) -> None:
    """One fidelity.json with checkpoint NAME's `user` judgements: clip i, one unit each."""
    out = []
    for name, passed in results.items():
        units = [{"clip_id": f"c{i}", "segment": 0, "stream": "", "content": "walk" if i % 2 else "run",
                  "passed": p} for i, p in enumerate(passed)]  # fmt: skip
        out.append({"name": name, "path": "user", "judgements": units})
    folder.mkdir()
    (folder / "fidelity.json").write_text(json.dumps({"meta": {}, "results": out}))


def test_difference_and_interval(tmp_path):
    _write(tmp_path / "r", {"a": [True] * 50 + [False] * 50, "b": [True] * 70 + [False] * 30})
    a, b = judgements(f"{tmp_path / 'r'}:a:user"), judgements(f"{tmp_path / 'r'}:b:user")
    d, lo, hi = paired_difference(a, b, 2000)
    assert d == pytest.approx(20.0)  # 20 clips go from fail to pass
    assert 0.0 < lo < 20.0 < hi < 40.0
    same, lo0, hi0 = paired_difference(a, a, 500)
    assert same == lo0 == hi0 == 0.0  # identical results: no difference, no spread
    walk = [u for u in a if u[3] == "walk"]
    assert paired_difference(a, b, 500, units=walk)[0] == pytest.approx(20.0)  # 10 of the 50 walks


def test_unknown_checkpoint_is_named(tmp_path):
    _write(tmp_path / "r", {"a": [True]})
    with pytest.raises(SystemExit, match="no results for checkpoint 'x'"):
        judgements(f"{tmp_path / 'r'}:x:user")
