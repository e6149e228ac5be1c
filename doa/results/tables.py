"""Plain Markdown tables from DataFrames (no extra dependency)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from doa.core.atomic import write_text


def _fmt(v, floatfmt: str) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return format(v, floatfmt)
    return str(v)


def markdown_table(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """GitHub-flavoured Markdown table of ``df`` (floats formatted with ``floatfmt``, NaN as a dash)."""
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt(v, floatfmt) for v in row) + " |")
    return "\n".join(lines) + "\n"


def write_markdown(df: pd.DataFrame, path: str | Path, floatfmt: str = ".4g") -> Path:
    """Write :func:`markdown_table` of ``df`` to ``path`` through the atomic writer; returns the path."""
    return write_text(path, markdown_table(df, floatfmt))
