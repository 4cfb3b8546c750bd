"""The report's first table: does the map help, by how much, at each preset, ER, budget and precision?

One row where both of the paper's methods (A3C and VMA3C, every setting at its default but
the precision) have seeds at one ER of one experiment: each method's final performance, the
difference VMA3C - A3C with its brackets (:func:`vmap_cli.analysis.stats.difference`), the
seeds, the machines, and what the brackets say: the map helps (the whole bracket above 0),
hurts (below 0), or no difference is shown.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vmap_cli.analysis.markdown import sides_machines, table_head, table_row
from vmap_cli.analysis.stats import RANGE, difference, difference_text, interval_text, iqm, stratified_iqm_difference
from vmap_cli.analysis.verdicts import precision_of

HELPS, HURTS, UNCLEAR = "map helps", "map hurts", "no difference shown"
FEW = "too few seeds to say"
MIN_SEEDS = 2
"""Seeds a side before a row says anything: one seed's bracket is the other side's seed range alone."""


def finals_of(cell: dict[str, Any]) -> list[float]:
    """A cell's seeds' final performances, those that have one."""
    return [v for v in cell.get("finals", []) if v is not None]


def _paper_pairs(exp: dict[str, Any]) -> dict[tuple[str | None, float], tuple[dict[str, Any], dict[str, Any]]]:
    """(precision, ER) -> (A3C cell, VMA3C cell) where both of the paper's methods have final performances."""
    paper = {(c["algo"], precision_of(c["method"]), c["error_rate"]): c for c in exp["cells"]}
    paper = {k: c for k, c in paper.items() if k[1] is not None}
    pairs = {}
    for (algo, precision, er), vma3c in paper.items():
        a3c = paper.get(("a3c", precision, er))
        if algo == "vma3c" and a3c is not None and finals_of(vma3c) and finals_of(a3c):
            pairs[(precision, er)] = (a3c, vma3c)
    return dict(sorted(pairs.items(), key=lambda kv: (str(kv[0][0]), kv[0][1])))


def summary_rows(experiments: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of the summary table, in experiment order, then precision, then ER."""
    rows = []
    for exp in experiments:
        for (precision, er), (a3c, vma3c) in _paper_pairs(exp).items():
            gap = difference(finals_of(vma3c), finals_of(a3c))
            if min(len(finals_of(vma3c)), len(finals_of(a3c))) < MIN_SEEDS:
                says = FEW
            elif gap.low is None:
                says = UNCLEAR
            else:
                says = HELPS if gap.low > 0 else HURTS if gap.high < 0 else UNCLEAR
            rows.append(
                {
                    "preset": exp["preset"],
                    "total_steps": exp["total_steps"],
                    "error_rate": er,
                    "precision": precision or "default (bf16 where native)",
                    "a3c": a3c["final"],
                    "vma3c": vma3c["final"],
                    "difference": gap.to_json(),
                    "seeds": {"a3c": len(finals_of(a3c)), "vma3c": len(finals_of(vma3c))},
                    "machines": {"a3c": a3c["machines"], "vma3c": vma3c["machines"]},
                    "says": says,
                }
            )
    return rows


def aggregate_rows(experiments: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per experiment and precision run at two ERs or more: VMA3C over A3C across those ERs, as rliable aggregates.

    Each seed's final performance over its cell's scripted ceiling; the IQM over every seed of
    every ER, VMA3C's minus A3C's, with a 95 % stratified bootstrap interval (each ER one
    stratum: :func:`vmap_cli.analysis.stats.stratified_iqm_difference`).
    """
    rows = []
    for exp in experiments:
        by_precision: dict[str | None, list[tuple[float, dict[str, Any], dict[str, Any]]]] = {}
        for (precision, er), (a3c, vma3c) in _paper_pairs(exp).items():
            if a3c["ceiling"] and vma3c["ceiling"]:
                by_precision.setdefault(precision, []).append((er, a3c, vma3c))
        for precision, cells in by_precision.items():
            if len(cells) < 2:
                continue
            a3c = [[v / c["ceiling"] for v in finals_of(c)] for _, c, _ in cells]
            vma3c = [[v / c["ceiling"] for v in finals_of(c)] for _, _, c in cells]
            gap = stratified_iqm_difference(vma3c, a3c)
            says = HELPS if gap.low > 0 else HURTS if gap.high < 0 else UNCLEAR
            rows.append(
                {
                    "preset": exp["preset"],
                    "total_steps": exp["total_steps"],
                    "precision": precision or "default (bf16 where native)",
                    "error_rates": [er for er, _, _ in cells],
                    "a3c_iqm": float(iqm(np.concatenate(a3c))),
                    "vma3c_iqm": float(iqm(np.concatenate(vma3c))),
                    "difference": gap.to_json(),
                    "seeds": {"a3c": sum(map(len, a3c)), "vma3c": sum(map(len, vma3c))},
                    "says": says,
                }
            )
    return rows


def aggregate_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The across-ER aggregate as markdown lines (nothing where no experiment ran two ERs)."""
    if not rows:
        return []
    head = ["preset", "budget", "precision", "ERs", "A3C IQM", "VMA3C IQM", "VMA3C - A3C (points)", "runs", "says"]
    lines = ["### Across error rates", "", AGGREGATE_NOTE, ""]
    lines += table_head(head)
    for r in rows:
        gap = r["difference"]
        row = [r["preset"], f"{r['total_steps'] / 1e6:g} M", r["precision"]]
        row += [", ".join(f"{er:g}" for er in r["error_rates"]), f"{100 * r['a3c_iqm']:.0f} %"]
        points = f"{100 * gap['mean']:+.0f} [{100 * gap['low']:+.0f}, {100 * gap['high']:+.0f}]"
        row += [f"{100 * r['vma3c_iqm']:.0f} %", points]
        row += [f"{r['seeds']['a3c']} / {r['seeds']['vma3c']}", r["says"]]
        lines.append(table_row(row))
    return [*lines, ""]


def summary_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The summary table as markdown lines."""
    if not rows:
        return []
    head = ["preset", "budget", "ER", "precision", "A3C", "VMA3C", "VMA3C - A3C", "seeds", "machines", "says"]
    lines = ["## Summary: does the map help?", "", SUMMARY_NOTE, ""]
    lines += table_head(head)
    for r in rows:
        gap_text = difference_text(r["difference"])
        machines = sides_machines(r["machines"]["a3c"], r["machines"]["vma3c"], "A3C", "VMA3C")
        row = [r["preset"], f"{r['total_steps'] / 1e6:g} M", f"{r['error_rate']:g}", r["precision"]]
        row += [
            interval_text(r["a3c"]),
            interval_text(r["vma3c"]),
            gap_text,
            f"{r['seeds']['a3c']} / {r['seeds']['vma3c']}",
        ]
        row += [machines, r["says"]]
        lines.append(table_row(row))
    return [*lines, ""]


AGGREGATE_NOTE = (
    "Each run's final performance as a share of its cell's scripted ceiling; the interquartile "
    "mean (IQM) over every run of the ERs listed, per method, and VMA3C's minus A3C's (in points "
    "of the ceiling) with a "
    "95 % stratified bootstrap interval (rliable's: each ER's seeds resampled within it, "
    "10,000 resamples), optimistic with 3 seeds an ER. Machines as in the table above."
)
SUMMARY_NOTE = (
    "Final performance of the paper's two methods, mean over seeds [seed range below 5 seeds, "
    "95 % bootstrap interval from 5]. *VMA3C - A3C*: the difference of the means, in brackets "
    "the lowest and highest difference over every pairing of a VMA3C seed with an A3C seed "
    f"({RANGE}s, below 5 seeds a side) or a 95 % bootstrap interval (from 5 a side). *says*: the "
    "map helps where the whole bracket is above 0, hurts where it is below, else no difference is "
    f"shown; below {MIN_SEEDS} seeds on either side it says nothing. *machines*: where the two "
    "methods' seeds ran (a sync run is bit-identical on one kind)."
)
