"""Could acting and learning overlap? Sync updates played one after the other against pipelined.

The sync runner plays T_max steps of its games, then learns from them: the two halves take
turns on the cores. Pipelined, a Python thread plays the next rollout (one torch thread)
while the main thread learns from the previous one (one torch thread), so the policy that
acts is one update old (GA3C's trainers and predictors lag the same way). This probe times
both on the real ActorLearner, interleaved in one process, before any of it enters the
trainer:

    python bench/overlap.py [--updates 40] [--rounds 5]

The last line is ``pipelined over sequential: X`` (updates per second, medians of the rounds).
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # what `vmap` sets before torch loads

import torch  # noqa: E402

from agents.config import LearnerConfig  # noqa: E402
from agents.learner import ActorLearner, apply_gradients, make_optimizer  # noqa: E402
from agents.loss import a3c_loss, n_step_returns  # noqa: E402
from agents.network import make_model  # noqa: E402
from agents.precision import autocast  # noqa: E402
from agents.rollout import Rollout  # noqa: E402
from envs.config import make_config  # noqa: E402
from envs.observe import observation_shape  # noqa: E402


def learn(model, optimizer, cfg, rollout: Rollout, last_obs: torch.Tensor) -> None:
    """The loss and one RMSProp step on a finished rollout (ActorLearner.loss, on given buffers)."""
    with torch.no_grad(), autocast("bf16", torch.device("cpu")):
        last_value = model(last_obs)[1].float()
    returns = n_step_returns(rollout.rewards, rollout.ended, rollout.bootstrap, last_value, cfg.gamma).flatten()
    obs, actions = rollout.flat()
    with autocast("bf16", torch.device("cpu")):
        logits, values = model(obs)
    loss, _ = a3c_loss(logits.float(), values.float(), actions, returns, cfg.value_alpha, cfg.entropy_beta)
    apply_gradients(model, optimizer, loss, cfg)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    game, cfg = make_config("two-agent"), LearnerConfig(precision="bf16")
    device = torch.device("cpu")
    model = make_model(game)
    optimizer = make_optimizer(model.parameters(), cfg)
    actor = ActorLearner(game, cfg, cfg.num_envs, 1, device)
    spare = Rollout(cfg.t_max, cfg.num_envs, observation_shape(game), game.n_robots, device)

    def sequential() -> None:
        torch.set_num_threads(2)
        for _ in range(args.updates):
            actor.update(model, optimizer, 0)

    def pipelined() -> None:
        torch.set_num_threads(1)
        actor.acting.load_state_dict(model.state_dict())
        actor.collect(actor.acting)
        for _ in range(args.updates):
            done, last_obs = actor.rollout, actor.obs_tensor().clone()
            actor.rollout = spare_box[0]
            player = threading.Thread(target=lambda: (torch.set_num_threads(1), actor.collect(actor.acting)))
            player.start()
            learn(model, optimizer, cfg, done, last_obs)
            player.join()
            spare_box[0] = done
            actor.acting.load_state_dict(model.state_dict())

    spare_box = [spare]
    times: dict[str, list[float]] = {"sequential, 2 threads": [], "pipelined, 1 + 1 threads": []}
    for _ in range(args.rounds):
        for name, fn in zip(times, (sequential, pipelined), strict=True):
            started = time.perf_counter()
            fn()
            times[name].append(args.updates * cfg.steps_per_update / (time.perf_counter() - started))
    for name, values in times.items():
        print(f"{name:28s} {statistics.median(values):7.0f} steps/s  (rounds: {', '.join(f'{v:.0f}' for v in values)})")
    ratio = statistics.median(times["pipelined, 1 + 1 threads"]) / statistics.median(times["sequential, 2 threads"])
    print(f"pipelined over sequential: {ratio:.2f}")


if __name__ == "__main__":
    main()
