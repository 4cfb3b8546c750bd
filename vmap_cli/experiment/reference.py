"""The reference policies under a run's protocol: the scripted ceiling and the random floor.

Both are played the same way, with the run's evaluation budget and seed 0, so a run's
numbers and its two reference lines are comparable; the random level is cached per game.
"""

from __future__ import annotations

from typing import Any

from agents.evaluate import evaluate, random_policy, scripted_policy
from envs.config import GameConfig
from vmap_cli.store.config import Config
from vmap_cli.store.logformat import plain

_RANDOM_CACHE: dict[tuple[str, int], float] = {}


def random_mean(game: GameConfig, steps: int) -> float:
    """The uniform random policy's mean under the evaluation protocol (seeded: the same everywhere)."""
    key = (repr(game), steps)
    if key not in _RANDOM_CACHE:
        _RANDOM_CACHE[key] = evaluate(game, lambda env: random_policy(env, 0), steps=steps, seed=0).mean
    return _RANDOM_CACHE[key]


def scripted_ceiling(config: Config) -> dict[str, Any]:
    """The scripted policy's evaluation under the run's protocol: the line the plots draw."""
    ceiling = evaluate(config.game, scripted_policy, steps=config.run.eval_steps, seed=0)
    return plain({"mean": ceiling.mean, "stderr": ceiling.stderr})
