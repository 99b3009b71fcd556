"""The recipe table of docs/model.md from `kinetext evaluate ... --fidelity` outputs.

python experiments/recipe_table.py HELD_OUT_DIR TRAINING_DIR [HELD_OUT_DIR TRAINING_DIR ...]
Each pair: fidelity.json of the same checkpoints scored with `--phrasing held-out` and `--phrasing training`.
Prints one markdown row per checkpoint: all-unit pass rates (user path held-out / training phrasings, paper path
held-out), single clips, turns, running speed, backward walks.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _load(d: str) -> dict[tuple[str, str], dict]:
    data = json.loads((Path(d) / "fidelity.json").read_text())
    return {(r["name"], r["path"]): r for r in data["results"]}


def _pass(r: dict, action: str) -> float:
    return next((x["model_pass"] for x in r["rows"] if x["action"] == action), 0.0)


def _turns(r: dict) -> str:
    return f"{_pass(r, 'walk-turn-left'):.0%} / {_pass(r, 'walk-turn-right'):.0%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", metavar="DIR", help="HELD_OUT_DIR TRAINING_DIR, pairs")
    args = ap.parse_args().dirs
    if len(args) % 2:
        ap.error("give the folders in pairs: HELD_OUT_DIR TRAINING_DIR")
    print(
        "| recipe | user, held-out: all | single | turns pass (L/R) | turn error | run speed | walk-back | "
        "user, training phrasing: all | turns pass (L/R) | paper path, held-out: all |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for held, train in zip(args[::2], args[1::2], strict=True):
        h, t = _load(held), _load(train)
        for name in dict.fromkeys(n for n, _ in h):
            u, ut, p = h[(name, "user")], t[(name, "user")], h.get((name, "paper"))

            paper = f"{p['overall']:.0%}" if p else "n/a"
            print(
                f"| {name} | {u['overall']:.0%} | {u['per_kind'].get('single', 0):.0%} | {_turns(u)} | "
                f"{u['turn_error_deg']:.0f}° | {u['run_speed_ratio']:.0%} | {_pass(u, 'walk-back'):.0%} | "
                f"{ut['overall']:.0%} | {_turns(ut)} | {paper} |"
            )


if __name__ == "__main__":
    main()
