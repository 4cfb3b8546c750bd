"""Shared test helpers: engines with hand-built states, the action codes, a run log's resume steps, and results."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from mcap.records import Metadata
from mcap.stream_reader import StreamReader

from agents.config import LearnerConfig
from agents.evaluate import evaluate, model_policy, random_policy, scripted_policy
from agents.network import ActorCritic
from agents.sync import SyncTrainer
from envs.config import GameConfig, make_config
from envs.engine import ACT, DOWN, LEFT, RIGHT, UP, MilkFactoryEngine
from vmap_cli.analysis.stats import FINAL_LAST
from vmap_cli.store.config import resolve
from vmap_cli.store.results import RunResult

__all__ = [
    "ACT",
    "DOWN",
    "LEFT",
    "RIGHT",
    "UP",
    "assert_same_tree",
    "GRID_CEILING",
    "grid_result",
    "learn_tiny_game",
    "make_engine",
    "play_step_by_step",
    "positions",
    "resume_steps",
    "set_state",
    "step",
]


def make_engine(preset: str | None = "two-agent", num_games: int = 1, **overrides) -> MilkFactoryEngine:
    """A seeded, reset engine; ``error_rate`` is 0 unless asked, so a hand-built state stays put."""
    overrides.setdefault("error_rate", 0.0)
    engine = MilkFactoryEngine(make_config(preset, **overrides), num_games=num_games)
    for game in range(num_games):
        engine.seed_game(game, np.random.default_rng(game))
        engine.reset_game(game)
    return engine


def set_state(
    engine: MilkFactoryEngine,
    pos,
    carrying=None,
    failed=None,
    bottles=None,
    t: int = 0,
    game: int = 0,
) -> None:
    """Overwrite one game's state (positions as (row, col) per robot, in robot order)."""
    c = engine.config
    engine.pos[game] = np.asarray(pos, dtype=np.int64).reshape(c.n_robots, 2)
    engine.carrying[game] = False if carrying is None else np.asarray(carrying, dtype=bool)
    engine.failed[game] = False if failed is None else np.asarray(failed, dtype=bool)
    if bottles is not None:
        engine.bottles[game] = np.asarray(bottles, dtype=np.int64)
    engine.t[game] = t


def step(engine: MilkFactoryEngine, *actions: int):
    """Step a one-game engine with one action per robot; return (rewards (N,), truncated)."""
    rewards, truncated = engine.step(np.array([actions], dtype=np.int64))
    return rewards[0], bool(truncated[0])


def positions(engine: MilkFactoryEngine, game: int = 0) -> list[tuple[int, int]]:
    return [tuple(int(v) for v in p) for p in engine.pos[game]]


def assert_same_tree(a, b, where: str = "") -> None:
    """Bit-identical nested dicts / lists of arrays, tensors and scalars (tuples and lists alike)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (where, set(a) ^ set(b))
        for k in a:
            assert_same_tree(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_tree(x, y, f"{where}/{i}")
    elif isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b), where
    else:
        assert a == b, where


def resume_steps(run_dir: Path) -> dict[str, str | None]:
    """Segment file -> the ``resume_step`` of its ``vmap.segment`` metadata (streamed: a killed file has no summary)."""
    out = {}
    for path in sorted(run_dir.glob("log*.mcap")):
        with open(path, "rb") as stream:
            records = StreamReader(stream).records
            meta = next(r for r in records if isinstance(r, Metadata) and r.name == "vmap.segment")
        out[path.name] = meta.metadata.get("resume_step")
    return out


TINY = make_config(
    None,
    width=3,
    height=3,
    n_pickup=1,
    n_mechanic=0,
    n_bottles=1,
    boxes=((2, 1),),
    error_rate=0.0,
    max_steps=50,
    observation="grid",
    comm_map="holder",
)
"""One pick-up robot, one bottle, one box on a 3x3 grid, 50-step episodes, symbolic observations."""


def learn_tiny_game(game: GameConfig, cfg: LearnerConfig, label: str) -> tuple[float, float, float]:
    """Train ``cfg`` for its budget on a tiny ``game``: (learned, scripted, random) means over 2,000 steps.

    The learning tests of every learner, memory and view share it; each asserts its own bar.
    """
    steps = 2000
    ceiling = evaluate(game, scripted_policy, steps=steps).mean
    chance = evaluate(game, lambda env: random_policy(env, 0), steps=steps).mean
    trainer = SyncTrainer(game, cfg)
    started = time.perf_counter()
    trainer.train(cfg.total_steps)
    seconds = time.perf_counter() - started
    learned = evaluate(game, lambda env: model_policy(trainer.model, trainer.device, False, 0), steps=steps).mean
    trainer.close()
    print(f"tiny game, {label}: scripted {ceiling}, random {chance}, learned {learned} in {seconds:.1f} s")
    return learned, ceiling, chance


GRID_CEILING = {"two-agent": 500.0, "four-agent": 1000.0, "six-agent": 1500.0}
"""Round ceilings for :func:`grid_result`: a fraction of one is exact."""


def grid_result(preset: str, algo: str, seed: int, fraction: float, reach_at: int | None, **settings) -> RunResult:
    """A finished grid run, fp32 at ER 0.05, whose curve jumps to 95 % of the ceiling (or ``fraction`` of it, if
    higher) at ``reach_at`` (never: None) and ends at ``fraction`` of it over the last evaluations (below 0.9: a
    seed that never reached 90 % does not at the end either). Each robot gets an equal share of the mean, but a
    ``stuck`` run's first pick-up robot, which ends at 10 an episode.
    ``settings``: ``steps``, ``checkpoints``, ``radius``, ``map_all``, ``stuck``, ``wall_s``."""
    steps, checkpoints = settings.get("steps", 1_000_000), settings.get("checkpoints", 40)
    game = {"error_rate": 0.05, "observation": "grid", "map_all": settings.get("map_all", False)}
    if "radius" in settings:
        game["observation_radius"] = settings["radius"]
    learner = {"precision": "fp32", "total_steps": steps, "checkpoints": checkpoints}
    config = resolve(cli_values={"run": {"preset": preset, "algo": algo}, "game": game, "learner": learner})
    agents = config.game.agent_names
    ceiling = GRID_CEILING[preset]
    every = steps // checkpoints
    evaluations = []
    for step in range(every, steps + 1, every):
        reached = reach_at is not None and step >= reach_at
        mean = max(fraction, 0.95) * ceiling if reached else 0.5 * ceiling
        if step > steps - FINAL_LAST * every:
            mean = fraction * ceiling
        robots = [mean / len(agents)] * len(agents)
        if settings.get("stuck"):
            robots = [10.0, *((mean - 10.0) / (len(agents) - 1) for _ in agents[1:])]
        evaluations.append({"step": step, "mean": mean, "agent_means": robots})
    row = {"id": f"{preset}-{algo}-s{seed}-{steps}-{checkpoints}-{settings}", "seed": seed, "preset": preset}
    row |= {"algo": algo, "agents": " ".join(agents), "machine": "amd-epyc-avx2", "error_rate": 0.05}
    row |= {"total_steps": steps, "ceiling_mean": ceiling, "random_mean": 10.0, "steps": steps, "status": "finished"}
    row |= {"wall_s": settings.get("wall_s", 3600.0)}
    return RunResult(row=row, config=config, evaluations=evaluations)


def play_step_by_step(
    model: ActorCritic, obs: torch.Tensor, state: torch.Tensor, ended: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``model.step`` over (T, B, ...) frames, the state zeroed after a step where a game's episode ended (by hand,
    not with the network's own ``forget``): the outputs (T*B, N, 5) and (T*B,), and the last state."""
    stepped = []
    for t in range(obs.shape[0]):
        logits, values, state = model.step(obs[t], state)
        stepped.append((logits, values))
        done = ended[t].view(1, -1, *[1] * (state.dim() - 2))
        state = torch.where(done, torch.zeros_like(state), state)
    return torch.cat([lg for lg, _ in stepped]), torch.cat([v for _, v in stepped]), state
