"""The scaling study's numbers: how a method's result changes with the number of robots.

A method (as :func:`vmap_cli.analysis.report.method_of` names it: the observation radius and
``map_all`` are part of the name) run at one ER and one protocol (budget, checkpoints, evaluation
steps) on three presets or more is a series: per preset, its final performance over the preset's
scripted ceiling (mean over seeds, the seed range below 5 seeds, a 95 % bootstrap interval from 5)
and the steps its trained seeds took to reach 90 % of the ceiling. The ceiling grows with the
factory, so the fraction is what compares.
"""

from __future__ import annotations

import statistics
from typing import Any

from vmap_cli.analysis.markdown import table_head, table_row
from vmap_cli.analysis.stats import interval_text, seed_interval

REACH = "0.9"
"""The fraction of the ceiling whose first reaching the study reports."""
MIN_PRESETS = 3
"""Presets a series needs: the paper's own two are set side by side in their experiments' tables already."""


def scaling_rows(experiments: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per method, ER, protocol and preset, for each such series run on :data:`MIN_PRESETS` presets or more."""
    series: dict[tuple[str, float, int, int, int], list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    for exp in experiments:
        protocol = (exp["total_steps"], exp["checkpoints"], exp["eval_steps"])
        for cell in exp["cells"]:
            if cell["finals"] and cell["ceiling"]:
                series.setdefault((cell["method"], cell["error_rate"], *protocol), []).append((exp, cell))
    rows = []
    for (method, er, budget, _, _), found in sorted(series.items()):
        if len({exp["preset"] for exp, _ in found}) < MIN_PRESETS:
            continue
        for exp, cell in sorted(found, key=lambda ec: (ec[1]["n_robots"], ec[0]["preset"])):
            fractions = [f / cell["ceiling"] for f in cell["finals"]]
            measured = cell["steps_to"].get(REACH, {})  # the trained seeds' (a replay's curve starts late)
            reached = [s for s in measured.values() if s is not None]
            rows.append(
                {
                    "method": method,
                    "error_rate": er,
                    "total_steps": budget,
                    "preset": exp["preset"],
                    "robots": cell["n_robots"],
                    "fraction": seed_interval(fractions).to_json(),
                    "seeds": len(fractions),
                    "measured": len(measured),
                    "reached": len(reached),
                    "median_steps_to_reach": statistics.median(reached) if reached else None,
                    "machines": cell["machines"],
                }
            )
    return rows


SCALING_NOTE = (
    "Each method run at one ER and budget on three presets or more: its final performance over the preset's "
    "scripted ceiling, mean over seeds [seed range below 5 seeds, 95 % bootstrap interval from 5], and the trained "
    f"seeds that reached {float(REACH):.0%} of the ceiling with the median step at which they did (a replay's "
    "curve starts late: -)."
)


def scaling_markdown(rows: list[dict[str, Any]], machines_text, figures: list[str]) -> list[str]:
    """A table per ER and budget, then its figure (``figures``: the report's paths, by :func:`figure_stem`)."""
    if not rows:
        return []
    lines = ["## Scaling: the number of robots", "", SCALING_NOTE, ""]
    head = ["method", "preset", "robots", "final / ceiling (%)", "seeds", f"reach {float(REACH):.0%}", "machines"]
    for er, budget in dict.fromkeys((r["error_rate"], r["total_steps"]) for r in rows):
        lines += [f"### ER {er:g}, {budget / 1e6:g} M steps", ""]
        lines += table_head(head)
        for r in (r for r in rows if (r["error_rate"], r["total_steps"]) == (er, budget)):
            fraction = {k: (100 * v if isinstance(v, float) else v) for k, v in r["fraction"].items()}
            median = r["median_steps_to_reach"]
            reach = f"{r['reached']} of {r['measured']}" + (f", median {median / 1e6:.2f} M" if median else "")
            reach = reach if r["measured"] else "-"
            row = [r["method"], r["preset"], str(r["robots"]), interval_text(fraction, 0), str(r["seeds"])]
            lines.append(table_row([*row, reach, machines_text(r["machines"])]))
        lines.append("")
        lines += [
            f"![{figure_stem(er, budget)}]({p})\n" for p in figures if p.endswith(f"{figure_stem(er, budget)}.png")
        ]
    return lines


def figure_stem(error_rate: float, budget: int) -> str:
    """The file name (no suffix) of one ER and budget's scaling figure: ``scaling-er0.05-1m``."""
    return f"scaling-er{error_rate:g}-{budget / 1e6:g}m"
