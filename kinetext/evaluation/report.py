"""Tables in the paper's layout (Markdown and CSV) and a figure like the paper's Fig. 5 (PNG).

Methods are columns in the APE, AVE and CEE/SEE tables (as in the appendix) and rows in the modern-metrics
tables. Every file is written atomically (a temp file in the same folder, then os.replace).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from kinetext.atomic import atomic_path
from kinetext.atomic import atomic_write_text as _atomic_write_text
from kinetext.evaluation.metrics import NOT_AVAILABLE, table_row_names
from kinetext.evaluation.protocols import PaperMetrics

UNITS = {"paper": ("mm", "mm²"), "ghosh2021-code": ("z-normalised units", "z-normalised units²")}


@dataclass(frozen=True)
class Estimate:
    """A mean with the half-width of its 95 % confidence interval over repeated draws (0 if not repeated)."""

    mean: float
    ci: float = 0.0

    def __str__(self) -> str:
        if not math.isfinite(self.mean):
            return NOT_AVAILABLE
        return f"{self.mean:.3f} ± {self.ci:.3f}"

    def to_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "ci95": self.ci}


@dataclass
class Table:
    """A titled table: `columns` names the header, each row is a list of cells (str, float or Estimate)."""

    name: str
    title: str
    columns: list[str]
    rows: list[list[object]]
    notes: list[str] = field(default_factory=list)
    bold_min_rows: bool = False  # bold each row's smallest number (the paper's tables mark the best)

    def _cells(self, row: Sequence[object]) -> list[str]:
        return [_fmt(c) for c in row]

    def to_markdown(self) -> str:
        lines = [f"### {self.title}", ""]
        lines.append("| " + " | ".join(self.columns) + " |")
        lines.append("|" + "|".join([" --- "] + [" ---: "] * (len(self.columns) - 1)) + "|")
        for row in self.rows:
            cells = self._cells(row)
            if self.bold_min_rows:
                nums = [(i, c) for i, c in enumerate(row) if isinstance(c, float) and math.isfinite(c)]
                if len(nums) > 1:
                    best = min(v for _, v in nums)
                    for i, v in nums:
                        if v == best:
                            cells[i] = f"**{cells[i]}**"
            lines.append("| " + " | ".join(cells) + " |")
        for note in self.notes:
            lines += ["", note]
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        estimates = any(isinstance(c, Estimate) for row in self.rows for c in row)
        if estimates:  # an Estimate becomes two columns: mean and ci95
            header = [self.columns[0]]
            for col in self.columns[1:]:
                header += [col, f"{col} ci95"]
            w.writerow(header)
            for row in self.rows:
                out = [row[0]]
                for c in row[1:]:
                    out += [c.mean, c.ci] if isinstance(c, Estimate) else [_fmt_csv(c), ""]
                w.writerow(out)
        else:
            w.writerow(self.columns)
            for row in self.rows:
                w.writerow([_fmt_csv(c) for c in row])
        return buf.getvalue()


def _fmt(c: object) -> str:
    if isinstance(c, float):
        return NOT_AVAILABLE if not math.isfinite(c) else f"{c:.2f}"
    return str(c)


def _fmt_csv(c: object) -> object:
    if isinstance(c, float):
        return repr(c) if math.isfinite(c) else NOT_AVAILABLE
    return c


def _num(v: float | str) -> float | str:
    return float(v) if isinstance(v, int | float) else v


def paper_tables(results: Mapping[str, PaperMetrics]) -> list[Table]:
    """The APE, AVE and CEE/SEE tables, methods as columns in the given order."""
    if not results:
        raise ValueError("no methods to tabulate")
    protocols = {r.protocol for r in results.values()}
    if len(protocols) != 1:
        raise ValueError(f"methods were evaluated with different protocols: {sorted(protocols)}")
    protocol = protocols.pop()
    ape_unit, ave_unit = UNITS.get(protocol, ("", ""))
    names = list(results)
    rows = table_row_names()
    ape = Table(
        "ape",
        f"Average Positional Error (APE, {ape_unit}), protocol {protocol}",
        ["", *names],
        [[row, *[float(results[n].ape[row]) for n in names]] for row in rows],
        bold_min_rows=True,
    )
    ave = Table(
        "ave",
        f"Average Variance Error (AVE, {ave_unit}), protocol {protocol}",
        ["", *names],
        [[row, *[float(results[n].ave[row]) for n in names]] for row in rows],
        bold_min_rows=True,
    )
    codes = Table(
        "cee_see",
        f"Content and Style Encoding Errors (CEE, SEE), protocol {protocol}",
        ["Method", *names],
        [["CEE", *[_num(results[n].cee) for n in names]], ["SEE", *[_num(results[n].see) for n in names]]],
        notes=["n/a: the model has no pose/sentence codes."]
        if any(isinstance(v, str) for n in names for v in (results[n].cee, results[n].see))
        else [],
        bold_min_rows=True,
    )
    tables = [ape, ave, codes]
    if all(r.ape_local for r in results.values()):
        note = (
            "kinetext's addition: joint rows on the pose in the character's own frame (root x/z at the origin, "
            "facing +z), so that the trajectory's error is not counted again in every joint; Trajectory and the "
            "means as above."
        )
        for key, title, unit in (("ape_local", "APE", ape_unit), ("ave_local", "AVE", ave_unit)):
            tables.append(
                Table(
                    f"{key}",
                    f"{title} of the pose in the character's frame ({unit}), protocol {protocol}",
                    ["", *names],
                    [[row, *[float(getattr(results[n], key)[row]) for n in names]] for row in rows],
                    notes=[note],
                    bold_min_rows=True,
                )
            )
    return tables


def estimate_table(
    name: str,
    title: str,
    results: Mapping[str, Mapping[str, Estimate]],
    columns: Sequence[str],
    notes: Sequence[str] = (),
) -> Table:
    """Methods as rows, metrics as columns, each cell `mean ± ci95`; a missing metric is "n/a"."""
    rows = [[method, *[vals.get(c, NOT_AVAILABLE) for c in columns]] for method, vals in results.items()]
    return Table(name, title, ["Method", *columns], rows, notes=list(notes))


def plot_figure5(results: Mapping[str, PaperMetrics], path: str | os.PathLike) -> Path:
    """A figure like the paper's Fig. 5: APE (left) and AVE (middle) per table row, CEE/SEE (right), per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    rows = table_row_names()
    protocol = next(iter(results.values())).protocol
    ape_unit, ave_unit = UNITS.get(protocol, ("", ""))
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), gridspec_kw={"width_ratios": [3, 3, 1.3]})
    colours = plt.get_cmap("tab10")
    x = list(range(len(rows)))
    for k, (name, r) in enumerate(results.items()):
        style = {"color": colours(k % 10), "marker": "o", "markersize": 3, "label": name}
        axes[0].plot(x, [r.ape[row] for row in rows], **style)
        axes[1].plot(x, [r.ave[row] for row in rows], **style)
        codes = [(i, v) for i, v in enumerate((r.cee, r.see)) if isinstance(v, int | float)]
        if codes:
            axes[2].plot([i for i, _ in codes], [v for _, v in codes], **style)
    for ax, title in ((axes[0], f"APE ({ape_unit})"), (axes[1], f"AVE ({ave_unit})")):
        ax.set_xticks(x, rows, rotation=60, ha="right", fontsize=8)
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[2].set_xticks([0, 1], ["CEE", "SEE"])
    axes[2].set_xlim(-0.5, 1.5)
    axes[2].set_title("CEE / SEE")
    axes[2].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Lower is better (protocol {protocol})", fontsize=10)
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:  # owned temp; inside `no_replace` an existing file is kept
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write text to path atomically (kinetext.atomic: an owned temp in the same folder, then the rename; inside
    `no_replace` an existing file is refused at the rename)."""
    return _atomic_write_text(path, text)


def render_markdown(tables: Sequence[Table], header: Sequence[str] = ()) -> str:
    """All tables as one Markdown document, after the header lines."""
    parts = ["# kinetext evaluation", "", *header, ""] if header else ["# kinetext evaluation", ""]
    for t in tables:
        parts.append(t.to_markdown())
    return "\n".join(parts)


def write_report(out_dir: str | os.PathLike, tables: Sequence[Table], header: Sequence[str] = ()) -> dict[str, Path]:
    """report.md with every table, plus one CSV per table (`<name>.csv`); returns the paths written."""
    out = Path(out_dir)
    written = {"report.md": atomic_write_text(out / "report.md", render_markdown(tables, header))}
    for t in tables:
        written[f"{t.name}.csv"] = atomic_write_text(out / f"{t.name}.csv", t.to_csv())
    return written
