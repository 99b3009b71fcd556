"""experiments/results_md.py: docs/results.md's tables rendered from paper_table.sh's report JSON."""

from __future__ import annotations

import json

import pytest
from results_md import ROWS, blocks, budget_table, fill, main  # experiments/

NAMES = ["Ours", "w/o JT", "w/o 2-St", "w/o Lo", "w/o BERT", "w/o BERT (sized)", "JL2P", "Lin et al."]


def _metrics(k: int, scale: float) -> dict:
    """Method k's numbers: every row of APE = scale * (10 + k) (+ 0.5 for the trajectory), AVE twice that."""
    ape = {r: scale * (10 + k) + (0.5 if r == "Trajectory" else 0.0) for r in ROWS}
    ave = {r: 2 * v for r, v in ape.items()}
    lin = k == NAMES.index("Lin et al.")
    return {
        "protocol": "paper",
        "ape": ape,
        "ave": ave,
        "ape_local": {r: v / 10 for r, v in ape.items()},
        "ave_local": {r: v / 10 for r, v in ave.items()},
        "cee": "n/a" if lin else 0.1 * (k + 1),
        "see": "n/a" if lin else 0.2 * (k + 1),
    }


def _report(out, folder: str, scale: float, order: list[int]) -> None:
    splits = []
    for split, items in (("test", 781), ("test_novel", 502)):
        paper = {NAMES[k]: _metrics(k, scale) for k in order}
        modern = {"Ground truth": {"R-precision top-3": {"mean": 0.99, "ci95": 0.001}, "FID": {"mean": 0.007}}}
        modern |= {n: {"R-precision top-3": {"mean": 0.9 - 0.01 * k, "ci95": 0.002}} for k, n in enumerate(paper)}
        comp = {n: {"Segment R@1": {"mean": 0.25, "ci95": 0.004}} for n in paper}
        splits.append({"split": split, "items": items, "paper": paper, "modern": modern, "compositional": comp})
    header = ["- command: `kinetext evaluate ...`", "- date: 2026-12-18 05:00 UTC", "- machine: test", "- store: s"]
    (out / folder).mkdir(parents=True)
    (out / folder / "results.json").write_text(json.dumps({"header": header, "splits": splits}))


@pytest.fixture
def out(tmp_path):
    order = list(range(len(NAMES)))
    _report(tmp_path, "report", 1.0, order)
    _report(tmp_path, "report-code", 0.1, order)
    return tmp_path


def test_tables_hold_the_report_values(out):
    b = blocks(out, facts={})
    lines = b["test_ape_local"].splitlines()
    assert lines[0] == "|  | " + " | ".join(NAMES) + " |"
    root = next(ln for ln in lines if ln.startswith("| Root |"))
    assert root.split(" | ")[1:3] == ["**1.00**", "1.10"]  # ours smallest, in bold; w/o JT 11/10
    traj = next(ln for ln in b["test_ape"].splitlines() if ln.startswith("| Trajectory |"))
    assert "**10.50**" in traj and "17.50" in traj  # Lin et al. = 10 + 7
    codes = b["test_cee_see"].splitlines()
    assert codes[2].startswith("| CEE | **0.10** | 0.20") and codes[2].endswith("| n/a |")
    assert "| Ours | n/a | n/a | 0.900 ± 0.002 | n/a |" in b["test_modern"]
    assert "| Ground truth | n/a | n/a | 0.990 ± 0.001 | 0.007 ± 0.000 |" in b["test_modern"]
    assert "Ground truth on test_novel (502 items): R-precision top-3 0.990 ± 0.001, FID 0.007 ± 0.000" in b["novel"]
    # here beside the paper: ghosh2021-code APE Mean of ours = 0.1 * 10 = 1.00, the paper's 10.17
    ours = next(ln for ln in b["code_vs_paper"].splitlines() if ln.startswith("| Ours |"))
    assert ours.split(" | ")[7:9] == ["1.00", "10.17"]
    sized = next(ln for ln in b["code_vs_paper"].splitlines() if ln.startswith("| w/o BERT (sized) |"))
    assert sized.split(" | ")[2] == "n/a"  # not in the paper
    assert "- date: 2026-12-18 05:00 UTC" in b["provenance"] and "- store: s" in b["provenance"]


def test_gaps_are_the_papers_arithmetic(out):
    rows = {ln.split(" | ")[0].lstrip("| "): ln.split(" | ")[1:] for ln in blocks(out, facts={})["gaps"].splitlines()}
    # paper: (22.97 - 10.17) / 22.97; here (code): ours 1.0 vs JL2P 1.6; character frame: 1.0 vs 1.6
    assert rows["APE Mean, ours vs JL2P"][0] == "55.7 % lower"
    assert rows["APE Mean, ours vs JL2P"][1] == "37.5 % lower (1.00 vs 1.60)"
    assert rows["APE Mean, ours vs JL2P"][2].rstrip(" |") == "37.5 % lower (1.00 vs 1.60)"
    assert rows["CEE, ours vs Lin et al."][1].startswith("n/a")
    assert rows["best ablation on APE Mean"][0] == "w/o 2-St, 2.0 % below ours"
    assert rows["best ablation on APE Mean"][1].startswith("w/o JT, 10.0 % above ours")
    assert rows["lowest SEE"][1] == "ours"


def test_fill_replaces_only_the_marked_blocks(out):
    doc = "prose 1.23\n<!-- results:test_cee_see -->\nold\n<!-- /results:test_cee_see -->\n"
    doc += "<!-- results:nope -->\nx\n<!-- /results:nope -->\n"
    new, missing = fill(doc, blocks(out, facts={}))
    assert new.startswith("prose 1.23\n<!-- results:test_cee_see -->\n| Method | Ours")
    assert "old" not in new and "<!-- results:nope -->\nx\n" in new and missing == ["nope"]
    assert fill(new, blocks(out, facts={}))[0] == new  # idempotent


def test_check_mode(out, tmp_path):
    doc = tmp_path / "docs" / "results.md"
    doc.parent.mkdir()
    (doc.parent / "img").mkdir()
    doc.write_text("<!-- results:test_ape -->\n<!-- /results:test_ape -->\n")
    assert main([str(out), "--doc", str(doc), "--check"]) == 1
    assert main([str(out), "--doc", str(doc)]) == 0
    assert main([str(out), "--doc", str(doc), "--check"]) == 0
    assert "| Mean | **10.00** |" in doc.read_text()


def test_budget_table():
    facts = {
        "Ours": {"params": 2758481, "discriminator": 13633, "sentence_encoder": 2363392, "K": 1536,
                 "words": "bert:all-MiniLM-L6-v2",
                 "training": {"steps": 876, "best_epoch": 11, "best_val": {"rec": 0.43299}, "wall_seconds": 1555.0}},
        "Lin et al.": {"params": 1353792, "discriminator": 0, "sentence_encoder": None, "K": 51, "words": "glove",
                       "training": {}},
    }  # fmt: skip
    lines = budget_table(facts).splitlines()
    assert (
        lines[2]
        == "| Ours | 2,758,481 | 13,633 | 2,363,392 | bert:all-MiniLM-L6-v2 (K = 1,536) | 876 | 11 | 0.4330 | 25.9 |"
    )
    assert lines[3] == "| Lin et al. | 1,353,792 | 0 | n/a | glove (K = 51) | n/a | n/a | n/a | n/a |"


def test_without_the_code_report(out):
    import shutil

    shutil.rmtree(out / "report-code")
    b = blocks(out, facts={})
    assert "test_ape_local" in b and "code_ape" not in b and "gaps" not in b
    assert "ghosh2021-code" not in b["provenance"]
