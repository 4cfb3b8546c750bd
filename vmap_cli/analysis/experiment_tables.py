"""An experiment's section of the report: its cells tables, P(VMA3C > A3C), its verdicts.

Apart from :mod:`vmap_cli.analysis.report` (which computes the numbers) since these tables are the report's
widest markdown: one row a cell, every statistic a column, and the note that says what each column means.
"""

from __future__ import annotations

from typing import Any

from vmap_cli.analysis.markdown import machines_text, table_head, table_row
from vmap_cli.analysis.scaling import REACH as SCALING_REACH
from vmap_cli.analysis.stats import FINAL_LAST, first_reach_text, interval_text
from vmap_cli.analysis.verdicts import precision_of, verdicts_markdown


def _num(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


STATISTICS_NOTE = (
    f"Statistics: each seed is one sample. *final* is a run's mean over its last {FINAL_LAST} checkpoints' "
    "evaluations, *last* its last checkpoint's; the table gives their mean over seeds with, in "
    "brackets, the **seed range** (lowest and highest seed) below 5 seeds, which is not a "
    "confidence interval (with 3 seeds the 95 % percentile bootstrap interval is exactly that "
    "range), and from 5 seeds a 95 % percentile bootstrap interval over seeds "
    "(scipy.stats.bootstrap, 10,000 resamples). One seed is a point, shown as such. IQM "
    "(interquartile mean) appears from 5 seeds. "
    "*reach 90 %* counts the seeds whose evaluation mean reached 90 % of the scripted ceiling, with the "
    "median over every seed of the step at which each first did, a seed that never did counting as never "
    "(*not reached*: the median seed never did). *stuck* counts the seeds in which a pick-up robot's final mean is "
    "20 or less an episode (one pick, then never a drop), which the robots' means over seeds can hide. "
    "*machine* names the kind of machine that trained the seeds (vendor, family, widest vector "
    "unit; a sync run is bit-identical only on one kind), *mixed* with the count of each where a "
    "cell pools machines. P(VMA3C > A3C) is the probability that a seed of one beats a "
    "seed of the other on final performance (rliable's probability of improvement); its line "
    "names the machines where the two cells' differ or one is mixed."
)


def cells_table(cells: list[dict[str, Any]], agents: list[str]) -> list[str]:
    """One row a cell (``MethodCell.summary``): the seeds' statistics, each robot's mean, the ceiling and the floor,
    the machines, and what the paper says of it."""
    head = ["method", "ER", "seeds", "final [range or CI]", "last [range or CI]", "IQM", *agents, "stuck"]
    head += ["% of ceiling", "scripted", "random", "reach 90 %", "machine", "paper"]
    lines = table_head(head)
    for c in cells:
        iqm = c["final"]["iqm"] if c["final"] else None
        share = f"{100 * c['fraction_of_ceiling']:.0f} %" if c["fraction_of_ceiling"] is not None else "-"
        row = [c["method"], f"{c['error_rate']:g}", str(len(c["seeds"])), interval_text(c["final"])]
        row += [interval_text(c["last"]), _num(iqm), *(_num(c["robots"].get(a)) for a in agents)]
        row += [f"{c['stuck']['seeds']}/{c['stuck']['of']}"]
        reach = first_reach_text(list(c["steps_to"].get(f"{SCALING_REACH:g}", {}).values()))
        row += [share, _num(c["ceiling"]), _num(c["random"]), reach]
        row += [machines_text(c["machines"]), c["paper"]]
        lines.append(table_row(row))
    return [*lines, ""]


def experiment_markdown(exp: dict[str, Any], level: str = "##") -> list[str]:
    """An experiment's heading, the paper's methods' table, the variants' and ablations' table, P(VMA3C > A3C)
    and the verdicts on the paper's claims."""
    protocol = f"{exp['checkpoints']} checkpoints x {exp['eval_steps']:,} evaluation steps"
    lines = [f"{level} {exp['preset']}, {exp['total_steps']:,} steps ({protocol})", ""]
    agents = list(exp["cells"][0]["robots"]) if exp["cells"] else []
    # The paper's two methods with every setting at its default, in any precision (judged apart);
    # any other method is a variant or an ablation.
    paper = [c for c in exp["cells"] if precision_of(c["method"]) is not None]
    variants = [c for c in exp["cells"] if precision_of(c["method"]) is None]
    if paper:
        lines += cells_table(paper, agents)
    if variants:
        lines += ["Variants and ablations (every setting not named is the default):", ""]
        lines += cells_table(variants, agents)
    for imp in exp["improvement"]:
        ci = f" [{imp['low']:.2f}, {imp['high']:.2f}]" if imp["low"] is not None else " (too few seeds for an interval)"
        where = ""
        if "machines" in imp:
            where = f" (machines: {machines_text(imp['machines']['a'])} against {machines_text(imp['machines']['b'])})"
        lines.append(f"- ER {imp['error_rate']:g}: P({imp['a']} > {imp['b']}) = {imp['mean']:.2f}{ci}{where}")
    if exp["improvement"]:
        lines.append("")
    return lines + verdicts_markdown(exp)
