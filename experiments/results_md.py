"""Regenerate the tables of docs/results.md from the output folder of experiments/paper_table.sh.

python experiments/results_md.py OUT [--doc docs/results.md] [--longer DIR] [--check]

OUT is paper_table.sh's OUT: OUT/report/results.json (protocol `paper`), OUT/report-code/results.json (protocol
`ghosh2021-code`) and OUT/<run>/best.safetensors (parameter counts and the training summaries). `--longer DIR`: a
`kinetext evaluate` report (protocol `paper`, same store, evaluator and items) of longer-trained checkpoints, shown
beside ours. Each table sits in the doc between `<!-- results:NAME -->` and `<!-- /results:NAME -->`; the script
replaces what is between the markers and leaves the prose alone (prose that quotes a number is checked by hand).
OUT/report/figure5_test.png is copied to docs/img/results_figure5_test.png. `--check`: write nothing, exit 1 when
the doc differs from what the report gives. Without OUT/report-code (its evaluation still running) the
`ghosh2021-code` blocks and "Against the paper" are left as they are.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

RUNS = {  # display name (paper_table.sh --names) -> run folder
    "Ours": "ours",
    "w/o JT": "wo-jt",
    "w/o 2-St": "wo-2st",
    "w/o Lo": "wo-lo",
    "w/o BERT": "wo-bert",
    "w/o BERT (sized)": "wo-bert-sized",
    "JL2P": "jl2p",
    "Lin et al.": "lin",
}
OURS, JL2P, LIN = "Ours", "JL2P", "Lin et al."
ABLATIONS = ("w/o JT", "w/o 2-St", "w/o Lo", "w/o BERT", "w/o BERT (sized)")
ROWS = ["Trajectory", "Root", "Torso", "Pelvis", "Neck", "Left Arm", "Right Arm", "Left Hip", "Right Hip",
        "Left Foot", "Right Foot", "Mean w/o trajectory", "Mean"]  # fmt: skip
MEAN, MEAN_NT = "Mean", "Mean w/o trajectory"

# The paper's appendix tables (KIT-ML; Tab. APE, AVE, CEE): the official code's arithmetic.
PAPER = {
    "APE": {
        "JL2P": {"Trajectory": 4.12, "Root": 7.28, MEAN_NT: 24.86, MEAN: 22.97},
        "Lin et al.": {"Trajectory": 4.52, "Root": 7.78, MEAN_NT: 26.64, MEAN: 24.63},
        "w/o BERT": {"Trajectory": 1.21, "Root": 3.23, MEAN_NT: 10.93, MEAN: 10.04},
        "w/o JT": {"Trajectory": 1.27, "Root": 3.50, MEAN_NT: 10.96, MEAN: 10.08},
        "w/o 2-St": {"Trajectory": 1.22, "Root": 3.22, MEAN_NT: 10.84, MEAN: 9.97},
        "w/o Lo": {"Trajectory": 1.23, "Root": 3.23, MEAN_NT: 10.93, MEAN: 10.05},
        "Ours": {"Trajectory": 1.22, "Root": 3.21, MEAN_NT: 11.07, MEAN: 10.17},
    },
    "AVE": {
        "JL2P": {MEAN_NT: 30.69, MEAN: 29.58},
        "Lin et al.": {MEAN_NT: 30.75, MEAN: 29.69},
        "w/o BERT": {MEAN_NT: 16.49, MEAN: 15.98},
        "w/o JT": {MEAN_NT: 16.08, MEAN: 15.57},
        "w/o 2-St": {MEAN_NT: 16.60, MEAN: 16.11},
        "w/o Lo": {MEAN_NT: 15.22, MEAN: 14.73},
        "Ours": {MEAN_NT: 15.09, MEAN: 14.66},
    },
    "CEE": {
        "JL2P": 1.06,
        "Lin et al.": 1.92,
        "w/o BERT": 1.10,
        "w/o JT": 0.99,
        "w/o 2-St": 0.67,
        "w/o Lo": 1.04,
        "Ours": 0.53,
    },  # fmt: skip
    "SEE": {
        "JL2P": 0.38,
        "Lin et al.": 1.13,
        "w/o BERT": 0.80,
        "w/o JT": 0.76,
        "w/o 2-St": 0.46,
        "w/o Lo": 0.77,
        "Ours": 0.19,
    },  # fmt: skip
}
NA = "n/a"
MODERN = ["R-precision top-1", "R-precision top-2", "R-precision top-3", "FID", "MM-Dist", "Diversity",
          "MultiModality"]  # fmt: skip
SEGMENT = ["Segment R@1", "Segment R@3", "Segment MM-Dist", "Segment own-clause acc."]


# ---------------------------------------------------------------- formatting
def num(v: object) -> float | None:
    """A finite number, else None ("n/a" strings, NaN, missing)."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def fmt(v: object, digits: int = 2) -> str:
    x = num(v)
    return NA if x is None else f"{x:.{digits}f}"


def fmt_est(e: Mapping | None, digits: int = 3) -> str:
    if not e or num(e.get("mean")) is None:
        return NA
    return f"{e['mean']:.{digits}f} ± {e.get('ci95', 0.0):.{digits}f}"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| --- |" + " ---: |" * (len(header) - 1)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def bold_min(values: Sequence[object], digits: int = 2) -> list[str]:
    """Format a row, the smallest number (at the printed precision) in bold, as the paper marks the best."""
    cells = [fmt(v, digits) for v in values]
    shown = [(i, float(c)) for i, c in enumerate(cells) if c != NA]
    if len(shown) > 1:
        best = min(v for _, v in shown)
        for i, v in shown:
            if v == best:
                cells[i] = f"**{cells[i]}**"
    return cells


def gap(ours: object, other: object) -> str:
    """The paper's "improvement of X %" of ours over other: (other - ours) / other; "higher" when ours is worse."""
    a, b = num(ours), num(other)
    if a is None or b is None or b == 0:
        return NA
    d = (b - a) / b * 100
    return f"{d:.1f} % lower" if d >= 0 else f"{-d:.1f} % higher"


# ---------------------------------------------------------------- the report
def load(path: Path) -> dict:
    d = json.loads(path.read_text())
    return {"header": d["header"], "splits": {s["split"]: s for s in d["splits"]}}


def methods(split: Mapping) -> list[str]:
    return list(split["paper"])


def joint_table(split: Mapping, key: str, digits: int = 2) -> str:
    names = methods(split)
    rows = [[r, *bold_min([split["paper"][n][key][r] for n in names], digits)] for r in ROWS]
    return table(["", *names], rows)


def codes_table(split: Mapping) -> str:
    names = methods(split)
    return table(
        ["Method", *names],
        [[m, *bold_min([split["paper"][n][m.lower()] for n in names])] for m in ("CEE", "SEE")],
    )


def estimate_rows(block: Mapping[str, Mapping], columns: Sequence[str]) -> str:
    return table(["Method", *columns], [[m, *[fmt_est(v.get(c)) for c in columns]] for m, v in block.items()])


def novel_table(split: Mapping) -> str:
    names = methods(split)
    p, mod = split["paper"], split.get("modern", {})
    rows = [
        ["APE mean, pose in the character's frame, w/o trajectory (mm)",
         *bold_min([p[n]["ape_local"][MEAN_NT] for n in names])],
        ["APE Trajectory (mm)", *bold_min([p[n]["ape"]["Trajectory"] for n in names])],
        ["APE mean, global (mm)", *bold_min([p[n]["ape"][MEAN] for n in names])],
        ["CEE", *bold_min([p[n]["cee"] for n in names])],
        ["SEE", *bold_min([p[n]["see"] for n in names])],
        ["R-precision top-3", *[fmt_est(mod.get(n, {}).get("R-precision top-3")) for n in names]],
        ["FID", *[fmt_est(mod.get(n, {}).get("FID")) for n in names]],
    ]  # fmt: skip
    gt = mod.get("Ground truth", {})
    note = (
        f"\n\nGround truth on {split['split']} ({split['items']} items): R-precision top-3 "
        f"{fmt_est(gt.get('R-precision top-3'))}, FID {fmt_est(gt.get('FID'))}."
        if gt
        else ""
    )
    return table(["", *names], rows) + note


def code_vs_paper(split: Mapping) -> str:
    """Each method here (ghosh2021-code, Bandai) beside the paper's (KIT-ML, the official code's arithmetic)."""
    cols = [("APE", "Trajectory"), ("APE", "Root"), ("APE", MEAN_NT), ("APE", MEAN), ("AVE", MEAN), ("CEE", None),
            ("SEE", None)]  # fmt: skip
    header = ["Method"]
    for metric, row in cols:
        label = metric if row is None else f"{metric} {row}"
        header += [f"{label}, here", "paper"]
    rows = []
    for n in methods(split):
        r = split["paper"][n]
        cells = [n]
        for metric, row in cols:
            if row is None:
                here, paper = r[metric.lower()], PAPER[metric].get(n)
            else:
                here, paper = r[metric.lower()][row], PAPER[metric].get(n, {}).get(row)
            cells += [fmt(here), fmt(paper)]
        rows.append(cells)
    return table(header, rows)


def best_ablation(values: Mapping[str, object]) -> tuple[str, float] | None:
    found = [(n, num(values.get(n))) for n in ABLATIONS]
    found = [(n, v) for n, v in found if v is not None]
    return min(found, key=lambda t: t[1]) if found else None


def below(ours: object, other: float) -> str:
    a = num(ours)
    if a is None:
        return NA
    d = (a - other) / a * 100
    return f"{d:.1f} % below ours" if d >= 0 else f"{-d:.1f} % above ours"


def gaps_table(paper_split: Mapping, code_split: Mapping) -> str:
    """The paper's headline comparisons, computed the same way from its tables and from ours."""
    pp, cp = paper_split["paper"], code_split["paper"]

    def paper_v(metric: str, n: str, row: str | None) -> float | None:
        v = PAPER[metric].get(n)
        return v.get(row) if isinstance(v, dict) and row else v

    def cmp(metric: str, other: str, row: str | None, local_key: str | None, local_row: str | None) -> list[str]:
        here_code = cp[OURS][metric.lower()] if row is None else cp[OURS][metric.lower()][row]
        other_code = cp[other][metric.lower()] if row is None else cp[other][metric.lower()][row]
        cells = [gap(paper_v(metric, OURS, row), paper_v(metric, other, row)),
                 f"{gap(here_code, other_code)} ({fmt(here_code)} vs {fmt(other_code)})"]  # fmt: skip
        if local_key is None:
            cells.append("—")
        else:
            a = pp[OURS][local_key] if local_row is None else pp[OURS][local_key][local_row]
            b = pp[other][local_key] if local_row is None else pp[other][local_key][local_row]
            cells.append(f"{gap(a, b)} ({fmt(a)} vs {fmt(b)})")
        return cells

    rows = []
    for other in (JL2P, LIN):
        rows.append([f"APE Mean, ours vs {other}", *cmp("APE", other, MEAN, "ape_local", MEAN)])
        rows.append([f"APE Mean w/o trajectory, ours vs {other}", *cmp("APE", other, MEAN_NT, "ape_local", MEAN_NT)])
    for other in (JL2P, LIN):
        rows.append([f"AVE Mean, ours vs {other}", *cmp("AVE", other, MEAN, "ave_local", MEAN)])
    for other in (JL2P, LIN):
        for m in ("CEE", "SEE"):
            rows.append([f"{m}, ours vs {other}", *cmp(m, other, None, m.lower(), None)])

    def best_cells(res: Mapping, key: str, row: str) -> str:
        b = best_ablation({n: res[n][key][row] for n in res})
        if b is None:
            return NA
        ours = res[OURS][key][row]
        return f"{b[0]}, {below(ours, b[1])} ({fmt(b[1])} vs {fmt(ours)})"

    pb = best_ablation({n: PAPER["APE"][n][MEAN] for n in PAPER["APE"]})
    rows.append(["best ablation on APE Mean", f"{pb[0]}, {below(PAPER['APE'][OURS][MEAN], pb[1])}",
                 best_cells(cp, "ape", MEAN), best_cells(pp, "ape_local", MEAN)])  # fmt: skip

    def lowest(res: Mapping, m: str) -> str:
        vals = {n: num(res[n][m.lower()]) for n in res}
        vals = {n: v for n, v in vals.items() if v is not None}
        best = min(vals.values())
        winners = [n for n, v in vals.items() if f"{v:.2f}" == f"{best:.2f}"]
        if winners == [OURS]:
            return "ours"
        return ", ".join(winners) + f" ({best:.2f}; ours {vals[OURS]:.2f})"

    paper_codes = {n: {"cee": PAPER["CEE"][n], "see": PAPER["SEE"][n]} for n in PAPER["CEE"]}
    for m in ("CEE", "SEE"):
        rows.append([f"lowest {m}", lowest(paper_codes, m), lowest(cp, m), lowest(pp, m)])
    return table(
        ["", "paper (KIT-ML, official code's arithmetic)", "here, `ghosh2021-code`",
         "here, protocol `paper`, pose in the character's frame"],
        rows,
    )  # fmt: skip


# ---------------------------------------------------------------- checkpoints
def run_facts(out: Path, names: Sequence[str]) -> dict[str, dict]:
    """Parameter counts and training summary of each run's best.safetensors (missing runs are left out)."""
    from kinetext.models.bundle import load_bundle

    facts = {}
    for n in names:
        path = out / RUNS.get(n, n) / "best.safetensors"
        if not path.is_file():
            continue
        ck = load_bundle(path)
        model = ck.model
        se = getattr(model, "sentence_encoder", None)
        disc = list(model.discriminator_parameters()) if hasattr(model, "discriminator_parameters") else []
        facts[n] = {
            "params": sum(p.numel() for p in model.parameters()),
            "discriminator": sum(p.numel() for p in disc),
            "sentence_encoder": None if se is None else sum(p.numel() for p in se.parameters()),
            "K": ck.text_encoder.dim,
            "words": (ck.text_encoder.identity or "").split("@")[0],
            "training": {} if ck.training is None else dict(ck.training.values),
        }
    return facts


def budget_table(facts: Mapping[str, Mapping]) -> str:
    rows = []
    for n, f in facts.items():
        t = f["training"]
        best = t.get("best_val") or {}
        rec = best.get("rec") if isinstance(best, dict) else None
        wall = num(t.get("wall_seconds"))
        se = f["sentence_encoder"]
        rows.append([
            n, f"{f['params']:,}", f"{f['discriminator']:,}",
            NA if se is None else f"{se:,}", f"{f['words']} (K = {f['K']:,})",
            str(t.get("steps", NA)), str(t.get("best_epoch", NA)), fmt(rec, 4),
            NA if wall is None else f"{wall / 60:.1f}",
        ])  # fmt: skip
    return table(
        ["Method", "parameters", "of which discriminator", "sentence encoder", "word features", "steps",
         "best epoch", "best val L_R", "wall time (min)"],
        rows,
    )  # fmt: skip


def longer_table(base: Mapping, longer: Mapping) -> str:
    """Ours at the table's budget beside longer-trained checkpoints evaluated on the same items and evaluator."""
    names = methods(longer)
    rows_spec: list[tuple[str, Callable[[Mapping, str], str]]] = [
        ("APE mean, pose in the character's frame, w/o trajectory (mm)",
         lambda s, n: fmt(s["paper"][n]["ape_local"][MEAN_NT])),
        ("APE Trajectory (mm)", lambda s, n: fmt(s["paper"][n]["ape"]["Trajectory"])),
        ("APE mean, global (mm)", lambda s, n: fmt(s["paper"][n]["ape"][MEAN])),
        ("CEE", lambda s, n: fmt(s["paper"][n]["cee"])),
        ("SEE", lambda s, n: fmt(s["paper"][n]["see"])),
        ("R-precision top-3", lambda s, n: fmt_est(s.get("modern", {}).get(n, {}).get("R-precision top-3"))),
        ("FID", lambda s, n: fmt_est(s.get("modern", {}).get(n, {}).get("FID"))),
        ("MM-Dist", lambda s, n: fmt_est(s.get("modern", {}).get(n, {}).get("MM-Dist"))),
        ("Segment own-clause acc.",
         lambda s, n: fmt_est(s.get("compositional", {}).get(n, {}).get("Segment own-clause acc."))),
    ]  # fmt: skip
    rows = [[label, f(base, OURS), *[f(longer, n) for n in names]] for label, f in rows_spec]
    return table(["", f"{OURS} (12 epochs)", *names], rows)


def provenance(report: Mapping, label: str) -> str:
    keep = ("- command:", "- date:", "- machine:", "- store:", "- evaluation time:")
    lines = [ln for ln in report["header"] if ln.startswith(keep)]
    return f"{label}:\n" + "\n".join(lines)


# ---------------------------------------------------------------- the doc
def blocks(out: Path, longer: Path | None = None, facts: Mapping | None = None) -> dict[str, str]:
    """Every generated block of docs/results.md by name."""
    rep = load(out / "report" / "results.json")
    test = rep["splits"]["test"]
    b = {
        "provenance": provenance(rep, "Protocol `paper`"),
        "test_ape_local": joint_table(test, "ape_local"),
        "test_ave_local": joint_table(test, "ave_local"),
        "test_ape": joint_table(test, "ape"),
        "test_ave": joint_table(test, "ave"),
        "test_cee_see": codes_table(test),
        "test_modern": estimate_rows(test.get("modern", {}), MODERN),
        "test_compositional": estimate_rows(test.get("compositional", {}), SEGMENT),
    }
    if (out / "report-code" / "results.json").is_file():  # absent while its evaluation runs: those blocks stay
        code = load(out / "report-code" / "results.json")
        ctest = code["splits"]["test"]
        b["provenance"] += "\n\n" + provenance(code, "Protocol `ghosh2021-code`")
        b |= {
            "code_ape": joint_table(ctest, "ape"),
            "code_ave": joint_table(ctest, "ave"),
            "code_cee_see": codes_table(ctest),
            "code_vs_paper": code_vs_paper(ctest),
            "gaps": gaps_table(test, ctest),
        }
    if "test_novel" in rep["splits"]:
        b["novel"] = novel_table(rep["splits"]["test_novel"])
    if facts is None:
        facts = run_facts(out, methods(test))
    if facts:
        b["budget"] = budget_table(facts)
    if longer is not None:
        b["longer"] = longer_table(test, load(longer / "results.json")["splits"]["test"])
    return b


MARK = re.compile(r"(<!-- results:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /results:(?P=name) -->)", re.S)


def fill(doc: str, generated: Mapping[str, str]) -> tuple[str, list[str]]:
    """The doc with each marked block replaced; also the names of marked blocks the report could not fill."""
    missing: list[str] = []

    def sub(m: re.Match) -> str:
        name = m["name"]
        if name not in generated:
            missing.append(name)
            return m[0]
        return m[1] + generated[name].rstrip("\n") + "\n" + m[4]

    return MARK.sub(sub, doc), missing


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="paper_table.sh's OUT folder")
    ap.add_argument("--doc", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "results.md")
    ap.add_argument("--longer", type=Path, help="a report folder of longer-trained checkpoints (protocol paper)")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if the doc is not up to date")
    args = ap.parse_args(argv)
    doc = args.doc.read_text()
    new, missing = fill(doc, blocks(args.out, args.longer))
    if missing:
        print(f"{args.doc}: no data for blocks {missing}", file=sys.stderr)
    if args.check:
        if new != doc:
            print(f"{args.doc}: out of date with {args.out}", file=sys.stderr)
            return 1
        return 0
    args.doc.write_text(new)
    fig = args.out / "report" / "figure5_test.png"
    if fig.is_file():
        shutil.copyfile(fig, args.doc.parent / "img" / "results_figure5_test.png")
    print(f"{args.doc}: {len(MARK.findall(new))} blocks")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
