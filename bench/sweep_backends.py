"""A 4-cell sweep's wall-clock with the local and the Ray backend on this machine's CPUs, and
the overhead of a Ray cell against a local one (a 1-cell sweep each, same tiny run).

    python bench/sweep_backends.py [--steps 800]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def sweep_wall(backend: str, ers: str, steps: int, runs_dir: Path) -> float:
    command = [sys.executable, "-m", "vmap_cli", "sweep", "--er", ers, "--algo", "vma3c", "--steps", str(steps)]
    command += ["--checkpoints", "2", "--eval-steps", "200", "--num-envs", "4", "--runs-dir", str(runs_dir)]
    command += ["--workers", "2"] if backend == "local" else ["--backend", "ray", "--cpus-per-run", "1"]
    env = {**os.environ, "VMAP_THREADS": "1"}
    start = time.perf_counter()
    subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=800)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        walls = {}
        for name, ers in (("one", "0.01"), ("four", "0.01,0.02,0.03,0.04")):
            for backend in ("local", "ray"):
                walls[name, backend] = sweep_wall(backend, ers, args.steps, Path(tmp) / f"{name}-{backend}")
    cpus = len(os.sched_getaffinity(0))
    print(f"1-cell sweep: local {walls['one', 'local']:.1f} s, ray {walls['one', 'ray']:.1f} s")
    print(f"Ray overhead per cell (start-up included): {walls['one', 'ray'] - walls['one', 'local']:.1f} s")
    print(f"4-cell sweep on {cpus} CPUs: local {walls['four', 'local']:.1f} s, ray {walls['four', 'ray']:.1f} s")


if __name__ == "__main__":
    main()
