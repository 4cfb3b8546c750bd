"""Markdown tables for the report's pages: one way of writing them, so every table reads alike."""

from __future__ import annotations

from collections.abc import Sequence


def table_row(cells: Sequence[str]) -> str:
    """One row of a table, its cells as given."""
    return "| " + " | ".join(cells) + " |"


def table_head(head: Sequence[str]) -> list[str]:
    """A table's first two lines: the column names and the rule under them."""
    return [table_row(head), "|" + " --- |" * len(head)]
