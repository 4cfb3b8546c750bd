"""The report's two tables (vmap_cli/analysis/experiment_tables.py): the paper's methods, in any precision,
then the variants."""

from __future__ import annotations

import dataclasses

import pytest
from helpers import grid_result

from vmap_cli.analysis.experiment_tables import experiment_markdown
from vmap_cli.analysis.report import (
    MethodCell,
    experiments_of,
    improvements,
    method_of,
    one_per_seed,
    paper_claim,
)
from vmap_cli.store.config import resolve
from vmap_cli.store.results import RunResult


def summary(method: str, mean: float) -> dict:
    interval = {"mean": mean, "low": mean - 5, "high": mean + 5, "iqm": None}
    return {
        "method": method,
        "algo": method.split()[0].lower(),
        "error_rate": 0.01,
        "seeds": [1, 2, 3],
        "final": interval,
        "last": interval,
        "robots": {"pickup_0": 300.0, "mechanic_0": 20.0},
        "stuck": {"seeds": 0, "of": 3},
        "ceiling": 500.0,
        "random": 25.0,
        "fraction_of_ceiling": mean / 500.0,
        "steps_to": {"0.9": {1: None, 2: None, 3: None}},
        "paper": "-",
        "machines": {"amd-epyc-avx2": 3},
    }


def test_the_papers_methods_in_fp32_sit_in_the_first_table_and_variants_in_the_second() -> None:
    methods = ["VMA3C", "VMA3C precision=fp32", "A3C precision=fp32", "VMA3C comm_map=separate precision=fp32"]
    exp = {
        "preset": "two-agent",
        "total_steps": 1_000_000,
        "checkpoints": 40,
        "eval_steps": 10_000,
        "cells": [summary(m, 400.0 + i) for i, m in enumerate(methods)],
        "improvement": [],
        "verdicts": [],
    }
    text = "\n".join(experiment_markdown(exp))
    paper, variants = text.split("Variants and ablations")
    for method in methods[:3]:
        assert f"| {method} | 0.01 |" in paper
    assert "comm_map=separate" not in paper
    assert f"| {methods[3]} | 0.01 |" in variants and "| VMA3C | 0.01 |" not in variants


def test_a_cell_of_several_machines_says_so_and_so_does_its_comparison() -> None:
    vma3c = [run(1, 300.0, "intel-xeon-amx"), run(2, 300.0, "intel-xeon-amx"), run(3, 300.0, "amd-epyc-avx2")]
    a3c = [run(k, 10.0, "amd-epyc-avx2", algo="a3c") for k in (1, 2, 3)]
    cells = [MethodCell("A3C", "a3c", 0.01, a3c), MethodCell("VMA3C", "vma3c", 0.01, vma3c)]
    assert cells[1].summary()["machines"] == {"amd-epyc-avx2": 1, "intel-xeon-amx": 2}
    (imp,) = improvements(cells)
    exp = {"preset": "two-agent", "total_steps": 1_000_000, "checkpoints": 40, "eval_steps": 10_000}
    exp |= {"cells": [c.summary() for c in cells], "improvement": [imp], "verdicts": []}
    text = "\n".join(experiment_markdown(exp))
    assert "| mixed: amd-epyc-avx2 x1, intel-xeon-amx x2 |" in text and "| amd-epyc-avx2 |" in text
    assert "(machines: mixed: amd-epyc-avx2 x1, intel-xeon-amx x2 against amd-epyc-avx2)" in text


def run(seed: int, pickup: float, machine: str | None = None, algo: str = "vma3c") -> RunResult:
    """A finished two-agent VMA3C run whose last 5 evaluations give ``pickup`` to its pick-up robot."""
    config = resolve(cli_values={"run": {"preset": "two-agent", "algo": algo}})
    row = {"id": f"{algo}-s{seed}", "seed": seed, "preset": "two-agent", "agents": "pickup_0 mechanic_0"}
    row |= {"machine": machine, "algo": algo}
    row |= {"ceiling_mean": 460.0, "random_mean": 25.0, "steps": 1_000_000, "status": "finished"}
    evaluations = [
        {"step": step, "mean": pickup + 20.0, "agent_means": [pickup, 20.0]}
        for step in range(100_000, 700_000, 100_000)
    ]
    return RunResult(row=row, config=config, evaluations=evaluations)


def test_stuck_counts_the_seeds_whose_pick_up_robot_ends_at_20_or_less() -> None:
    """Two seeds at 400 and one at 10 average 270 a robot: the column says one seed of three is stuck."""
    cell = MethodCell("VMA3C", "vma3c", 0.01, [run(1, 400.0), run(2, 10.0), run(3, 20.0)])
    found = cell.summary()
    assert found["stuck"] == {"seeds": 2, "of": 3}
    assert found["robots"]["pickup_0"] == pytest.approx(430.0 / 3)
    exp = {"preset": "two-agent", "total_steps": 1_000_000, "checkpoints": 40, "eval_steps": 10_000}
    exp |= {"cells": [found], "improvement": [], "verdicts": []}
    assert "| 20.0 | 2/3 |" in "\n".join(experiment_markdown(exp))
    assert MethodCell("VMA3C", "vma3c", 0.01, [run(1, 20.1)]).summary()["stuck"] == {"seeds": 0, "of": 1}


def greedy(result: RunResult) -> RunResult:
    """``result`` as its greedy replay: the config's eval_greedy set, the source named."""
    config = dataclasses.replace(result.config, run=dataclasses.replace(result.config.run, eval_greedy=True))
    return RunResult({**result.row, "id": f"{result.id}.replay-greedy", "replay_of": result.id}, config, [])


def test_a_greedy_evaluation_is_a_method_of_its_own() -> None:
    """Greedy numbers measure another policy than sampled ones: never two seeds of one cell."""
    trained = run(1, 300.0)
    assert method_of(trained) == "VMA3C" and method_of(greedy(trained)) == "VMA3C (greedy)"
    separate = resolve(cli_values={"run": {"preset": "two-agent"}, "game": {"comm_map": "separate"}})
    assert method_of(greedy(RunResult(trained.row, separate))) == "VMA3C comm_map=separate (greedy)"
    row = {**trained.row, "total_steps": 1_000_000, "error_rate": 0.01}
    (cells,) = experiments_of([RunResult(row, trained.config), greedy(RunResult(row, trained.config))]).values()
    assert [(c.method, len(c.runs)) for c in cells] == [("VMA3C", 1), ("VMA3C (greedy)", 1)]


def test_a_seed_is_its_trained_run_rather_than_a_sampled_replay_of_it() -> None:
    """A sampled replay is the same cell and seed as its run, but holds only the last checkpoints."""
    trained = run(1, 300.0)
    replay = RunResult({**trained.row, "id": f"{trained.id}.replay-sampled", "replay_of": trained.id}, trained.config)
    assert one_per_seed([replay, trained]) == one_per_seed([trained, replay]) == [trained]


def test_robots_are_the_seeds_that_kept_each_robots_mean() -> None:
    """A replay made before agent means were kept has none; the cell's robots come from the seeds that have."""
    bare = run(2, 10.0)
    bare.evaluations = [{**e, "agent_means": []} for e in bare.evaluations]
    found = MethodCell("VMA3C", "vma3c", 0.01, [run(1, 400.0), bare]).summary()
    assert found["robots"] == {"pickup_0": 400.0, "mechanic_0": 20.0} and found["stuck"] == {"seeds": 0, "of": 1}


def test_a_replay_says_nothing_of_when_its_seed_reached_the_ceiling() -> None:
    """A replay holds its run's last checkpoints alone: its first step above 90 % is not its run's."""
    replay = run(1, 440.0)
    replay.row |= {"id": "vma3c-s1.replay-greedy", "replay_of": "vma3c-s1"}
    found = MethodCell("VMA3C (greedy)", "vma3c", 0.01, [replay, run(2, 440.0)]).summary()
    assert found["steps_to"]["0.9"] == {2: 100_000}


def paper_cell(algo: str, finals: list[float]) -> dict:
    """A summary cell of one of the paper's methods at ER 0.05 in fp32, as the summary table reads it."""
    method = f"{algo.upper()} precision=fp32"
    return {"algo": algo, "method": method, "error_rate": 0.05, "finals": finals, "final": {}, "machines": {}}


@pytest.mark.parametrize(
    ("a3c", "vma3c", "says"),
    [
        ([103.6, 103.8], [103.3], "too few seeds to say"),  # the bracket would be one seed's range alone
        ([103.6], [103.3], "too few seeds to say"),
        ([100.0, 101.0], [200.0, 210.0], "map helps"),
        ([100.0, 101.0], [90.0, 95.0], "map hurts"),
        ([100.0, 110.0], [105.0, 108.0], "no difference shown"),
    ],
)
def test_the_summary_says_nothing_below_two_seeds_a_side(a3c, vma3c, says) -> None:
    from vmap_cli.analysis.summary import summary_rows

    cells = [paper_cell("a3c", a3c), paper_cell("vma3c", vma3c)]
    exp = {"preset": "two-agent", "total_steps": 4_000_000, "cells": cells}
    (row,) = summary_rows([exp])
    assert row["says"] == says and row["seeds"] == {"a3c": len(a3c), "vma3c": len(vma3c)}


def test_the_paper_speaks_of_its_own_two_presets_only_and_they_come_first() -> None:
    assert paper_claim("three-agent", "a3c", 0.05) == "poor, rising with ER (Figs. 12, 13)"
    assert paper_claim("four-agent", "a3c", 0.05) == "-" and paper_claim("six-agent", "vma3c", 0.01) == "-"
    results = [grid_result(p, "a3c", 1, 0.5, None) for p in ("six-agent", "four-agent", "two-agent")]
    assert [preset for preset, *_ in experiments_of(results)] == ["two-agent", "four-agent", "six-agent"]
