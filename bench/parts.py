"""What each part of a sync update costs, interleaved in one process: the figures behind the defaults.

Times, in ms (medians of 20 interleaved slices, 2 threads): the weight copy into the acting
models, an inference of 16 observations on the fp32 NCHW acting copy, on the bf16 one
(``network.make_acting_model``), on the channels-last learning model and on v0.1's NCHW
model, and the learner's training pass (``ActorLearner.learn``: returns, loss, backward,
RMSProp on 80 observations of random frames) in bf16 channels-last and in v0.1's fp32 NCHW.

    python bench/parts.py [--threads 2] [--slices 20]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from rollouts import random_rollout

from agents import network
from agents.config import LearnerConfig
from agents.learner import ActorLearner, make_optimizer
from envs.config import make_config
from envs.observe import observation_shape


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--slices", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    game = make_config("two-agent")
    bf16, fp32 = LearnerConfig(precision="bf16"), LearnerConfig(precision="fp32")
    shape = observation_shape(game)
    learn, act = network.make_model(game, channels_last=True), network.make_acting_model(game, torch.float32)
    act_bf16 = network.make_acting_model(game, torch.bfloat16)
    base = network.make_model(game, channels_last=False)
    learn_opt, base_opt = make_optimizer(learn.parameters(), bf16), make_optimizer(base.parameters(), fp32)
    cpu = torch.device("cpu")
    learner, base_learner = ActorLearner(game, bf16, 16, 0, cpu), ActorLearner(game, fp32, 16, 0, cpu)
    infer = torch.randint(0, 256, (16, *shape), dtype=torch.uint8)
    rollout, bootstrap = random_rollout(game, bf16, 16), torch.zeros(16)  # 5 steps of 16 games: 80 observations

    def train(actor: ActorLearner, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> None:
        actor.learn(model, optimizer, 0, rollout, lambda: bootstrap)

    parts: dict[str, tuple[Callable[[], object], int]] = {
        "weight copy into the acting model": (lambda: act.load_state_dict(learn.state_dict()), 10),
        "weight copy into the bf16 acting model": (lambda: act_bf16.load_state_dict(learn.state_dict()), 10),
        "inference of 16, NCHW acting copy": (lambda: act(infer), 10),
        "inference of 16, bf16 acting copy": (lambda: act_bf16(infer), 10),
        "inference of 16, channels-last model": (lambda: learn(infer), 10),
        "inference of 16, v0.1 (NCHW fp32)": (lambda: base(infer), 10),
        "training pass, bf16 channels-last": (lambda: train(learner, learn, learn_opt), 3),
        "training pass, v0.1 (fp32 NCHW)": (lambda: train(base_learner, base, base_opt), 3),
    }
    times: dict[str, list[float]] = {name: [] for name in parts}
    for _ in range(args.slices):
        for name, (fn, n) in parts.items():
            with torch.no_grad() if "training" not in name else torch.enable_grad():
                started = time.perf_counter()
                for _ in range(n):
                    fn()
                times[name].append((time.perf_counter() - started) / n * 1000)
    for name, values in times.items():
        print(f"{name:40s} {statistics.median(values):7.2f} ms")


if __name__ == "__main__":
    main()
