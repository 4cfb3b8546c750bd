"""How long `vmap report` takes on a 100-run results folder (the paper's grid with 5 seeds).

The folder is made from the committed results: their evaluations relabelled as 2 algorithms
x 5 error rates x 5 seeds x 2 budgets, so every figure and table of the report is drawn.

    python bench/report_speed.py [--runs-from results/precision-check]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import tempfile
import time
from pathlib import Path

from vmap_cli.analysis.report_files import write_report
from vmap_cli.store.results import RunResult, read_results, write_results


def synthetic(source: list[RunResult], count: int) -> list[RunResult]:
    cells = itertools.product((1_000_000, 4_000_000), ("a3c", "vma3c"), (0.01, 0.02, 0.03, 0.04, 0.05), range(1, 6))
    out = []
    for i, (budget, algo, er, seed) in enumerate(itertools.islice(cells, count)):
        base = source[i % len(source)]
        config = base.config
        config = dataclasses.replace(
            config,
            run=dataclasses.replace(config.run, algo=algo),
            game=dataclasses.replace(config.game, error_rate=er, comm_map="holder" if algo == "vma3c" else "none"),
            learner=config.learner.replace(seed=seed, total_steps=budget),
        )
        row = {**base.row, "id": f"run-{i:03d}", "algo": algo, "error_rate": er, "seed": seed, "total_steps": budget}
        out.append(RunResult(row, config, base.evaluations))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs-from", default="results/precision-check")
    parser.add_argument("--runs", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "results"
        write_results(folder, synthetic(read_results(Path(args.runs_from)), args.runs))
        size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
        start = time.perf_counter()
        results = read_results(folder)
        read_s = time.perf_counter() - start
        report = write_report(results, Path(tmp) / "report", [str(folder)])
        total = time.perf_counter() - start
        figures = len(list((Path(tmp) / "report" / "figures").glob("*.png")))
    print(f"results folder: {len(results)} runs, {size / 1024:.0f} KB ({size / 1024 / len(results):.1f} KB a run)")
    print(f"read: {read_s:.2f} s; {len(report['experiments'])} experiments, {figures} figures (PNG + SVG)")
    print(f"vmap report on {len(results)} runs: {total:.1f} s")


if __name__ == "__main__":
    main()
