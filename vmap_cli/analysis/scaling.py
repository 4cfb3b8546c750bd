"""The scaling study's numbers: how a method's result changes with the number of robots.

A method (as :func:`vmap_cli.analysis.report.method_of` names it: the observation radius and
``map_all`` are part of the name) run at one ER and one evaluation protocol (checkpoints,
evaluation steps) on three presets or more is a series: per preset and budget, its final
performance over the preset's scripted ceiling (mean over seeds, the seed range below 5 seeds,
a 95 % bootstrap interval from 5) and the median over its trained seeds of the steps to reach
90 % of the ceiling. The ceiling grows with the factory, so the fraction is what compares. A
bigger factory may need a bigger budget to flatten out, so the budget is not part of a series:
each preset's row says its own, and the figure draws each preset at the largest budget its
methods share.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agents.config import LearnerConfig
from vmap_cli.analysis.markdown import machines_text, table_head, table_row
from vmap_cli.analysis.stats import first_reach_text, interval_text, median_first_reach, seed_interval
from vmap_cli.store.config import RunConfig

REACH = 0.9
"""The fraction of the ceiling whose first reaching the study reports (one of the report's ``THRESHOLDS``)."""
FLAT = 0.05
"""A series' point has flattened out where its seeds rose by less than this share of the ceiling, on average, over
their last quarter of training (:func:`vmap_cli.analysis.stats.late_rise`); above it, a bigger budget may change it."""
MIN_PRESETS = 3
"""Presets a series needs: the paper's own two are set side by side in their experiments' tables already."""
PAPER_PROTOCOL = (LearnerConfig().checkpoints, RunConfig().eval_steps)
"""The paper's checkpoints and evaluation steps a checkpoint (the defaults): a figure under it has no protocol
in its file name."""
RADIUS = "observation_radius="
"""The setting that names a method's view: a panel of the figure each."""

SeriesKey = tuple[str, float, int, int]
"""method, ER, checkpoints, evaluation steps."""


def view_of(method: str) -> str:
    """``whole view``, or ``R = 1`` for a method with ``observation_radius=1``."""
    radius = next((s[len(RADIUS) :] for s in method.split() if s.startswith(RADIUS)), None)
    return "whole view" if radius is None else f"R = {radius}"


def scaling_rows(experiments: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A row per method, ER, protocol, preset and budget, of each series run on :data:`MIN_PRESETS` presets or more."""
    series: dict[SeriesKey, list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    for exp in experiments:
        for cell in exp["cells"]:
            if cell["finals"] and cell["ceiling"]:
                key = (cell["method"], cell["error_rate"], exp["checkpoints"], exp["eval_steps"])
                series.setdefault(key, []).append((exp, cell))
    rows = []
    for (method, er, checkpoints, eval_steps), found in sorted(series.items()):
        if len({exp["preset"] for exp, _ in found}) < MIN_PRESETS:
            continue
        for exp, cell in sorted(found, key=lambda ec: (ec[1]["n_robots"], ec[0]["preset"], ec[0]["total_steps"])):
            fractions = [f / cell["ceiling"] for f in cell["finals"]]
            firsts = list(cell["steps_to"].get(f"{REACH:g}", {}).values())  # trained seeds: a replay starts late
            rows.append(
                {
                    "method": method,
                    "view": view_of(method),
                    "error_rate": er,
                    "checkpoints": checkpoints,
                    "eval_steps": eval_steps,
                    "total_steps": exp["total_steps"],
                    "preset": exp["preset"],
                    "robots": cell["n_robots"],
                    "fraction": seed_interval(fractions).to_json(),
                    "random_fraction": cell["random"] / cell["ceiling"] if cell["random"] is not None else None,
                    "seeds": len(fractions),
                    "steps_to_reach": firsts,
                    "median_steps_to_reach": median_first_reach(firsts),
                    "late_rise": float(np.mean(cell["late_rises"])) / cell["ceiling"] if cell["late_rises"] else None,
                    "machines": cell["machines"],
                }
            )
    _mark_drawn(rows)
    return rows


def _mark_drawn(rows: list[dict[str, Any]]) -> None:
    """Each row's ``drawn``: per figure, view (a panel) and preset, the largest budget every method there was run at
    (where they share none, the largest), so that a panel never sets one method's 2 M steps beside another's 1 M."""
    for group in groups(rows).values():
        for view, preset in {(r["view"], r["preset"]) for r in group}:
            mine = [r for r in group if (r["view"], r["preset"]) == (view, preset)]
            budgets = [{r["total_steps"] for r in mine if r["method"] == m} for m in {r["method"] for r in mine}]
            shared = set.intersection(*budgets)
            chosen = max(shared) if shared else max(r["total_steps"] for r in mine)
            for r in mine:
                r["drawn"] = r["total_steps"] == chosen


def groups(rows: list[dict[str, Any]]) -> dict[tuple[float, int, int], list[dict[str, Any]]]:
    """The rows of each ER and protocol (checkpoints, evaluation steps): a table and a figure each."""
    found: dict[tuple[float, int, int], list[dict[str, Any]]] = {}
    for r in rows:
        found.setdefault((r["error_rate"], r["checkpoints"], r["eval_steps"]), []).append(r)
    return found


SCALING_NOTE = (
    "Each method run at one ER and protocol on three presets or more, each preset at the budget(s) it was run "
    "for: its final performance over the preset's scripted ceiling, mean over seeds [the seed range below 5 "
    "seeds, not a confidence interval; a 95 % bootstrap interval from 5], the random policy's over the same "
    "ceiling (*random*: the floor, which rises with the factory), and how many of its trained seeds "
    f"reached {REACH * 100:g} % of the ceiling, with the median over all of them of the step at which each first "
    "did (*not reached*: the median seed never did; a replay's curve starts late: -). *last quarter*: how much "
    "the seeds' final performance rose over their last quarter of training, on average, in % of the ceiling; "
    f"*rising* above {FLAT * 100:g} %: that budget has not flattened the method out (a flat last quarter is no "
    "proof that a bigger budget changes nothing: a curve can take off late). The figure draws each "
    "preset at the largest budget all its methods were run at, and names it under the robots."
)


def rise_text(rise: float | None) -> str:
    """``+12, rising``, ``+1``, ``0`` or ``-3`` (% of the ceiling), ``-`` where no seed's curve is long enough."""
    if rise is None:
        return "-"
    points = round(rise * 100)
    text = f"{points:+d}" if points else "0"
    return f"{text}, rising" if rise > FLAT else text


def scaling_markdown(rows: list[dict[str, Any]], figures: list[str]) -> list[str]:
    """A table per ER and protocol, then its figure (``figures``: the report's paths, by :func:`figure_stem`)."""
    if not rows:
        return []
    lines = ["## Scaling: the number of robots", "", SCALING_NOTE, ""]
    head = ["method", "preset", "robots", "budget", "final / ceiling (%) [range or CI]", "random (%)", "seeds"]
    head += [f"reach {REACH * 100:g} %", "last quarter (%)", "machines"]
    for (er, checkpoints, eval_steps), mine in groups(rows).items():
        lines += [f"### ER {er:g}, {checkpoints} checkpoints of {eval_steps:,} evaluation steps", ""]
        lines += table_head(head)
        for r in mine:
            fraction = {k: (100 * v if isinstance(v, float) else v) for k, v in r["fraction"].items()}
            row = [r["method"], r["preset"], str(r["robots"]), f"{r['total_steps'] / 1e6:g} M"]
            floor = "-" if r["random_fraction"] is None else f"{100 * r['random_fraction']:.0f}"
            row += [interval_text(fraction, 0), floor, str(r["seeds"])]
            row += [first_reach_text(r["steps_to_reach"]), rise_text(r["late_rise"]), machines_text(r["machines"])]
            lines.append(table_row(row))
        lines.append("")
        stem = figure_stem(er, checkpoints, eval_steps)
        lines += [f"![{stem}]({p})\n" for p in figures if Path(p).stem == stem and p.endswith(".png")]
    return lines


def figure_stem(error_rate: float, checkpoints: int, eval_steps: int) -> str:
    """The file name (no suffix) of one ER and protocol's figure: ``scaling-er0.05`` under the paper's protocol,
    ``scaling-er0.05-10x2000`` under 10 checkpoints of 2,000 evaluation steps."""
    protocol = "" if (checkpoints, eval_steps) == PAPER_PROTOCOL else f"-{checkpoints}x{eval_steps}"
    return f"scaling-er{error_rate:g}{protocol}"
