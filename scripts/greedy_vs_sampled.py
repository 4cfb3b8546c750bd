"""Greedy against sampled evaluation (the reproduction's ablation): the last checkpoints of runs, played both ways.

    python scripts/greedy_vs_sampled.py --runs-dir RUNS --sweep NAME [--sweep NAME ...] --out results/greedy-vs-sampled

Training does not depend on how checkpoints are evaluated (evaluations play their own games
from seed 0 and never touch the learner's generators), so evaluating a finished run's last 5
checkpoints with the heads' argmax gives exactly what a run trained with ``--eval-greedy``
would have logged, for a fraction of the compute. The sampled side is replayed too, as a
check that the replay matches what the run logged. Writes OUT/evaluations.csv (run, step,
mode, mean, stderr, and the run's preset, training steps, method and ER) and prints, per
preset, training budget, method and ER, the final performance (mean of the last 5
checkpoints) both ways with its 95 % bootstrap interval over seeds. An existing
OUT/evaluations.csv is added to, not overwritten: the rows of runs replayed now replace their
old ones and every other row is kept, so that runs held on different machines (or deleted
since their replay) can be brought into one table.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import torch

from agents.evaluate import evaluate, model_policy
from agents.policy import load_policy
from vmap_cli.analysis.report import method_of
from vmap_cli.analysis.stats import seed_interval
from vmap_cli.store.record import RegistryError, RunRecord
from vmap_cli.store.registry import Registry
from vmap_cli.store.results import RunResult

LAST = 5
"""Checkpoints per run: the final performance's own window."""
FIELDS = ["run_id", "step", "mode", "mean", "stderr", "preset", "total_steps", "method", "error_rate"]
"""The replay table's columns: the run's cell is carried so that rows outlive the run's folder."""


def replay(registry: Registry, run_id: str, step: int, greedy: bool, eval_steps: int) -> tuple[float, float]:
    """One checkpoint's evaluation (mean, stderr), played as the run played it: seed 0, on the CPU."""
    path, _ = registry.checkpoint(run_id, step)
    policy, cpu = load_policy(path, torch.device("cpu")), torch.device("cpu")
    result = evaluate(policy.game, lambda env: model_policy(policy.model, cpu, greedy, 0), eval_steps, 0)
    summary = result.summary()
    return float(summary["mean"]), float(summary["stderr"])


def read_rows(path: Path) -> list[dict]:
    """The rows an earlier replay wrote to ``path`` (none if it does not exist)."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = sorted(set(FIELDS) - set(reader.fieldnames or []))
        if missing:
            raise SystemExit(f"error: {path} is not a replay table: it lacks the columns {missing}")
        return list(reader)


def final_table(rows: list[dict]) -> list[str]:
    """Markdown lines: per preset, training budget, method and ER, the final performance both ways over seeds."""
    means: dict[tuple, list[float]] = defaultdict(list)
    for row in rows:
        cell = (row["preset"], int(row["total_steps"]), row["method"], float(row["error_rate"]))
        means[(cell, row["mode"], row["run_id"])].append(float(row["mean"]))
    finals: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for (cell, mode, _), values in sorted(means.items()):
        finals[cell][mode].append(sum(values) / len(values))
    lines = [
        "| preset | steps | method | ER | seeds | sampled: final [95 % CI] | greedy: final [95 % CI] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (preset, steps, method, er), modes in sorted(finals.items()):
        shown = []
        for mode in ("sampled", "greedy"):
            s = seed_interval(modes[mode])
            shown.append(f"{s.mean:.1f}" + (f" [{s.low:.1f}, {s.high:.1f}]" if s.low is not None else " (1 seed)"))
        seeds = len(modes["sampled"])
        lines.append(f"| {preset} | {steps:,} | {method} | {er:g} | {seeds} | {shown[0]} | {shown[1]} |")
    return lines


def runs_to_replay(registry: Registry, sweeps: list[str], algo: str) -> list[RunRecord]:
    """The finished ``algo`` runs of each sweep; a sweep with none is an error, before anything is played."""
    records = []
    for sweep in sweeps:
        found = registry.list(sweep=sweep, status="finished", algo=algo)
        if not found:
            raise SystemExit(f"error: invalid --sweep {sweep!r}: no finished {algo} runs of it in {registry.root}")
        records += [registry.get(row.id) for row in found]
    return records


def replay_run(registry: Registry, record: RunRecord) -> list[dict]:
    """The run's last checkpoints played sampled and greedy: one row per checkpoint and mode."""
    steps = [e["step"] for e in record.evaluations][-LAST:]
    logged = [e["mean"] for e in record.evaluations][-LAST:]
    named = {"preset": record.preset, "total_steps": record.config.learner.total_steps}
    named |= {"method": method_of(RunResult(row={"id": record.id}, config=record.config))}
    named |= {"error_rate": record.error_rate}
    rows, means = [], {}
    for greedy in (False, True):
        mode = "greedy" if greedy else "sampled"
        means[mode] = []
        for step in steps:
            mean, stderr = replay(registry, record.id, step, greedy, record.config.run.eval_steps)
            rows.append({"run_id": record.id, "step": step, "mode": mode, "mean": mean, "stderr": stderr} | named)
            means[mode].append(mean)
    if means["sampled"] != logged:
        print(f"warning: {record.id}: the sampled replay {means['sampled']} differs from the log {logged}")
    finals = {mode: sum(values) / len(values) for mode, values in means.items()}
    print(f"{record.id}: sampled {finals['sampled']:.1f}, greedy {finals['greedy']:.1f}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs-dir", required=True)
    parser.add_argument("--sweep", action="append", required=True)
    parser.add_argument("--algo", default="vma3c", help="only runs of this algorithm [vma3c]")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    table = args.out / "evaluations.csv"
    kept = read_rows(table)
    try:
        registry = Registry(Path(args.runs_dir), create=False)
    except RegistryError as exc:
        raise SystemExit(f"error: {exc}") from None
    records = runs_to_replay(registry, args.sweep, args.algo)
    torch.set_num_threads(1)
    rows = [row for record in records for row in replay_run(registry, record)]
    replayed = {row["run_id"] for row in rows}
    rows = [row for row in kept if row["run_id"] not in replayed] + rows
    args.out.mkdir(parents=True, exist_ok=True)
    partial = table.with_suffix(".csv.partial")
    with open(partial, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    partial.replace(table)  # the old table stays whole until the new one is
    print()
    print("\n".join(final_table(rows)))


if __name__ == "__main__":
    main()
