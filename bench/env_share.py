"""The game's share of a training step, per preset and observation: is the env ever the bottleneck?

Each configuration is a real ``SyncTrainer`` (the run's defaults: 16 games, T_max 5, one torch
thread, as a sweep's runs have it) whose games' ``step`` is wrapped in a timer: the share is the
time spent inside the vector env (the rules, the pictures or planes, the frame stacks, the
automatic resets) over the time of the whole update (acting, the env, the training pass). Rounds
alternate between the configurations (timings on a shared machine drift) and the median share of
each is printed; nothing but the timer is added to the trainer.

    python bench/env_share.py                                   # every preset, pixels and grid
    python bench/env_share.py --preset ten-agent --observation grid --radius 0,2   # whole and partial views
    python bench/env_share.py --preset ten-agent --observation pixels --radius 1,2 # each robot's own picture
    python bench/env_share.py --preset ten-agent --num-envs 64                     # more games an update
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from agents.config import LearnerConfig
from agents.sync import SyncTrainer
from envs.config import PRESETS, make_config


class TimedStep:
    """Wraps a vector env's ``step``, adding the seconds spent in it to ``seconds``."""

    def __init__(self, step: Callable[..., Any]) -> None:
        self.step, self.seconds = step, 0.0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        started = time.perf_counter()
        try:
            return self.step(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - started


class Configuration:
    """One trainer and the timer on its games."""

    def __init__(self, preset: str, observation: str, radius: int, algo: str, games: int) -> None:
        comm_map = "holder" if algo == "vma3c" else "none"
        game = make_config(preset, observation=observation, observation_radius=radius, comm_map=comm_map)
        cfg = LearnerConfig(total_steps=10**9, precision="fp32", threads=1, num_envs=games)
        self.trainer = SyncTrainer(game, cfg)
        self.timer = TimedStep(self.trainer.actor.env.step)
        self.trainer.actor.env.step = self.timer
        self.steps_per_update = cfg.steps_per_update
        self.label = f"{preset:<12} {algo:<6} {observation:<7} R={radius}"

    def share(self, updates: int) -> tuple[float, float]:
        """(the env's share, training steps per second) over ``updates`` updates."""
        self.timer.seconds = 0.0
        started = time.perf_counter()
        self.trainer.train(self.trainer.step + updates * self.steps_per_update)
        elapsed = time.perf_counter() - started
        return self.timer.seconds / elapsed, updates * self.steps_per_update / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default=",".join(PRESETS), help="comma-separated presets [default: all]")
    parser.add_argument("--observation", default="pixels,grid", help="comma-separated: pixels, grid")
    parser.add_argument("--radius", default="0", help="comma-separated observation radii (0 = whole)")
    parser.add_argument("--algo", default="vma3c", choices=("a3c", "vma3c"))
    parser.add_argument("--num-envs", type=int, default=16, help="games a trainer plays [default: 16, the paper's]")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=40)
    args = parser.parse_args()
    torch.set_num_threads(1)
    configurations = [
        Configuration(preset, observation, radius, args.algo, args.num_envs)
        for preset in args.preset.split(",")
        for observation in args.observation.split(",")
        for radius in map(int, args.radius.split(","))
    ]
    for configuration in configurations:
        configuration.share(3)  # warm-up: oneDNN picks its kernels on the first calls
    shares: dict[str, list[float]] = {c.label: [] for c in configurations}
    speeds: dict[str, list[float]] = {c.label: [] for c in configurations}
    for _ in range(args.rounds):
        for configuration in configurations:
            share, speed = configuration.share(args.updates)
            shares[configuration.label].append(share)
            speeds[configuration.label].append(speed)
    print(f"{'configuration':<34} {'env share':>10} {'train steps/s':>14}   (medians of {args.rounds} rounds)")
    for label in shares:
        share, speed = statistics.median(shares[label]), statistics.median(speeds[label])
        print(f"{label:<34} {share:>9.1%} {speed:>14,.0f}")
    print(f"largest env share: {max(statistics.median(s) for s in shares.values()):.1%}")


if __name__ == "__main__":
    main()
