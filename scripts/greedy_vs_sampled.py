"""Greedy against sampled evaluation (the reproduction's ablation): the last checkpoints of runs, played both ways.

    python scripts/greedy_vs_sampled.py --runs-dir RUNS --sweep NAME [--sweep NAME ...] --out results/greedy-vs-sampled

Training does not depend on how checkpoints are evaluated (evaluations play their own games
from seed 0 and never touch the learner's generators), so evaluating a finished run's last 5
checkpoints with the heads' argmax gives exactly what a run trained with ``--eval-greedy``
would have logged, for a fraction of the compute. The sampled side is replayed too, as a
check that the replay matches what the run logged. Writes OUT/evaluations.csv (run, step,
mode, mean, stderr) and prints, per preset, method and ER, the final performance (mean of the
last 5 checkpoints) both ways with its 95 % bootstrap interval over seeds.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import torch

from agents.evaluate import evaluate, model_policy
from agents.policy import load_policy
from vmap_cli.registry import Registry
from vmap_cli.report import method_of
from vmap_cli.results import RunResult
from vmap_cli.stats import seed_interval

LAST = 5
"""Checkpoints per run: the final performance's own window."""


def replay(registry: Registry, run_id: str, step: int, greedy: bool, eval_steps: int) -> tuple[float, float]:
    path, _ = registry.checkpoint(run_id, step)
    policy, cpu = load_policy(path, torch.device("cpu")), torch.device("cpu")
    result = evaluate(policy.game, lambda env: model_policy(policy.model, cpu, greedy, 0), eval_steps, 0)
    summary = result.summary()
    return float(summary["mean"]), float(summary["stderr"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs-dir", required=True)
    parser.add_argument("--sweep", action="append", required=True)
    parser.add_argument("--algo", default="vma3c", help="only runs of this algorithm [vma3c]")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    registry = Registry(Path(args.runs_dir))
    rows, finals = [], defaultdict(lambda: defaultdict(list))
    for sweep in args.sweep:
        for row in registry.list(sweep=sweep, status="finished", algo=args.algo):
            record = registry.get(row.id)
            steps = [e["step"] for e in record.evaluations][-LAST:]
            logged = [e["mean"] for e in record.evaluations][-LAST:]
            means = {}
            for greedy in (False, True):
                mode = "greedy" if greedy else "sampled"
                means[mode] = []
                for step in steps:
                    mean, stderr = replay(registry, record.id, step, greedy, record.config.run.eval_steps)
                    rows.append({"run_id": record.id, "step": step, "mode": mode, "mean": mean, "stderr": stderr})
                    means[mode].append(mean)
            if means["sampled"] != logged:
                print(f"warning: {record.id}: the sampled replay {means['sampled']} differs from the log {logged}")
            key = (record.preset, method_of(RunResult(row={"id": record.id}, config=record.config)), record.error_rate)
            for mode, values in means.items():
                finals[key][mode].append(sum(values) / len(values))
            print(f"{record.id}: sampled {finals[key]['sampled'][-1]:.1f}, greedy {finals[key]['greedy'][-1]:.1f}")
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "evaluations.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["run_id", "step", "mode", "mean", "stderr"])
        writer.writeheader()
        writer.writerows(rows)
    print("\n| preset | method | ER | seeds | sampled: final [95 % CI] | greedy: final [95 % CI] |")
    print("| --- | --- | --- | --- | --- | --- |")
    for (preset, method, er), modes in sorted(finals.items()):
        shown = []
        for mode in ("sampled", "greedy"):
            s = seed_interval(modes[mode])
            shown.append(f"{s.mean:.1f}" + (f" [{s.low:.1f}, {s.high:.1f}]" if s.low is not None else " (1 seed)"))
        print(f"| {preset} | {method} | {er:g} | {len(modes['sampled'])} | {shown[0]} | {shown[1]} |")


if __name__ == "__main__":
    main()
