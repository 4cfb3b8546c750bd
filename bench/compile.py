"""torch.compile (inductor, CPU) against eager for the bf16 training pass: its gain, and its compile time.

Times one training pass (forward in bf16 autocast, backward, RMSProp on 80 observations) of
two identical channels-last models, one compiled, in 15 interleaved slices of 3 passes; prints
the compile time and the two medians. Needs a C++ compiler (inductor generates C++).

    python bench/compile.py
"""

from __future__ import annotations

import statistics
import time

import torch

from agents import network
from agents.config import LearnerConfig
from agents.learner import apply_gradients, make_optimizer
from agents.loss import a3c_loss
from envs.config import make_config
from envs.observe import observation_shape


def main() -> None:
    torch.set_num_threads(2)
    game, cfg = make_config("two-agent"), LearnerConfig()
    shape = observation_shape(game)
    batch = torch.randint(0, 256, (80, *shape), dtype=torch.uint8)
    actions, returns = torch.randint(0, 5, (80, 2)), torch.randn(80)
    eager, other = network.make_model(game), network.make_model(game)
    other.load_state_dict(eager.state_dict())
    compiled = torch.compile(other)
    eager_opt, other_opt = make_optimizer(eager.parameters(), cfg), make_optimizer(other.parameters(), cfg)

    def step(model: torch.nn.Module, params: torch.nn.Module, optimizer: torch.optim.Optimizer) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            logits, values = model(batch)
        loss, _ = a3c_loss(logits.float(), values.float(), actions, returns, 1.0, 0.01)
        apply_gradients(params, optimizer, loss, cfg)

    started = time.perf_counter()
    step(compiled, other, other_opt)
    print(f"compile: {time.perf_counter() - started:.1f} s")
    times: dict[str, list[float]] = {"eager": [], "compiled": []}
    for _ in range(15):
        for name, model, params, optimizer in (
            ("eager", eager, eager, eager_opt),
            ("compiled", compiled, other, other_opt),
        ):
            started = time.perf_counter()
            for _ in range(3):
                step(model, params, optimizer)
            times[name].append((time.perf_counter() - started) / 3 * 1000)
    for name, values in times.items():
        print(f"{name:9s} training pass {statistics.median(values):6.2f} ms")


if __name__ == "__main__":
    main()
