"""A per-action fidelity table (the model card's) from `kinetext evaluate ... --fidelity` outputs.

python experiments/card_table.py COLUMN [COLUMN ...]
COLUMN: HEADING=DIR:NAME:PATH, e.g. "previous, held-out=results/old:bundled:user": the checkpoint NAME's PATH
results in DIR/fidelity.json. The first column's report gives the actions, their training takes and ground truth's
pass rate (every column must score the same items). Prints markdown: a row per action (takes), ground truth, each
column's pass rate; then all units, per kind, turn error / confusion and running speed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def load_result(where: str) -> tuple[dict, dict]:
    """DIR:NAME:PATH -> (checkpoint NAME's results on PATH, the report's meta) from DIR/fidelity.json."""
    folder, name, path = where.rsplit(":", 2)
    data = json.loads((Path(folder) / "fidelity.json").read_text())
    for r in data["results"]:
        if r["name"] == name and r["path"] == path:
            return r, data["meta"]
    raise SystemExit(f"{folder}/fidelity.json: no results for checkpoint {name!r} on path {path!r}")


def _result(spec: str) -> tuple[str, dict, dict]:
    heading, _, where = spec.partition("=")
    return heading, *load_result(where)


def _pct(x: float | None) -> str:
    return "n/a" if x is None or x != x else f"{x:.0%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("columns", nargs="+", metavar="COLUMN", help="HEADING=DIR:NAME:PATH")
    cols = [_result(s) for s in ap.parse_args().columns]
    _, first, meta = cols[0]
    takes = meta.get("train_takes", {})
    print("| action (training takes) | ground truth | " + " | ".join(h for h, _, _ in cols) + " |")
    print("| --- | ---: |" + " ---: |" * len(cols))
    for row in first["rows"]:
        a = row["action"]
        rates = [next((x["model_pass"] for x in r["rows"] if x["action"] == a), None) for _, r, _ in cols]
        print(f"| {a} ({takes.get(a, 0)}) | {_pct(row['gt_pass'])} | " + " | ".join(_pct(x) for x in rates) + " |")
    print(f"| **all units** ({meta['units']}) | {_pct(first['overall_gt'])} | "
          + " | ".join(f"**{_pct(r['overall'])}**" for _, r, _ in cols) + " |")  # fmt: skip
    kinds = [k for k in ("single", "sequential", "superimposed") if k in first["per_kind"]]
    if len(kinds) > 1:
        by_kind = [" / ".join(_pct(r["per_kind"].get(k)) for k in kinds) for _, r, _ in cols]
        print(f"| {' / '.join(kinds)} | | " + " | ".join(by_kind) + " |")
    print("| turns: median heading error; left/right confused | | "
          + " | ".join(f"{r['turn_error_deg']:.0f}°; {_pct(r['confusion'])}" for _, r, _ in cols) + " |")  # fmt: skip
    print("| running: median speed / ground truth's | | " + " | ".join(_pct(r["run_speed_ratio"]) for _, r, _ in cols)
          + " |")  # fmt: skip


if __name__ == "__main__":
    main()
