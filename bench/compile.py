"""torch.compile (inductor, CPU) against eager for the bf16 training pass: its gain, and its compile time.

Times the learner's training pass (``ActorLearner.learn`` at bf16: returns, loss with the forward
pass in autocast, backward, RMSProp on 80 observations) of two identical channels-last models,
one compiled, in 15 interleaved slices of 3 passes; prints the compile time and the two
medians. Needs a C++ compiler (inductor generates C++).

    python bench/compile.py
"""

from __future__ import annotations

import statistics
import time

import torch
from rollouts import random_rollout

from agents import network
from agents.config import LearnerConfig
from agents.learner import ActorLearner, make_optimizer
from envs.config import make_config


def main() -> None:
    torch.set_num_threads(2)
    game, cfg = make_config("two-agent"), LearnerConfig(precision="bf16")
    learner = ActorLearner(game, cfg, 16, 0, torch.device("cpu"))
    rollout, bootstrap = random_rollout(game, cfg, 16), torch.zeros(16)  # 5 steps of 16 games: 80 observations
    eager, other = network.make_model(game), network.make_model(game)
    other.load_state_dict(eager.state_dict())
    compiled = torch.compile(other)
    eager_opt, other_opt = make_optimizer(eager.parameters(), cfg), make_optimizer(other.parameters(), cfg)

    def step(model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> None:
        learner.learn(model, optimizer, 0, rollout, lambda: bootstrap)

    started = time.perf_counter()
    step(compiled, other_opt)
    print(f"compile: {time.perf_counter() - started:.1f} s")
    times: dict[str, list[float]] = {"eager": [], "compiled": []}
    for _ in range(15):
        for name, model, optimizer in (("eager", eager, eager_opt), ("compiled", compiled, other_opt)):
            started = time.perf_counter()
            for _ in range(3):
                step(model, optimizer)
            times[name].append((time.perf_counter() - started) / 3 * 1000)
    for name, values in times.items():
        print(f"{name:9s} training pass {statistics.median(values):6.2f} ms")


if __name__ == "__main__":
    main()
