"""Markdown tables for the report's pages: one way of writing them, so every table reads alike, and one way
of naming the machines a cell's seeds ran on."""

from __future__ import annotations

from collections.abc import Sequence


def table_row(cells: Sequence[str]) -> str:
    """One row of a table, its cells as given."""
    return "| " + " | ".join(cells) + " |"


def table_head(head: Sequence[str]) -> list[str]:
    """A table's first two lines: the column names and the rule under them."""
    return [table_row(head), "|" + " --- |" * len(head)]


def machines_text(counts: dict[str, int]) -> str:
    """``intel-xeon-amx``, or ``mixed: intel-xeon-amx x2, amd-epyc-avx2 x1``: a cell never pools machines unsaid."""
    if len(counts) == 1:
        return next(iter(counts))
    return "mixed: " + ", ".join(f"{name} x{n}" for name, n in counts.items())


def sides_machines(a: dict[str, int], b: dict[str, int], a_name: str, b_name: str) -> str:
    """Where two compared cells' seeds ran: one text where they share machines (one machine each, whatever
    their seed counts, which the seeds column gives), else each side's, named."""
    if a == b or (len(a) == 1 and a.keys() == b.keys()):
        return machines_text(a)
    return f"{a_name} {machines_text(a)}; {b_name} {machines_text(b)}"
