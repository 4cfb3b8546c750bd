"""Beyond the paper: the questions a reader asks next, each a contrast between two methods of one experiment.

Does the map help PPO as it helps A3C? Is the *visual* map needed, or only the information it
carries (``--comm-map vector``), under either learner? Is the map more than a substitute for
memory (``--memory lstm``), and do the two add up? Does it help on bigger factories and narrower
views, and does the condensed rule hold there? Is the map still needed when both learners climb the same
error-rate curriculum (``--er-schedule``)? Each question names two methods as
:func:`vmap_cli.analysis.report.method_of` names them; a cell of the first with more settings
(``precision=fp32``, ``observation=grid``, a memory) meets the cell of the second with the same
extra settings at its ER (a setting ``key=*`` of the first: any value of ``key``, which the row names
as the first side's alone): a row, with the difference of their final performances bracketed as
the summary's is (:func:`vmap_cli.analysis.stats.difference`), when each side reached 95 % of the
ceiling, its seeds stuck in repair farming, and what the bracket says.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vmap_cli.analysis.markdown import sides_machines, table_head, table_row
from vmap_cli.analysis.stats import (
    RANGE,
    difference,
    difference_text,
    first_reach_text,
    interval_text,
    median_first_reach,
)
from vmap_cli.analysis.summary import MIN_SEEDS, finals_of
from vmap_cli.analysis.verdicts import STUCK


@dataclass(frozen=True)
class Question:
    topic: str
    text: str
    a: str
    b: str
    """The two methods compared, ``a - b``, named as the report names them (precision left out)."""
    needs: str = ""
    """A setting the pair must share beyond the two methods' names (a prefix, e.g. ``observation=grid``; empty:
    any), so a setting ``a`` names itself never meets it."""


PPO, CHANNEL, MEMORY, SCALE = "the map with PPO", "a non-visual channel", "memory", "bigger factories, narrower views"
CURRICULUM = "the ER curriculum"
GRID = "observation=grid"
R1, R2, R4 = (f"{GRID} observation_radius={r}" for r in (1, 2, 4))
"""A 3 x 3 window, a 5 x 5 one, and a 9 x 9 one: the whole 5 x 5 factory (two- and four-agent) from anywhere in it,
seen robot by robot, which sets apart what a partial view changes at once, the narrower window and a policy computed
from each robot's own view."""
ANY = "*"
ANY_SCHEDULE = f"er_schedule={ANY}"
"""Any ER schedule: the curriculum questions set each schedule that ran against the same learner trained at its
final ER from the start, so the row names the schedule, not the question."""
QUESTIONS = (
    Question(PPO, "Does the map help PPO?", "VMAPPO", "PPO"),
    Question(PPO, "PPO against A3C, with the map", "VMAPPO", "VMA3C"),
    Question(PPO, "PPO against A3C, without the map", "PPO", "A3C"),
    Question(CHANNEL, "The statuses as numbers against the picture", "VMA3C comm_map=vector", "VMA3C"),
    Question(CHANNEL, "The statuses as numbers against no map", "VMA3C comm_map=vector", "A3C"),
    Question(CHANNEL, "A blank band against the map", "A3C comm_map=blank", "VMA3C"),
    Question(CHANNEL, "Statuses on the robots against the map", "A3C status_on_robots=True", "VMA3C"),
    Question(CHANNEL, "Under PPO, the statuses as numbers against the picture", "VMAPPO comm_map=vector", "VMAPPO"),
    Question(CHANNEL, "Under PPO, the statuses as numbers against no map", "VMAPPO comm_map=vector", "PPO"),
    Question(CHANNEL, "Under PPO, a blank band against the map", "PPO comm_map=blank", "VMAPPO"),
    Question(CHANNEL, "Under PPO, statuses on the robots against the map", "PPO status_on_robots=True", "VMAPPO"),
    Question(MEMORY, "Memory against the map", "A3C memory=lstm", "VMA3C"),
    Question(MEMORY, "Memory against nothing", "A3C memory=lstm", "A3C"),
    Question(MEMORY, "Memory on top of the map", "VMA3C memory=lstm", "VMA3C"),
    Question(MEMORY, "Under PPO, memory against the map", "PPO memory=lstm", "VMAPPO"),
    Question(MEMORY, "Under PPO, memory against nothing", "PPO memory=lstm", "PPO"),
    Question(MEMORY, "Under PPO, memory on top of the map", "VMAPPO memory=lstm", "VMAPPO"),
    Question(SCALE, "Does the map help on the grid, whole and partial views?", "VMA3C", "A3C", GRID),
    Question(SCALE, "Every robot mapped against the condensed rule", "VMA3C map_all=True", "VMA3C"),
    Question(SCALE, "Each robot's own 9 x 9 window against one picture, with the map", f"VMA3C {R4}", f"VMA3C {GRID}"),
    Question(SCALE, "Each robot's own 9 x 9 window against one picture, without it", f"A3C {R4}", f"A3C {GRID}"),
    Question(SCALE, "A 3 x 3 window against a 9 x 9 one, with the map", f"VMA3C {R1}", f"VMA3C {R4}"),
    Question(SCALE, "A 3 x 3 window against a 9 x 9 one, without it", f"A3C {R1}", f"A3C {R4}"),
    Question(SCALE, "A 5 x 5 window against a 9 x 9 one, with the map", f"VMA3C {R2}", f"VMA3C {R4}"),
    Question(SCALE, "A 5 x 5 window against a 9 x 9 one, without it", f"A3C {R2}", f"A3C {R4}"),
    Question(CURRICULUM, "Is the map needed under the same ER schedule?", "VMA3C", "A3C", "er_schedule="),
    Question(CURRICULUM, "The ER curriculum against none, with the map", f"VMA3C {ANY_SCHEDULE}", "VMA3C"),
    Question(CURRICULUM, "The ER curriculum against none, without it", f"A3C {ANY_SCHEDULE}", "A3C"),
    Question(CURRICULUM, "Under PPO, the ER curriculum against none, with the map", f"VMAPPO {ANY_SCHEDULE}", "VMAPPO"),
    Question(CURRICULUM, "Under PPO, the ER curriculum against none, without it", f"PPO {ANY_SCHEDULE}", "PPO"),
)
REACH = 0.95
"""The fraction of the scripted ceiling whose first reaching each row gives a side, in steps and in wall time (one
of the report's ``THRESHOLDS``): does a learner get there sooner, not only higher?"""


def figure_stem(text: str) -> str:
    """The file name (no suffix) of a question's figure: ``question-does-the-map-help-ppo``."""
    return "question-" + re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def parse_method(method: str) -> tuple[str, frozenset[str]]:
    """``"VMAPPO precision=fp32 comm_map=vector"`` -> ``("VMAPPO", {"precision=fp32", "comm_map=vector"})``."""
    algo, *settings = method.split()
    return algo, frozenset(settings)


def named_by(wanted: frozenset[str], settings: frozenset[str]) -> frozenset[str] | None:
    """The settings of a cell that a question's side ``wanted`` names (``key=*``: the cell's value of ``key``), or
    ``None`` where the cell lacks one of them."""
    named = set()
    for want in wanted:
        if want.endswith(f"={ANY}"):
            hits = {s for s in settings if s.startswith(want.removesuffix(ANY))}
        else:
            hits = {want} & settings
        if not hits:
            return None
        named.update(hits)
    return frozenset(named)


def _says(gap: Any, seeds: int) -> str:
    """``a higher`` or ``b higher`` by the sides of the table's heading: method names alone are ambiguous where one
    side is the other with a setting more (``VMA3C map_all=True`` against ``VMA3C``)."""
    if seeds < MIN_SEEDS:
        return "too few seeds to say"
    if gap.low is None or gap.low <= 0 <= gap.high:
        return "no difference shown"
    return "a higher" if gap.low > 0 else "b higher"


DEFAULTS = "defaults (bf16 where native)"
"""The settings of a pair that changes nothing else: the precision is ``auto``, bf16 on a CPU that has it."""


def reach_of(cell: dict[str, Any]) -> dict[str, Any]:
    """When a cell's trained seeds first reached :data:`REACH` of the ceiling: how many did, and the median over
    all of them in steps and in hours (each run's wall time pro rata; ``None``: the median seed never did, or a
    seed that did has no wall time)."""
    firsts = cell.get("steps_to", {}).get(f"{REACH:g}", {})
    per_step = cell.get("seconds_per_step", {})
    timed = all(per_step.get(seed) for seed, step in firsts.items() if step is not None)
    hours = [None if step is None else step * per_step[seed] / 3600 for seed, step in firsts.items()] if timed else []
    return {
        "firsts": list(firsts.values()),
        "median_steps": median_first_reach(list(firsts.values())),
        "median_hours": median_first_reach(hours),
    }


def reach_text(reach: dict[str, Any]) -> str:
    """``2/3, median 0.42 M, 0.31 h``; ``1/3, median not reached``; ``-`` where no seed has a curve from step 0."""
    hours = f", {reach['median_hours']:.2f} h" if reach["median_hours"] is not None else ""
    return first_reach_text(reach["firsts"]) + hours


def stuck_text(stuck: dict[str, int] | None) -> str:
    """``2/3``: seeds of a side stuck in repair farming, of those whose robots' means were kept (``-``: none)."""
    return "-" if not stuck or not stuck["of"] else f"{stuck['seeds']}/{stuck['of']}"


def question_rows(experiments: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every question's rows, in question order, then experiment, precision and ER."""
    rows = []
    for question in QUESTIONS:
        (a_algo, a_settings), (b_algo, b_settings) = parse_method(question.a), parse_method(question.b)
        for exp in experiments:
            cells = {(*parse_method(c["method"]), c["error_rate"]): c for c in exp["cells"] if finals_of(c)}
            found = []
            for (algo, settings, er), a in cells.items():
                named = named_by(a_settings, settings) if algo == a_algo else None
                if named is None:
                    continue
                shared = settings - named
                b = cells.get((b_algo, b_settings | shared, er))
                needed = not question.needs or any(s.startswith(question.needs) for s in shared)
                if b is not None and needed:
                    a_only = " ".join(sorted(named - a_settings))
                    text = (" ".join(sorted(shared)) or DEFAULTS) + (f"; a: {a_only}" if a_only else "")
                    found.append((text, er, a, b))
            for shared, er, a, b in sorted(found, key=lambda f: f[:2]):
                gap = difference(finals_of(a), finals_of(b))
                seeds = {"a": len(finals_of(a)), "b": len(finals_of(b))}
                rows.append(
                    {
                        "topic": question.topic,
                        "question": question.text,
                        "a": question.a,
                        "b": question.b,
                        "preset": exp["preset"],
                        "total_steps": exp["total_steps"],
                        "error_rate": er,
                        "settings": shared,
                        "a_final": a["final"],
                        "b_final": b["final"],
                        "difference": gap.to_json(),
                        "seeds": seeds,
                        "reach": {"a": reach_of(a), "b": reach_of(b)},
                        "stuck": {"a": a.get("stuck"), "b": b.get("stuck")},
                        "machines": {"a": a["machines"], "b": b["machines"]},
                        "says": _says(gap, min(seeds.values())),
                    }
                )
    return rows


QUESTIONS_NOTE = (
    "Each row: two methods at one ER of one experiment, with the same other settings (*settings of both*; "
    f"after *a:*, the value a side named ``key={ANY}`` (any value) had), "
    "final performance as mean over seeds [seed range below 5 seeds, 95 % bootstrap interval from 5]; "
    "*a - b* the difference of the means, in brackets "
    f"the lowest and highest difference over every pairing of their seeds ({RANGE}s, below 5 seeds a side) or a "
    f"95 % bootstrap interval (from 5). *reach {REACH * 100:g} %*: a side's trained seeds that reached "
    f"{REACH * 100:g} % of the scripted ceiling, and the median over all of them of the step and of the wall "
    "time (each run's pro rata, on its machine, beside whatever ran with it: a rough figure; bench/train_speed.py "
    "gives the learners' speed ratios measured side by side) at which they did (*not reached*: the median seed "
    "never did). "
    f"*stuck*: seeds with a pick-up robot that ends at {STUCK:g} or less an episode (repair farming). "
    f"*says*: which side, a or b, is higher where the bracket excludes 0; below {MIN_SEEDS} seeds a side it says "
    "nothing."
)


def questions_markdown(rows: list[dict[str, Any]], figures: list[str]) -> list[str]:
    """One table per question that has rows, then its figure (``figures``: the report's figure paths, found by
    :func:`figure_stem`)."""
    if not rows:
        return []
    lines = ["## Beyond the paper: learners, channels and memory", "", QUESTIONS_NOTE, ""]
    head = ["preset", "budget", "ER", "settings of both", "a", "b", "a - b", "seeds"]
    head += [f"reach {REACH * 100:g} %: a; b", "stuck: a; b", "machines", "says"]
    for text in dict.fromkeys(r["question"] for r in rows):
        mine = [r for r in rows if r["question"] == text]
        sides = f"{mine[0]['a']} (a) against {mine[0]['b']} (b)"
        lines += [f"### {text} {sides}" if text.endswith("?") else f"### {text}: {sides}", ""]
        lines += table_head(head)
        for r in mine:
            gap_text = difference_text(r["difference"])
            machines = sides_machines(r["machines"]["a"], r["machines"]["b"], "a", "b")
            row = [r["preset"], f"{r['total_steps'] / 1e6:g} M", f"{r['error_rate']:g}", r["settings"]]
            row += [interval_text(r["a_final"]), interval_text(r["b_final"]), gap_text]
            row += [f"{r['seeds']['a']} / {r['seeds']['b']}"]
            row += [f"{reach_text(r['reach']['a'])}; {reach_text(r['reach']['b'])}"]
            row += [f"{stuck_text(r['stuck']['a'])}; {stuck_text(r['stuck']['b'])}", machines, r["says"]]
            lines.append(table_row(row))
        lines.append("")
        drawn = [p for p in figures if Path(p).stem == figure_stem(text) and p.endswith(".png")]
        lines += [f"![{figure_stem(text)}]({p})\n" for p in drawn]
    return lines
