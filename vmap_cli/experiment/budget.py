"""What a run or an evaluation will hold in memory, checked against this machine before anything starts.

Every size a user gives (games, rollout length, frame size and stack, evaluation steps) ends
in arrays of frames and in the network's first dense layer; a typo there (``--num-envs 1e8``,
``--eval-steps 1000000000000``) would allocate hundreds of GiB and die with a MemoryError
minutes later. The estimates below are upper bounds of the real use, within a small factor;
a run may use at most :data:`MEMORY_SHARE` of the memory available now.
"""

from __future__ import annotations

import math
import sys
from functools import cache

import psutil

from envs.config import GameConfig
from envs.observe import observation_shape
from envs.validation import ConfigError
from vmap_cli.store.config import Config

MEMORY_SHARE = 0.5
FLOAT = 4
FRAME_COPIES = 4
"""Per game: the frame stack, the new frame, the rendered mosaic and the copy handed out."""
RUNTIME_BYTES = 256 << 20
"""torch's own memory once a network has run forward and backward (its allocator, oneDNN's kernels and
caches): 130-175 MiB of a short run's peak on the AMD EPYC, whatever the preset, beside the arrays below."""
GAME_LOOPS_BYTES = 256 << 20
"""numba and LLVM, which the game's compiled loops bring in at its first step (:mod:`envs.compiled`): 142 MiB
to import numba, 165 MiB with the loops loaded from numba's cache and 210 MiB while compiling them (a fresh
install), ten-agent on the AMD EPYC; any game that steps pays it, a scripted policy's too."""
WEIGHT_COPIES = 5
"""The learning model, its gradients, two optimiser statistics (Adam's; RMSProp keeps one) and the acting copy."""


@cache
def network_floats(game: GameConfig, memory: str) -> tuple[int, int]:
    """(weights, floats of one observation's activations) of the run's real network, every layer's output summed.

    Counted on torch's meta device, which allocates nothing: a typo's network of 100 GiB costs nothing to count,
    and the count follows whatever the network is (separate towers, a window a robot, an LSTM). A network whose
    sizes do not fit torch's 64-bit sizes at all (``--frame-size 1000000000000``) counts as :data:`sys.maxsize`
    of each, more than any machine holds. torch is imported here, not above, so that a sweep's ``--status``
    does not load it.
    """
    import torch

    from agents.network import make_model

    floats = 0

    def count(module: torch.nn.Module, inputs: object, output: object) -> None:
        nonlocal floats
        outputs = output if isinstance(output, tuple) else (output,)
        floats += sum(o.numel() for o in outputs if isinstance(o, torch.Tensor))

    try:
        with torch.device("meta"):
            model = make_model(game, channels_last=False, memory=memory)
            for module in model.modules():
                if not list(module.children()):
                    module.register_forward_hook(count)
            obs = model.prepare(torch.zeros((1, *observation_shape(game)), dtype=torch.uint8))
            model.step(obs, model.initial_state(1, "meta"))
    except (TypeError, RuntimeError, OverflowError):
        if math.prod(observation_shape(game)) < 2**31:  # a network of ordinary size: a real error, shown whole
            raise
        return sys.maxsize, sys.maxsize  # torch's sizes overflow ("Overflow when unpacking long long")
    return sum(p.numel() for p in model.parameters()), floats


def observation_bytes(game: GameConfig) -> int:
    return math.prod(observation_shape(game))


def model_bytes(game: GameConfig, memory: str) -> int:
    """The network's weights, kept :data:`WEIGHT_COPIES` times."""
    return network_floats(game, memory)[0] * FLOAT * WEIGHT_COPIES


def games_bytes(game: GameConfig, games: int) -> int:
    return games * observation_bytes(game) * FRAME_COPIES


def training_bytes(config: Config) -> int:
    """Games, the rollout (uint8), the learning batch's floats with every activation kept for the backward pass
    and its gradient, the model, torch's own and numba's.

    The batch is the whole rollout (T_max x games): A2C learns from it at once; PPO learns from minibatches
    of it, but scores the whole rollout first, so the bound holds for both.
    """
    game, learner = config.game, config.learner
    observations = learner.t_max * learner.num_envs
    _, activations = network_floats(game, learner.memory)
    batch = observations * (observation_bytes(game) + activations * FLOAT * 2)
    held = games_bytes(game, learner.num_envs) + batch + model_bytes(game, learner.memory)
    return RUNTIME_BYTES + GAME_LOOPS_BYTES + held


def evaluation_bytes(game: GameConfig, steps: int, memory: str | None = "none") -> int:
    """An evaluation plays ``steps // max_steps`` games side by side, one batched prediction a step.

    ``memory``: the network's (:data:`agents.config.MEMORIES`); None for a policy without one (scripted, random).
    """
    games = max(1, steps // game.max_steps)
    if memory is None:
        return GAME_LOOPS_BYTES + games_bytes(game, games)
    weights, activations = network_floats(game, memory)
    network = (games * activations + weights) * FLOAT  # no gradient, no optimiser: the weights once
    return RUNTIME_BYTES + GAME_LOOPS_BYTES + games_bytes(game, games) + network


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
    check_memory(
        "each evaluation",
        evaluation_bytes(config.game, config.run.eval_steps, config.learner.memory),
        "--eval-steps",
        copies,
    )
