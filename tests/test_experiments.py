"""Every script in experiments/ runs: each Python script's `--help` in this process (its imports resolve, its
arguments parse, as `python experiments/NAME.py --help` does), paper_table.sh's usage line and syntax. The scripts
docs and tests depend on also have real runs in their own tests: results_md.py (test_results_md.py),
paired_fidelity.py (test_paired_fidelity.py), fresh_fidelity.py (test_fidelity.py), layer_probe.py
(test_text_encoders.py); compare_split_whole.py, which compare_clauses.py imports, has no command line and is run by
test_generate.py. experiments/phrasings/ holds blind test sets, not scripts: it is not opened.

    python -m pytest -q tests/test_experiments.py
"""

from __future__ import annotations

import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
MODULES = {"compare_split_whole.py": "test_generate.py"}  # no command line: run by that test
SCRIPTS = sorted(p.name for p in EXPERIMENTS.glob("*.py") if p.name not in MODULES)


def test_every_python_file_is_a_script_or_a_module_run_by_a_test():
    assert "compare_clauses.py" in SCRIPTS and "cmu_rules.py" in SCRIPTS and "demo_screenshot.py" in SCRIPTS
    for module, test in MODULES.items():
        assert (EXPERIMENTS / module).is_file()
        assert f"from {module.removesuffix('.py')} import" in (Path(__file__).parent / test).read_text()


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_help_runs(name, monkeypatch, capsys):
    path = EXPERIMENTS / name
    monkeypatch.setattr(sys, "argv", [str(path), "--help"])
    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # as `python experiments/NAME.py`: its folder on sys.path
    with pytest.raises(SystemExit) as e:
        runpy.run_path(str(path), run_name="__main__")
    out = capsys.readouterr().out
    assert e.value.code in (0, None), out
    assert out.startswith(f"usage: {name}"), out


def test_paper_table_shows_its_usage_and_parses():
    script = EXPERIMENTS / "paper_table.sh"
    assert subprocess.run(["bash", "-n", str(script)], capture_output=True, timeout=30).returncode == 0
    run = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=30)
    assert run.returncode == 1 and "usage: paper_table.sh STORE OUT [EPOCHS] [JOBS]" in run.stderr


# ---- the token family's takes and joins (experiments/masked_takes.py, masked_joins.py) on a tiny model ------------


@pytest.fixture(scope="module")
def tiny_token_family(tmp_path_factory):
    from masked_fixtures import HashEncoder, tiny_masked

    from kinetext.generation.generate import Generator
    from kinetext.generation.masked import MaskedGenerator

    gen, tok, store = tiny_masked(tmp_path_factory.mktemp("masked"))
    paper = Generator.load()
    return MaskedGenerator.load(gen, tokenizer=tok, lengths=paper, fit=None, encoder=HashEncoder()), paper, store


def test_masked_takes_measures_multimodality_and_diversity(tiny_token_family):
    import torch
    from masked_fixtures import ACTIONS
    from masked_takes import captured_groups, measure, table

    from kinetext.evaluation.evaluator import EvaluatorConfig, TextMotionEvaluator

    masked, paper, store = tiny_token_family
    torch.manual_seed(0)
    evaluator = TextMotionEvaluator(EvaluatorConfig(hidden=16, embed_dim=8), 8, "test")  # untrained: a fixed map
    groups = captured_groups(store, ["walk", "jump"])
    assert {a: len(m) for a, m in groups.items()} == {"walk": 2, "jump": 2}  # the 4 validation clips
    rows = measure(masked, paper, store, evaluator, ACTIONS, takes=2, replications=3)
    token, paper_row = rows["token family (2 takes per sentence)"], rows["paper model (one take per sentence)"]
    assert token["motions"] == 4 and token["groups"] == 4 and token["MultiModality"].mean > 0
    assert paper_row["seeds 0 and 1 identical"] and paper_row["MultiModality"].mean == 0.0
    captured = rows["captured (validation clips)"]
    assert captured["groups"] == 2 and captured["MultiModality"].mean > 0 and captured["Diversity"].mean > 0
    assert all(np.isfinite(r["Diversity"].mean) for r in rows.values())
    assert table(rows).count("\n") == len(rows) + 1


def test_masked_joins_measures_the_seams_and_judges_each_segment(tiny_token_family):
    from masked_joins import compose, run, seam_table, steps

    masked, _, _ = tiny_token_family
    items = compose({"walk": ["a person walks.", "someone walks then jumps"], "jump": ["a person jumps", "x"]},
                    [("walk", "jump")], 4)  # fmt: skip
    assert items == [("a person walks, then a person jumps", "walk", "jump")]  # a 3-clause sentence is left out
    p = np.zeros((5, 21, 3))
    p[3:, :, 0] = 100.0  # a 100 mm jump at frame 3
    step, acc = steps(p)
    assert step[3] == 100.0 and np.isnan(step[0]) and acc[2] == acc[3] == 100.0
    figures = seam_table([p], [[3]])
    assert figures["global step seam"] == 100.0 and figures["global step within median"] == 0.0
    r = run(masked, items, [0, 1])
    assert set(r["per action"]) == {"walk", "jump"} and 0 <= r["split first"] <= 1
    assert r["seams"]["pose step seam"] >= 0


def test_masked_joins_judges_while_pairs_composed_and_whole(tiny_token_family):
    from masked_joins import run_while

    masked, _, _ = tiny_token_family
    r = run_while(masked, [("a person walks while waving the right hand", "walk", "wave-right-hand")], seeds=(0, 1))
    assert set(r) == {"composed", "whole"} and r["composed"]["n"] == 2 and 0 <= r["whole"]["arms"] <= 1
