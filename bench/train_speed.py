"""Training speed: the fp32 baseline path against the new defaults, side by side, quiet and busy.

Each measurement is a fresh child process (threads and the OpenMP wait policy are fixed
when torch loads), timing two things for ``--updates`` sync updates:

* the network's **ceiling**: the network alone doing what one sync update needs, on random
  frames (T_max + 1 batched inferences of ``num_envs`` observations by the trainer's acting
  model, then the learner's training pass, ``ActorLearner.learn``: returns, loss, backward and
  RMSProp on the T_max x num_envs batch; pipelined, the inferences on one thread while the
  training pass runs on the other);
* **end-to-end sync training**: the same trainer's updates with the games, rollout and bookkeeping.

Each configuration is a ``SyncTrainer`` built with its learning model's layout and its acting
model (the trainer's public ``model`` and ``acting`` arguments); nothing in it is patched.

**PPO** (``--algo ppo``) is timed beside them with the new defaults and PPO's own settings (8 games x
T_max 128, 4 epochs x 4 minibatches): its steps/s count environment steps, as A3C's do.

The **baseline** is v0.1's path: fp32, NCHW, one torch thread per core, OpenMP's default
(active) wait policy, play then learn. The **new defaults** are what ``vmap train`` does now. Rounds alternate
baseline and new (shared machines are noisy) and the medians are compared; ``--busy`` repeats
the rounds with one CPU-bound process beside them. The last two lines are
``speedup over the fp32 baseline: X`` (end-to-end sync, new over baseline) and
``train/ceiling ratio: R`` (new end to end over the new ceiling), then ``PPO over A3C`` (sync training);
``--memory`` adds ``--memory lstm`` rows and their ratios to A3C played then learned and to PPO;
``--channels`` adds the other communication channels (no map, ``separate``, ``vector``) with their
ratios to the defaults' ``holder``.

    python bench/train_speed.py [--rounds 3] [--updates 60] [--async] [--busy] [--memory] [--channels]
                                [--variants | --variant NAME]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = "--child"
BASELINE = {
    "precision": "fp32",
    "channels_last": False,
    "acting_copy": False,
    "threads": 0,
    "omp_wait": None,
    "gomp_spin": None,
    "pipeline": "off",
    "learner": "a2c",
    "memory": "none",
    "comm_map": "holder",
}
"""v0.1: fp32, NCHW, acting with the learning model, a thread per core, OpenMP's default wait policy, play then
learn. ``acting_copy``: False acts with the learning model itself, True with the run's acting copy (its precision's,
``network.make_acting_model``), "fp32" with an fp32 NCHW copy whatever the precision (the defaults until 2026-12-16)."""


def variant(**changes: object) -> dict:
    return {**BASELINE, "precision": "bf16", "channels_last": True, "acting_copy": True, **changes}


VARIANTS = {  # --variants: what the defaults were chosen from
    "the defaults, play then learn": {**variant(precision="auto", omp_wait="PASSIVE")},
    "the defaults, pipelined, active wait": variant(precision="auto", pipeline="auto"),
    "the defaults, fp32 NCHW acting copy": variant(
        precision="auto", pipeline="auto", omp_wait="PASSIVE", acting_copy="fp32"
    ),
    "fp32, channels-last, acting copy": variant(precision="fp32"),
    "bf16 NCHW, no acting copy": variant(channels_last=False, acting_copy=False),
    "bf16 channels-last, no acting copy": variant(acting_copy=False),
    "bf16 channels-last, acting copy": variant(),
    "the same, 1 thread": variant(threads=1),
    "the same, OpenMP passive wait": variant(omp_wait="PASSIVE"),
    "the same, spin 10,000 then sleep": variant(gomp_spin="10000"),
    "the same, spin 100,000 then sleep": variant(gomp_spin="100000"),
}


def new_defaults() -> dict:
    """What ``vmap train`` uses now: auto precision, channels-last, its own thread and wait-policy defaults."""
    from vmap_cli.cli import entry

    return {**variant(precision="auto", pipeline="auto"), "omp_wait": entry.OMP_WAIT_POLICY}


def ppo_defaults() -> dict:
    """The new defaults with PPO's update (agents/ppo.py; CleanRL's settings: 8 games x 128 steps, 4 x 4 batches)."""
    return {**new_defaults(), "learner": "ppo"}


def memory_rows() -> dict[str, dict]:
    """--memory lstm beside what it is compared with: a recurrent run plays, then learns, as a sweep's runs all do."""
    played_then_learned = {**new_defaults(), "pipeline": "off"}
    return {
        "A3C, play then learn": played_then_learned,
        "A3C + LSTM": {**played_then_learned, "memory": "lstm"},
        "PPO + LSTM": {**ppo_defaults(), "memory": "lstm"},
    }


CHANNELS = {"A3C, no map": "none", "VMA3C, separate": "separate", "VMA3C, vector": "vector"}
"""--channels: each channel's row name and ``comm_map``, the defaults' learner and settings otherwise."""


def channel_rows() -> dict[str, dict]:
    """The defaults with each other channel in place of the holder map, compared with the defaults' row."""
    return {name: {**new_defaults(), "comm_map": comm_map} for name, comm_map in CHANNELS.items()}


# The child: one configuration, timing slices on request -----------------------------------------


def child(settings: dict) -> None:
    """Build the trainer once, then time what stdin asks for: ``ceiling N``, ``train N``, ``async N``."""
    import torch
    from rollouts import random_rollout

    from agents import network
    from agents.config import PPO_DEFAULTS, LearnerConfig
    from agents.learner import state_value
    from agents.pipeline import THREADS
    from agents.precision import resolve_threads
    from agents.runners import make_trainer
    from agents.sync import SyncTrainer
    from envs.config import make_config

    torch.set_num_threads(resolve_threads(settings["threads"]))
    game = make_config("two-agent", comm_map=settings["comm_map"])
    learner = PPO_DEFAULTS if settings["learner"] == "ppo" else {}
    memory = settings["memory"]
    cfg = LearnerConfig(
        **learner, total_steps=10**9, precision=settings["precision"], pipeline=settings["pipeline"], memory=memory
    )
    model = network.make_model(game, channels_last=settings["channels_last"], memory=memory)
    if settings["acting_copy"] == "fp32":
        acting = network.make_acting_model(game, torch.float32)  # whatever the run's precision
    else:
        acting = None if settings["acting_copy"] else model  # the run's acting copy, or the learning model itself
    trainer = SyncTrainer(game, cfg, model=model, acting=acting)
    actor, learn, act = trainer.actor, trainer.model, trainer.actor.acting
    pipelined = trainer.pipeline is not None

    # The ceiling's rollout is not the trainer's (that one holds the games' rollout). Where the acting
    # model's input is the training pass's too, the real path converts each step's frames once, while
    # acting (ActorLearner.training_inputs): here the acting side converts into that buffer and the
    # training pass reads a copy converted once, so that the two threads never share one.
    spare = random_rollout(game, cfg, cfg.num_envs)
    spare.initial_memory = model.initial_state(cfg.num_envs)
    infer, bootstrap = spare.obs[0], torch.zeros(cfg.num_envs)
    inputs = actor.training_inputs(act, spare, learn)
    if inputs is not None:
        spare.prepared = learn.prepare(spare.obs.flatten(0, 1), inputs.dtype)

    @torch.no_grad()
    def acting_side() -> None:
        """T_max batched predictions, then the bootstrap V(s_T)'s."""
        state = spare.initial_memory
        for t in range(cfg.t_max):
            _, _, state = act.step(infer if inputs is None else act.prepare(infer, inputs.dtype, out=inputs[t]), state)
        state_value(act, infer, state)

    def learning_side() -> None:
        actor.learn(learn, trainer.optimizer, 0, spare, lambda: bootstrap)

    player = ThreadPoolExecutor(1, initializer=torch.set_num_threads, initargs=(THREADS,)) if pipelined else None

    def ceiling(n: int) -> float:
        """The network's share of n updates: acting then learning, or (pipelined) both at once, a thread each."""
        threads = torch.get_num_threads()
        if player is not None:
            torch.set_num_threads(THREADS)
        started = time.perf_counter()
        for _ in range(n):
            if act is not learn:
                act.load_state_dict(learn.state_dict())
            if player is not None:
                playing = player.submit(acting_side)
                learning_side()
                playing.result()
            else:
                acting_side()
                learning_side()
        rate = n * cfg.steps_per_update / (time.perf_counter() - started)
        torch.set_num_threads(threads)
        return rate

    def train(n: int) -> float:
        started, before = time.perf_counter(), trainer.step
        trainer.train(trainer.step + n * cfg.steps_per_update)
        return (trainer.step - before) / (time.perf_counter() - started)

    def run_async(n: int) -> float:
        runner = make_trainer(game, cfg.replace(mode="async"))
        try:
            runner.train(cfg.steps_per_update * 4)  # start-up and warm-up, not timed
            started, before = time.perf_counter(), runner.step
            runner.train(before + n * cfg.steps_per_update)
            return (runner.step - before) / (time.perf_counter() - started)
        finally:
            runner.close()

    ceiling(3), train(3)  # warm-up: oneDNN picks its kernels on the first calls
    jobs = {"ceiling": ceiling, "train": train, "async": run_async}
    info = {"threads": torch.get_num_threads(), "precision": actor.precision, "pipelined": pipelined}
    print(json.dumps(info), flush=True)
    for line in sys.stdin:
        what, n = line.split()
        print(json.dumps({"rate": jobs[what](int(n))}), flush=True)


# The parent: slices of every configuration, interleaved -------------------------------------------
class Child:
    """One configuration's process (its threads and OpenMP wait policy fixed at its start)."""

    def __init__(self, settings: dict) -> None:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for name in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "VMAP_THREADS"):
            env.pop(name, None)
        if settings["omp_wait"] is not None:
            env["OMP_WAIT_POLICY"] = settings["omp_wait"]
        if settings["gomp_spin"] is not None:
            env["GOMP_SPINCOUNT"] = settings["gomp_spin"]
        args = [sys.executable, __file__, CHILD, json.dumps(settings)]
        self.proc = subprocess.Popen(args, env=env, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.info = json.loads(self.proc.stdout.readline())

    def time(self, what: str, updates: int) -> float:
        self.proc.stdin.write(f"{what} {updates}\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())["rate"]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def slices(children: dict[str, Child], count: int, updates: int, label: str) -> dict[str, dict[str, float]]:
    """``count`` rounds; in each, every configuration's ceiling then its training, one short slice each."""
    rates: dict[str, dict[str, list[float]]] = {name: {"ceiling": [], "train": []} for name in children}
    for _ in range(count):
        for name, proc in children.items():
            for what in ("ceiling", "train"):
                rates[name][what].append(proc.time(what, updates))
    medians = {name: {k: statistics.median(v) for k, v in r.items()} for name, r in rates.items()}
    for name, m in medians.items():
        info = children[name].info
        print(
            f"{label:6s} {name:34s} ceiling {m['ceiling']:6.0f}  sync training {m['train']:6.0f} steps/s "
            f"({info['precision']}, {info['threads']} threads{', pipelined' if info['pipelined'] else ''}; "
            f"medians of {count})",
            flush=True,
        )
    return medians


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15, help="interleaved slices per configuration")
    parser.add_argument("--updates", type=int, default=10, help="updates per slice")
    parser.add_argument("--async", dest="run_async", action="store_true", help="also time async mode")
    parser.add_argument("--busy", action="store_true", help="also measure beside one CPU-bound process")
    parser.add_argument("--variants", action="store_true", help="also time the variants the defaults beat")
    parser.add_argument("--variant", action="append", default=[], choices=VARIANTS, help="also time this one")
    parser.add_argument("--memory", action="store_true", help="also time --memory lstm with A3C and PPO")
    parser.add_argument("--channels", action="store_true", help="also time the other channels: none, separate, vector")
    args = parser.parse_args()
    named = {"fp32 baseline": BASELINE, "new defaults": new_defaults(), "PPO, new defaults": ppo_defaults()}
    if args.memory:
        named.update(memory_rows())
    if args.channels:
        named.update(channel_rows())
    named.update({name: settings for name, settings in VARIANTS.items() if args.variants or name in args.variant})
    print(
        f"two-agent pixels (the holder map unless named), A3C 16 games x T_max 5; {os.cpu_count()} cores; "
        f"slices of {args.updates} updates"
    )
    children = {name: Child(settings) for name, settings in named.items()}
    try:
        quiet = slices(children, args.rounds, args.updates, "quiet")
        if args.run_async:
            rate = children["new defaults"].time("async", args.updates * args.rounds)
            print(f"async training, new defaults (2 workers): {rate:6.0f} steps/s")
        if args.busy:
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                busy = slices(children, args.rounds, args.updates, "busy")
            finally:
                hog.kill()
            for name, m in busy.items():
                kept = m["train"] / quiet[name]["train"]
                print(f"beside a CPU hog, {name}: sync training {m['train']:6.0f} steps/s = {kept:.2f} of quiet")
    finally:
        for proc in children.values():
            proc.close()
    base, new = quiet["fp32 baseline"], quiet["new defaults"]
    print(f"speedup over the fp32 baseline: {new['train'] / base['train']:.2f}")
    print(f"train/ceiling ratio: {new['train'] / new['ceiling']:.3f}")
    print(f"PPO over A3C, sync training steps/s: {quiet['PPO, new defaults']['train'] / new['train']:.2f}")
    if args.memory:
        lstm = quiet["A3C + LSTM"]["train"] / quiet["A3C, play then learn"]["train"]
        print(f"A3C + LSTM over A3C (both play then learn), sync training steps/s: {lstm:.2f}")
        ppo = quiet["PPO, new defaults"]["train"]
        print(f"PPO + LSTM over PPO, sync training steps/s: {quiet['PPO + LSTM']['train'] / ppo:.2f}")
    for name in CHANNELS if args.channels else ():
        print(f"{name} over the holder map, sync training steps/s: {quiet[name]['train'] / new['train']:.2f}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == CHILD:
        child(json.loads(sys.argv[2]))
    else:
        main()
