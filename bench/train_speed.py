"""Training speed: the network's ceiling against end-to-end sync (and async) training.

The ceiling is the network alone doing what one sync update needs, on random frames:
T_max batched inferences of ``num_envs`` observations (plus the bootstrap one), then a
forward, backward and RMSProp step on the T_max * num_envs batch. End-to-end sync
training adds the games, the rollout storage and the bookkeeping. Both are timed in
alternating rounds of the same run (shared machines are noisy) and the medians compared;
the last line is ``train/ceiling ratio: R``.

    python bench/train_speed.py [--preset two-agent] [--comm-map holder] [--rounds 5] [--async]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from agents.config import LearnerConfig
from agents.learner import apply_gradients, make_optimizer
from agents.loss import a3c_loss
from agents.network import make_model
from agents.sync import SyncTrainer
from envs.config import make_config
from envs.observe import observation_shape


def ceiling_round(game, cfg: LearnerConfig, updates: int) -> float:
    """Steps per second of the network alone, for ``updates`` sync updates' worth of work."""
    model = make_model(game)
    optimizer = make_optimizer(model.parameters(), cfg)
    shape = observation_shape(game)
    infer = torch.randint(0, 256, (cfg.num_envs, *shape), dtype=torch.uint8)
    batch = torch.randint(0, 256, (cfg.steps_per_update, *shape), dtype=torch.uint8)
    actions = torch.randint(0, 5, (cfg.steps_per_update, game.n_robots))
    returns = torch.randn(cfg.steps_per_update)
    started = time.perf_counter()
    for _ in range(updates):
        with torch.no_grad():
            for _ in range(cfg.t_max + 1):
                model(infer)
        logits, values = model(batch)
        loss, _ = a3c_loss(logits, values, actions, returns, cfg.value_alpha, cfg.entropy_beta)
        apply_gradients(model, optimizer, loss, cfg)
    return updates * cfg.steps_per_update / (time.perf_counter() - started)


def train_round(trainer: SyncTrainer, updates: int) -> float:
    started, before = time.perf_counter(), trainer.step
    trainer.train(trainer.step + updates * trainer.cfg.steps_per_update)
    return (trainer.step - before) / (time.perf_counter() - started)


def async_rate(game, cfg: LearnerConfig, steps: int) -> float:
    from agents.async_ import AsyncTrainer

    trainer = AsyncTrainer(game, cfg.replace(mode="async"))
    try:
        trainer.train(cfg.steps_per_update * 4)  # start-up and warm-up, not timed
        started, before = time.perf_counter(), trainer.step
        trainer.train(before + steps)
        return (trainer.step - before) / (time.perf_counter() - started)
    finally:
        trainer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="two-agent")
    parser.add_argument("--comm-map", default="holder")
    parser.add_argument("--observation", default="pixels")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=60, help="updates per timed round")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--async", dest="run_async", action="store_true", help="also time async mode")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    game = make_config(args.preset, comm_map=args.comm_map, observation=args.observation)
    cfg = LearnerConfig(total_steps=10**9)
    trainer = SyncTrainer(game, cfg)
    train_round(trainer, 5)  # warm-up
    ceiling_round(game, cfg, 5)
    ceilings, trains = [], []
    for r in range(args.rounds):
        ceilings.append(ceiling_round(game, cfg, args.updates))
        trains.append(train_round(trainer, args.updates))
        print(f"round {r + 1}: ceiling {ceilings[-1]:7.0f} steps/s   sync training {trains[-1]:7.0f} steps/s")
    ceiling, train = statistics.median(ceilings), statistics.median(trains)
    print(
        f"{args.preset} {args.comm_map} {args.observation}, {args.threads} threads, batch "
        f"{cfg.num_envs} games x T_max {cfg.t_max}"
    )
    print(f"network ceiling (median): {ceiling:8.0f} steps/s")
    print(f"sync training   (median): {train:8.0f} steps/s")
    if args.run_async:
        rate = async_rate(game, cfg, args.updates * args.rounds * cfg.steps_per_update)
        print(f"async training ({cfg.workers} workers): {rate:8.0f} steps/s")
    print(f"train/ceiling ratio: {train / ceiling:.3f}")


if __name__ == "__main__":
    main()
