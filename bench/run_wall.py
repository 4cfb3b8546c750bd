"""Where the wall-clock of a whole run goes: the full ``vmap train`` command, split by part.

Runs ``vmap train --preset two-agent --algo vma3c --steps 1000000`` (40 checkpoints, each
evaluated over 10,000 steps, the scripted ceiling first) in a temporary registry, then reads
the run's ``/timing`` record (seconds per part, written by the training job) and prints the
split; the last line is ``1M-step run wall-clock: S s`` (the process, start-up included).

    python bench/run_wall.py [--steps 1000000] [-- extra vmap train options]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("extra", nargs="*", help="more vmap train options (after --)")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from vmap_cli.store.logread import read_log

    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = Path(tmp) / "runs"
        command = [sys.executable, "-m", "vmap_cli", "train", "--preset", "two-agent", "--algo", "vma3c"]
        command += ["--steps", str(args.steps), "--runs-dir", str(runs_dir), "--quiet", *args.extra]
        print("$ vmap " + " ".join(command[3:]), flush=True)
        started = time.perf_counter()
        subprocess.run(command, cwd=ROOT, check=True)
        wall = time.perf_counter() - started
        (run_dir,) = [p for p in runs_dir.iterdir() if p.is_dir() and (p / "run.json").is_file()]
        metrics = read_log(run_dir).metrics
        (timing,) = metrics["/timing"]
        evals = metrics["/eval"]
        episode = json.loads((run_dir / "run.json").read_text())["config"]["game"]["max_steps"]
    parts = {k.removeprefix("seconds/"): v for k, v in timing.items() if k.startswith("seconds/")}
    accounted = sum(parts.values())
    parts["start-up and the rest"] = wall - accounted
    for part, seconds in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"{part:24s} {seconds:8.1f} s  {seconds / wall:6.1%}")
    if "beside/evaluations" in timing:
        played = int(timing["beside/evaluation_steps"])
        print(
            f"(the evaluations' thread, beside the training: {timing['beside/evaluations']:.1f} s, "
            f"{played} of their {len(evals) * episode} steps; the run played the rest)"
        )
    steps = args.steps
    print(
        f"training speed: {steps / parts.get('training', float('nan')):,.0f} steps/s; {len(evals)} evaluations, "
        f"last mean {evals[-1]['mean']:.1f}"
    )
    label = "1M-step" if steps == 1_000_000 else f"{steps:,}-step"
    print(f"{label} run wall-clock: {wall:.0f} s")


if __name__ == "__main__":
    main()
