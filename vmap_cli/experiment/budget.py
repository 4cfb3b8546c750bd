"""What a run or an evaluation will hold in memory, checked against this machine before anything starts.

Every size a user gives (games, rollout length, frame size and stack, evaluation steps) ends
in arrays of frames and in the network's first dense layer; a typo there (``--num-envs 1e8``,
``--eval-steps 1000000000000``) would allocate hundreds of GiB and die with a MemoryError
minutes later. The estimates below are upper bounds of the real use, within a small factor;
a run may use at most :data:`MEMORY_SHARE` of the memory available now.
"""

from __future__ import annotations

import math

import psutil

from envs.config import GameConfig
from envs.observe import observation_shape
from envs.validation import ConfigError
from vmap_cli.store.config import Config

MEMORY_SHARE = 0.5
FLOAT = 4
FRAME_COPIES = 4
"""Per game: the frame stack, the new frame, the rendered mosaic and the copy handed out."""


def _conv_side(size: int) -> int:
    return max(1, ((size - 8) // 4 + 1 - 4) // 2 + 1)


def observation_bytes(game: GameConfig) -> int:
    return math.prod(observation_shape(game))


def model_bytes(game: GameConfig) -> int:
    """The dense layer dominates: (views x 32 x side^2) x 256 weights, kept with gradient and RMSProp state."""
    shape = observation_shape(game)
    views = shape[0] if game.observation == "pixels" and len(shape) == 4 else 1
    if game.observation == "grid":
        inputs = 64 * shape[-2] * shape[-1]
    else:
        inputs = views * 32 * _conv_side(shape[-1]) ** 2
    return inputs * 256 * FLOAT * 4


def games_bytes(game: GameConfig, games: int) -> int:
    return games * observation_bytes(game) * FRAME_COPIES


def training_bytes(config: Config) -> int:
    """Games, the rollout (uint8 and the float batch the network sees, with activations) and the model."""
    game, learner = config.game, config.learner
    batch = learner.t_max * learner.num_envs * observation_bytes(game)
    return games_bytes(game, learner.num_envs) + batch * (1 + 3 * FLOAT) + model_bytes(game)


def evaluation_bytes(game: GameConfig, steps: int) -> int:
    """An evaluation plays ``steps // max_steps`` games side by side, one batched prediction a step."""
    games = max(1, steps // game.max_steps)
    return games_bytes(game, games) + games * observation_bytes(game) * 2 * FLOAT + model_bytes(game)


def check_memory(what: str, needed: int, sizes: str, copies: int = 1) -> None:
    """Refuse ``needed`` bytes (times ``copies`` runs side by side) beyond this machine's share."""
    available = psutil.virtual_memory().available
    if needed * copies > MEMORY_SHARE * available:
        gib = 1 << 30
        times = f" x {copies} runs side by side" if copies > 1 else ""
        raise ConfigError(
            f"invalid {sizes}: {what} would need about {needed * copies / gib:,.1f} GiB of memory{times}, "
            f"and {available / gib:,.1f} GiB is free here (a run may take {MEMORY_SHARE:.0%})"
        )


def check_run(config: Config, copies: int = 1) -> None:
    """A training run: its games and batches, and each of its evaluations."""
    sizes = "--num-envs, --t-max, --frame-size or --frame-stack"
    check_memory("training", training_bytes(config), sizes, copies)
    check_memory("each evaluation", evaluation_bytes(config.game, config.run.eval_steps), "--eval-steps", copies)
