"""Markdown tables for the reports (``evaluate``, the studies): one header and one row writer."""

from __future__ import annotations

from collections.abc import Iterable


def table_row(cells: Iterable[object]) -> str:
    """``| a | b | c |``; each cell as ``str`` gives it (format numbers before)."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table_header(columns: Iterable[str]) -> list[str]:
    """The header line and its rule: ``| a | b |`` and ``|---|---|``."""
    columns = list(columns)
    return [table_row(columns), "|" + "---|" * len(columns)]
