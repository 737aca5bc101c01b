"""What every command's report is made of: numbers with their 95 % intervals, tables (plain text
for the terminal, GitHub markdown for the ``.md`` reports), and the CSV and JSON files, each
written atomically (``scenarios.runfolder.replacing``).

Tables are laid out by ``tabulate``: the terminal's in its ``simple`` format (the first column
left-aligned, the others right-aligned), the reports' in :data:`MARKDOWN`, a pipe table whose
cells are not padded to their column's width, so that a report's lines are the same however
wide another row is (tests and documents quote rows as they are).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tabulate import DataRow, TableFormat, tabulate

from agents.adapt import ci95
from uavswarm.config import plain

from .runfolder import replacing, write_text


# ------------------------------------------------------------------------------ numbers
def mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """The mean and 95 % CI half-width (``agents.adapt.ci95``, Student's t) of the finite
    ``values``; NaN for none."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return (float(v.mean()) if v.size else math.nan), ci95(v)


def plus_minus(value: float, ci: float | None, scale: float = 1.0, digits: int = 2) -> str:
    """``"value ± ci"``, both multiplied by ``scale`` (100 for a percentage) and written with
    ``digits`` decimals; without the ``± ci`` part when the half-width is missing or not finite
    (a mean over one task has none)."""
    text = f"{value * scale:.{digits}f}"
    if ci is None or not math.isfinite(ci):
        return text
    return f"{text} ± {ci * scale:.{digits}f}"


def fmt_row(summary: Mapping[str, float]) -> dict[str, str]:
    """A Table II row's cells: data collected, success (%) and reward, each ``mean ± 95 % CI``
    (the ``*_ci`` keys of ``EvalResult.summary()``)."""
    def pm(key, scale=1.0, digits=2):
        return plus_minus(summary[key], summary.get(key + "_ci"), scale, digits)

    return {"data collected": pm("data_collected"),
            "success (%)": pm("success_rate", 100.0, 1),
            "reward": pm("reward", digits=1)}


# ------------------------------------------------------------------------------ tables
MARKDOWN = TableFormat(
    lineabove=None, linebelowheader=lambda widths, aligns: "|" + "---|" * len(widths),
    linebetweenrows=None, linebelow=None, headerrow=DataRow("|", "|", "|"),
    datarow=DataRow("|", "|", "|"), padding=1, with_header_hide=None)
"""GitHub-flavoured markdown: ``| a | b |``, ``|---|---|``, cells as they are (no alignment)."""


def _cells(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[list[str]]:
    """Every row's cells as text (``str``: tabulate parses no number), missing ones empty."""
    return [[str(r.get(c, "")) for c in columns] for r in rows]


def text_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A plain fixed-width table for the terminal (first column left-aligned, the others
    right-aligned)."""
    return tabulate(_cells(rows, columns), list(columns), tablefmt="simple",
                    disable_numparse=True,
                    colalign=["left"] + ["right"] * (len(columns) - 1))


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A GitHub-flavoured markdown table of ``rows`` (missing cells empty; :data:`MARKDOWN`)."""
    return tabulate(_cells(rows, columns), list(columns), tablefmt=MARKDOWN,
                    disable_numparse=True, stralign=None, numalign=None)


# ------------------------------------------------------------------------------ files
def write_json(path: Path, doc: Any) -> Path:
    """``doc`` as indented JSON, NaN and ±inf written as null (``uavswarm.config.plain``),
    replacing ``path`` atomically (``runfolder.replacing``: a killed writer leaves the old
    file or the new one, never a torn one)."""
    write_text(path, json.dumps(plain(doc, json=True), indent=2) + "\n")
    return path


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> Path:
    """``rows`` as CSV with the header ``columns`` (other keys left out), each value cleaned by
    ``uavswarm.config.plain`` (a NaN is an empty cell); atomically, as :func:`write_json`."""
    with replacing(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(plain(dict(r), json=True))
    return path
