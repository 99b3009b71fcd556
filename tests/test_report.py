"""Tables in the paper's layout, their CSVs, and the Fig. 5-like PNG."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from kinetext.evaluation import protocols, report
from kinetext.evaluation.metrics import table_row_names
from kinetext.skeleton import NUM_JOINTS


@pytest.fixture
def results() -> dict[str, protocols.PaperMetrics]:
    rng = np.random.default_rng(1)
    gt = [rng.normal(0, 100, size=(12, NUM_JOINTS, 3)) for _ in range(3)]
    near = [g + 2.0 for g in gt]
    far = [g + rng.normal(0, 30, size=g.shape) for g in gt]
    codes = rng.normal(size=(3, 8))
    return {
        "Ours": protocols.paper_protocol(gt, near, codes, codes + 0.1),
        "Lin et al.": protocols.paper_protocol(gt, far),  # no codes
    }


def test_paper_tables_layout(results):
    ape, ave, codes = report.paper_tables(results)
    assert ape.columns == ["", "Ours", "Lin et al."]
    assert [r[0] for r in ape.rows] == table_row_names()
    md = ape.to_markdown()
    assert "APE, mm" in md and "| Mean w/o trajectory |" in md
    # Ours is better everywhere: its cells are bold
    mean_line = next(line for line in md.splitlines() if line.startswith("| Mean |"))
    assert f"**{results['Ours'].ape['Mean']:.2f}**" in mean_line
    assert "mm²" in ave.to_markdown()
    cmd = codes.to_markdown()
    assert "| CEE | 0.10 | n/a |" in cmd  # a lone number is not "best": no bold


def test_csv_round_trips_numbers(results):
    ape = report.paper_tables(results)[0]
    rows = list(csv.reader(io.StringIO(ape.to_csv())))
    assert rows[0] == ["", "Ours", "Lin et al."]
    assert rows[1][0] == "Trajectory"
    assert float(rows[-1][1]) == pytest.approx(results["Ours"].ape["Mean"])


def test_estimate_table_csv_has_ci_columns():
    t = report.estimate_table(
        "modern",
        "Modern metrics",
        {"Ground truth": {"FID": report.Estimate(0.0, 0.0), "R@1": report.Estimate(0.5, 0.02)}, "Ours": {}},
        ["R@1", "FID"],
        notes=["comparable across models here only"],
    )
    md = t.to_markdown()
    assert "0.500 ± 0.020" in md and "| Ours | n/a | n/a |" in md and "comparable" in md
    rows = list(csv.reader(io.StringIO(t.to_csv())))
    assert rows[0] == ["Method", "R@1", "R@1 ci95", "FID", "FID ci95"]
    assert rows[1] == ["Ground truth", "0.5", "0.02", "0.0", "0.0"]


def test_mixed_protocols_are_refused(results):
    gt = [np.zeros((4, 64))]
    other = protocols.ghosh2021_code_protocol(gt, gt, window=4)
    with pytest.raises(ValueError, match="different protocols"):
        report.paper_tables({**results, "x": other})


def test_write_report_and_figure(tmp_path, results):
    tables = report.paper_tables(results)
    written = report.write_report(tmp_path / "out", tables, header=["command: kinetext evaluate ..."])
    assert set(written) == {"report.md", "ape.csv", "ave.csv", "cee_see.csv"}
    text = (tmp_path / "out" / "report.md").read_text()
    assert text.count("### ") == 3 and "command: kinetext evaluate" in text
    png = report.plot_figure5(results, tmp_path / "out" / "figure5.png")
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temp files left
