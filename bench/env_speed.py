"""Steps per second of the vectorised Milk Factory env against the single Gymnasium env.

Both are measured in the same run, interleaved: short timed rounds of the vector env and
of the single env alternate, several times, and the medians are reported, because
timings on a shared machine drift. A "step" is one game advancing one step (a vector
step of N games counts N), observations included, with random actions drawn in advance.

    python bench/env_speed.py                       # two-agent, holder, 16 and 256 games
    python bench/env_speed.py --preset three-agent --comm-map separate --seconds 10
    python bench/env_speed.py --preset ten-agent --observation grid --observation-radius 2   # partial views
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium
import numpy as np

import envs

ACTION_BANK = 512
"""Random actions are drawn in advance, this many steps' worth, and cycled through."""


def time_vector(vec, actions: np.ndarray, seconds: float) -> float:
    """Game steps per second of ``vec`` over about ``seconds``."""
    steps, i = 0, 0
    start = time.perf_counter()
    while True:
        for _ in range(8):
            vec.step(actions[i])
            i = (i + 1) % len(actions)
        steps += 8
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps * vec.num_envs / elapsed


def time_single(env, actions: np.ndarray, seconds: float) -> float:
    """Steps per second of one Gymnasium env over about ``seconds`` (reset when truncated)."""
    steps, i = 0, 0
    start = time.perf_counter()
    while True:
        for _ in range(32):
            _, _, terminated, truncated, _ = env.step(actions[i])
            if terminated or truncated:
                env.reset()
            i = (i + 1) % len(actions)
        steps += 32
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps / elapsed


def measure(size: int, args: argparse.Namespace) -> tuple[list[float], list[float]]:
    """Interleaved rounds: (vector rates, single rates), one of each per round."""
    kwargs = dict(
        preset=args.preset,
        comm_map=args.comm_map,
        error_rate=args.error_rate,
        observation=args.observation,
        observation_radius=args.observation_radius,
    )
    vec = envs.make_vec(size, copy=False, autoreset_mode="same_step", **kwargs)
    single = gymnasium.make("MilkFactory-v0", **kwargs)
    vec.reset(seed=0)
    single.reset(seed=0)
    n_robots = vec.config.n_robots
    rng = np.random.default_rng(0)
    vec_actions = rng.integers(0, 5, size=(ACTION_BANK, size, n_robots))
    single_actions = rng.integers(0, 5, size=(ACTION_BANK, n_robots))
    round_s = args.seconds / (2 * args.rounds)
    time_vector(vec, vec_actions, min(0.2, round_s))  # warm-up: caches, first draws
    time_single(single, single_actions, min(0.2, round_s))
    vec_rates, single_rates = [], []
    for r in range(args.rounds):
        if r % 2 == 0:  # alternate which goes first, so neither always follows the other
            vec_rates.append(time_vector(vec, vec_actions, round_s))
            single_rates.append(time_single(single, single_actions, round_s))
        else:
            single_rates.append(time_single(single, single_actions, round_s))
            vec_rates.append(time_vector(vec, vec_actions, round_s))
    return vec_rates, single_rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="two-agent", choices=sorted(envs.PRESETS))
    parser.add_argument("--comm-map", default="holder", choices=envs.COMM_MAPS)
    parser.add_argument("--seconds", type=float, default=6.0, help="timed seconds per size, both envs together")
    parser.add_argument("--rounds", type=int, default=6, help="interleaved rounds per size (medians are reported)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 256], help="games per vector env")
    parser.add_argument("--error-rate", type=float, default=0.01)
    parser.add_argument("--observation", default="pixels", choices=envs.OBSERVATIONS)
    parser.add_argument("--observation-radius", type=int, default=0, help="each robot's window; 0: the whole")
    args = parser.parse_args()
    if args.seconds <= 0 or args.rounds < 1 or min(args.sizes) < 1:
        parser.error("--seconds must be > 0, --rounds >= 1 and every size >= 1")

    print(
        f"Milk Factory env speed: preset {args.preset}, comm_map {args.comm_map}, ER {args.error_rate}, "
        f"{args.observation} observation, radius {args.observation_radius or 'whole'}, "
        f"{args.rounds} interleaved rounds of {args.seconds / (2 * args.rounds):.2f} s per env and size"
    )
    print("steps/s = games advanced one step per second, observations included; median (min-max)")
    print()
    header = f"{'games':>6} | {'vector steps/s':>28} | {'single env steps/s':>26} | {'vector/single':>13}"
    print(header)
    print("-" * len(header))
    for size in args.sizes:
        vec_rates, single_rates = measure(size, args)
        v, s = statistics.median(vec_rates), statistics.median(single_rates)
        vec_cell = f"{v:>10,.0f} ({min(vec_rates):,.0f}-{max(vec_rates):,.0f})"
        single_cell = f"{s:>8,.0f} ({min(single_rates):,.0f}-{max(single_rates):,.0f})"
        print(f"{size:>6} | {vec_cell:>28} | {single_cell:>26} | {v / s:>12.1f}x", flush=True)


if __name__ == "__main__":
    main()
