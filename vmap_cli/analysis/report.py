"""``vmap report``: tables and figures across seeds, from committed results or from runs.

Runs are grouped into experiments (a preset and a training budget), methods (the algorithm
and every setting that differs from its defaults, e.g. ``VMA3C entropy_beta=0.03``) and error
rates; each cell's seeds give the statistics of :mod:`vmap_cli.analysis.stats`. Everything is computed
from :class:`~vmap_cli.store.results.RunResult` alone, so a report from an exported folder equals
the report from the registry it was exported from.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.curriculum import schedule_text
from vmap_cli.analysis.experiment_tables import STATISTICS_NOTE, experiment_markdown
from vmap_cli.analysis.questions import REACH as QUESTIONS_REACH
from vmap_cli.analysis.questions import question_rows, questions_markdown
from vmap_cli.analysis.scaling import REACH as SCALING_REACH
from vmap_cli.analysis.scaling import scaling_markdown, scaling_rows
from vmap_cli.analysis.stats import (
    FINAL_LAST,
    final_performance,
    late_rise,
    probability_of_improvement,
    seed_interval,
    steps_to_threshold,
)
from vmap_cli.analysis.summary import aggregate_markdown, aggregate_rows, summary_markdown, summary_rows
from vmap_cli.analysis.verdicts import E1_E2, STUCK, by_budget, by_budget_markdown, judge
from vmap_cli.store.config import resolve
from vmap_cli.store.logformat import plain
from vmap_cli.store.results import RunResult

THRESHOLDS = (SCALING_REACH, QUESTIONS_REACH)
"""Fractions of the scripted ceiling whose first reaching is reported per seed: the experiment tables' and the
scaling study's 90 %, the questions' 95 %."""
IGNORED = {
    ("learner", "seed"),
    ("learner", "threads"),
    ("learner", "device"),
    ("learner", "total_steps"),
    ("run", "keep_checkpoints"),
    ("run", "frames_every"),
    ("learner", "checkpoints"),
    ("run", "eval_steps"),
}
"""Not part of a method: the seed, the machine's share, the protocol (the experiment's), what is kept on disk."""
PAPER = {
    ("two-agent", "vma3c", 0.01): "~500 (the optimum) by ~1 M of 4 M steps (Figs. 8, 9)",
    ("two-agent", "a3c", 0.01): "poor: the pick-up robot stuck after picking (Figs. 8, 9)",
    ("three-agent", "vma3c", 0.01): "up to ~900, varying widely (Figs. 10, 11)",
    ("three-agent", "a3c", 0.01): "at most ~300 (Figs. 10, 11)",
}
PAPER_E3 = {"vma3c": "high whatever the ER (Figs. 12, 13)", "a3c": "poor, rising with ER (Figs. 12, 13)"}


def _setting_text(key: str, value: Any, error_rate: float) -> str:
    """A setting as a method name shows it: a schedule ending at the run's ER in its open form (one name, every ER)."""
    if key == "er_schedule":
        steps = [tuple(point) for point in value]
        if steps[-1][1] == error_rate:
            steps[-1] = (steps[-1][0], None)
        return schedule_text(tuple(steps))
    return str(value)


def method_of(result: RunResult) -> str:
    """The algorithm, and each setting that differs from what ``vmap train --algo`` would use.

    A run evaluated greedily (``--eval-greedy``, or a greedy replay) ends in ``(greedy)``: the
    training is the same, but its numbers measure another policy, so its seeds are a cell apart."""
    config = result.config
    default = resolve(
        cli_values={
            "run": {"preset": config.run.preset, "algo": config.run.algo},
            "game": {"error_rate": config.game.error_rate},
        }
    ).to_dict()
    mine = config.to_dict()
    changes = []
    for section, values in mine.items():
        for key, value in values.items():
            if (section, key) in IGNORED or (section, key) == ("run", "eval_greedy"):
                continue
            if key == "precision" and value == "bf16" and default[section][key] == "auto":
                continue  # auto resolves to bf16 on these CPUs: the default
            if key == "pipeline" and value == "off":
                continue  # play then learn, as the paper's A3C: the plain method; pipeline=on is named
            if value != default[section][key]:
                changes.append(f"{key}={_setting_text(key, value, config.game.error_rate)}")
    name = " ".join([config.run.algo.upper(), *changes])
    return f"{name} (greedy)" if config.run.eval_greedy else name


def paper_claim(preset: str, algo: str, error_rate: float) -> str:
    """What the paper says of a cell: of its own two presets only, since it ran no other factory."""
    if preset not in E1_E2:
        return "-"
    if (preset, algo, round(error_rate, 6)) in PAPER:
        return PAPER[(preset, algo, round(error_rate, 6))]
    return PAPER_E3.get(algo, "-") if error_rate > 0.01 else "-"


@dataclass
class MethodCell:
    """The seeds of one method at one error rate of one experiment."""

    method: str
    algo: str
    error_rate: float
    runs: list[RunResult]

    def machines(self) -> dict[str, int]:
        """The machines that trained the cell's seeds, with how many seeds each (``unknown``: not recorded)."""
        counts: dict[str, int] = {}
        for r in self.runs:
            name = r.row.get("machine") or "unknown"
            counts[name] = counts.get(name, 0) + 1
        return dict(sorted(counts.items()))

    def summary(self) -> dict[str, Any]:
        finals = [final_performance(r.means) for r in self.runs if r.means]
        lasts = [r.means[-1] for r in self.runs if r.means]
        agents = self.runs[0].row["agents"].split()
        robots_per_seed = [  # the seeds whose evaluations kept each robot's mean (an early replay's did not)
            np.mean([e["agent_means"] for e in r.evaluations[-FINAL_LAST:]], axis=0)
            for r in self.runs
            if r.evaluations and all(e["agent_means"] for e in r.evaluations[-FINAL_LAST:])
        ]
        robot_finals = np.mean(robots_per_seed, axis=0) if robots_per_seed else np.array([])
        # The robots' means over seeds hide a seed whose robot is stuck beside one whose robot works.
        stuck = sum(
            any(v <= STUCK for agent, v in zip(agents, robots, strict=False) if agent.startswith("pickup"))
            for robots in robots_per_seed
        )
        ceilings = [r.row["ceiling_mean"] for r in self.runs if r.row["ceiling_mean"] is not None]
        ceiling = float(np.mean(ceilings)) if ceilings else None
        randoms = [r.row["random_mean"] for r in self.runs if r.row["random_mean"] is not None]
        trained = [r for r in self.runs if r.row.get("replay_of") is None]  # a replay's curve starts at its window
        reach = {}
        for fraction in THRESHOLDS:
            if ceiling is None:
                continue
            reach[f"{fraction:g}"] = {
                r.row["seed"]: steps_to_threshold(r.steps, r.means, fraction * ceiling) for r in trained
            }
        final = seed_interval(finals) if finals else None
        return {
            "method": self.method,
            "algo": self.algo,
            "error_rate": self.error_rate,
            "seeds": sorted(r.row["seed"] for r in self.runs),
            "finals": finals,
            "runs": [r.id for r in self.runs],
            "final": final.to_json() if final else None,
            "last": seed_interval(lasts).to_json() if lasts else None,
            "robots": dict(zip(agents, (float(v) for v in np.atleast_1d(robot_finals)), strict=False)),
            "n_robots": len(agents),
            "stuck": {"seeds": int(stuck), "of": len(robots_per_seed)},
            "ceiling": ceiling,
            "random": float(np.mean(randoms)) if randoms else None,
            "fraction_of_ceiling": final.mean / ceiling if final and ceiling else None,
            "steps_to": reach,
            "seconds_per_step": {r.row["seed"]: _seconds_per_step(r) for r in trained},
            "late_rises": [rise for r in trained if (rise := late_rise(r.means)) is not None],
            "total_steps": [r.row["steps"] for r in self.runs],
            "machines": self.machines(),
            "paper": paper_claim(self.runs[0].row["preset"], self.algo, self.error_rate),
        }


def _seconds_per_step(result: RunResult) -> float | None:
    """A run's wall time (its evaluations included) over its steps: the hours it took to reach a level are its
    step there times this, an estimate that takes the run's speed as even (exported evaluations keep no clock)."""
    wall, steps = result.row.get("wall_s"), result.row.get("steps")
    return float(wall) / int(steps) if wall and steps else None


ExperimentKey = tuple[str, int, int, int]
"""preset, training budget, checkpoints, evaluation steps: a protocol on a layout."""


def experiment_key(r: RunResult) -> ExperimentKey:
    return (r.row["preset"], int(r.row["total_steps"]), r.config.learner.checkpoints, r.config.run.eval_steps)


CellRuns = list[tuple[tuple[str, float], list[RunResult]]]
"""An experiment's (method, error rate) pairs, each with every run that claims it, in the results' order."""


def runs_by_experiment(results: list[RunResult]) -> dict[ExperimentKey, CellRuns]:
    """Each experiment's cells with all their runs, ordered by method then error rate; the experiments by robot
    count, then preset. One pass over the results: naming a run's method resolves its defaults, which is the
    cost of a report."""
    grouped: dict[ExperimentKey, dict[tuple[str, float], list[RunResult]]] = defaultdict(lambda: defaultdict(list))
    robots: dict[ExperimentKey, int] = {}
    for r in results:
        key = experiment_key(r)
        grouped[key][(method_of(r), round(float(r.row["error_rate"]), 9))].append(r)
        robots[key] = len(r.config.game.agent_names)
    return {key: sorted(grouped[key].items()) for key in sorted(grouped, key=lambda k: (robots[k], k))}


def experiments_of(results: list[RunResult]) -> dict[ExperimentKey, list[MethodCell]]:
    """Each experiment's cells, ordered by method then error rate; the experiments by robot count, then preset."""
    return method_cells(runs_by_experiment(results))


def method_cells(grouped: dict[ExperimentKey, CellRuns]) -> dict[ExperimentKey, list[MethodCell]]:
    """:func:`runs_by_experiment`'s cells, each with one run a seed."""
    return {
        key: [MethodCell(method, runs[0].row["algo"], er, one_per_seed(runs)) for (method, er), runs in cells]
        for key, cells in grouped.items()
    }


def one_per_seed(runs: list[RunResult]) -> list[RunResult]:
    """A cell's runs, one per seed: a seed run twice (a rerun, two exports, a run and its sampled replay)
    is one sample, not two.

    The finished run wins, then a trained run over a replay (which holds only the last
    checkpoints), then the latest (run ids start with their UTC creation time)."""
    best: dict[int, RunResult] = {}
    for r in sorted(runs, key=lambda r: (r.row["status"] == "finished", r.row.get("replay_of") is None, r.id)):
        best[int(r.row["seed"])] = r
    return [best[seed] for seed in sorted(best)]


def seeds_run_twice(grouped: dict[ExperimentKey, CellRuns]) -> list[dict[str, Any]]:
    """Each seed of a cell of ``grouped`` (:func:`runs_by_experiment`) that more than one run claims, with the
    runs and the one the report uses.

    Not an error (a rerun, or a run in two exported folders), but never silent: a report names each."""
    found = []
    for (preset, budget, *_), cells in grouped.items():
        for (method, error_rate), runs in cells:
            used = {int(r.row["seed"]): r.id for r in one_per_seed(runs)}
            claims: dict[int, list[str]] = defaultdict(list)
            for r in runs:
                if r.id not in used.values():
                    claims[int(r.row["seed"])].append(r.id)
            for seed, others in sorted(claims.items()):
                entry = {"preset": preset, "total_steps": budget, "method": method}
                entry |= {"error_rate": error_rate, "seed": seed, "used": used[seed], "not_used": others}
                found.append(entry)
    return found


def improvements(cells: list[MethodCell]) -> list[dict[str, Any]]:
    """Per error rate, P(a seed of VMA3C beats a seed of A3C) on final performance, for every
    VMA3C method whose A3C twin (the same other settings) is there too."""
    found = []
    by = {(c.method, c.error_rate): c for c in cells}
    for cell in cells:
        if cell.algo != "vma3c":
            continue
        twin = by.get(("A3C" + cell.method[len("VMA3C") :], cell.error_rate))
        if twin is None:
            continue
        fa = [final_performance(r.means) for r in cell.runs if r.means]
        fb = [final_performance(r.means) for r in twin.runs if r.means]
        if fa and fb:
            pair = {"error_rate": cell.error_rate, "a": cell.method, "b": twin.method}
            if cell.machines() != twin.machines() or len(cell.machines()) > 1:
                pair["machines"] = {"a": cell.machines(), "b": twin.machines()}
            found.append({**pair, **probability_of_improvement(fa, fb).to_json()})
    return found


def build_report(results: list[RunResult]) -> dict[str, Any]:
    """Every number of the report, as plain JSON."""
    experiments = []
    grouped = runs_by_experiment(results)
    for (preset, budget, checkpoints, eval_steps), cells in method_cells(grouped).items():
        experiment = {
            "name": f"{preset}-{budget // 1000}k-c{checkpoints}-e{eval_steps}",
            "preset": preset,
            "total_steps": budget,
            "checkpoints": checkpoints,
            "eval_steps": eval_steps,
            "cells": [c.summary() for c in cells],
            "improvement": improvements(cells),
        }
        experiment["verdicts"] = judge(experiment)
        experiments.append(experiment)
    report = {"runs": len(results), "summary": summary_rows(experiments), "aggregate": aggregate_rows(experiments)}
    report["experiments"] = experiments
    report["questions"] = question_rows(experiments)
    report["scaling"] = scaling_rows(experiments)
    report["claims_by_budget"] = by_budget(experiments)
    report["seeds_run_twice"] = seeds_run_twice(grouped)
    return plain(report)  # JSON-ready: a run with no evaluation yet gives NaN somewhere, which JSON has no word for


def to_markdown(
    report: dict[str, Any],
    figures: dict[str, list[str]],
    sources: list[str],
    title: str = "vmap report",
    intro: str = "",
    appendix: str = "",
) -> str:
    """The report as markdown: ``intro`` under the title, ``appendix`` (sections not made of runs) at the end."""
    lines = [f"# {title}", "", *([intro, ""] if intro else [])]
    lines += [f"{report['runs']} runs, from: {', '.join(sources)}.", ""]
    lines += summary_markdown(report.get("summary", []))
    lines += aggregate_markdown(report.get("aggregate", []))
    lines += [f"![{Path(path).stem}]({path})\n" for path in figures.get("summary", []) if path.endswith(".png")]
    lines += by_budget_markdown(report.get("claims_by_budget", []))
    lines += questions_markdown(report.get("questions", []), figures.get("questions", []))
    lines += scaling_markdown(report.get("scaling", []), figures.get("scaling", []))
    lines += [STATISTICS_NOTE, ""]
    for exp in report["experiments"]:
        lines += experiment_markdown(exp)
        for path in figures.get(exp["name"], []):
            if path.endswith(".png"):
                lines += [f"![{Path(path).stem}]({path})", ""]
    if report.get("seeds_run_twice"):
        lines += ["## Seeds run more than once", "", SEEDS_TWICE_NOTE, ""]
        for c in report["seeds_run_twice"]:
            cell = f"{c['preset']}, {c['total_steps']:,} steps, {c['method']}, ER {c['error_rate']:g}"
            lines.append(f"- {cell}, seed {c['seed']}: uses {c['used']}, not {', '.join(c['not_used'])}")
        lines.append("")
    if appendix:
        lines += [appendix, ""]
    return "\n".join(lines)


SEEDS_TWICE_NOTE = (
    "A seed is one sample however often it was run: where several runs claim one seed of a cell "
    "(a rerun, one run in two results folders, a run and its sampled replay), the report uses the finished "
    "one, then a trained run over a replay, then the latest."
)
