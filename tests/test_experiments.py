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
