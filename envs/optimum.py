"""The best score a layout allows at ER 0, by dynamic programming over every state of the game.

Why: the paper's "optimal" figures (500 in two-agent, ~900 in three-agent) do not follow from
the rules as written (SPEC section 1), and the scripted policy is only a lower bound. At ER 0
the game is deterministic, so backward induction over all states and the 200 steps gives
the exact best total reward from every start; averaged over the random start positions it
is the expected optimum that no policy, learned or written, can beat on average.

The mechanic earns nothing at ER 0 (no robot fails) and can only stand in the way, so:

- ``mechanics="removed"``: the game without mechanics. Every policy of the real game scores at
  most this from the same pick-up robots' start: an **upper bound**.
- ``mechanics="parked"``: each mechanic stays on its start tile for the whole episode, an
  obstacle. That is a policy of the real game: a **lower bound** on the true optimum.

Where the two agree, the optimum is known exactly. State: every pick-up robot's floor tile
and load, and every bottle's column (-1 picked ... ``width`` past the edge); the bottles'
phase is the step number, which the induction walks. Transitions come from
:class:`envs.engine.MilkFactoryEngine` itself, so the solver cannot drift from the rules.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from envs.config import GameConfig
from envs.engine import N_ACTIONS, MilkFactoryEngine

MAX_TRANSITIONS = 20_000_000
"""States x joint actions of one table; beyond that the tables take gigabytes."""
CHUNK = 32_768
"""Games stepped at once (an engine holds a block of failure uniforms per game, unused here)."""


class _NeverFails(MilkFactoryEngine):
    """The engine at ER 0 with no generators: a failure is never drawn."""

    def _failure_uniforms(self, active: np.ndarray) -> np.ndarray:
        return np.ones((self.num_games, self.config.n_pickup))


@dataclass(frozen=True)
class Optimum:
    """The expected best total reward of an episode over the random starts, and its range over starts."""

    mean: float
    low: float
    high: float
    starts: int


class _States:
    """Mixed-radix indices of (pick-up tiles, loads, bottle columns) for one layout."""

    def __init__(self, cfg: GameConfig) -> None:
        self.cfg = cfg
        self.tiles = (cfg.height - 1) * cfg.width
        self.columns = cfg.width + 2  # -1 (picked) .. width (past the edge)
        self.radices = [self.tiles] * cfg.n_pickup + [2] * cfg.n_pickup + [self.columns] * cfg.n_bottles
        self.count = math.prod(self.radices)  # a Python int: numpy's int64 overflows for the bigger presets

    def decode(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos (G, P, 2), carrying (G, P), bottles (G, K)) of each state index."""
        digits = np.stack(np.unravel_index(index, self.radices), axis=1)
        p, w = self.cfg.n_pickup, self.cfg.width
        tiles = digits[:, :p]
        pos = np.stack([1 + tiles // w, tiles % w], axis=2)
        return pos, digits[:, p : 2 * p].astype(bool), digits[:, 2 * p :] - 1

    def encode(self, pos: np.ndarray, carrying: np.ndarray, bottles: np.ndarray) -> np.ndarray:
        tiles = (pos[:, :, 0] - 1) * self.cfg.width + pos[:, :, 1]
        digits = np.concatenate([tiles, carrying.astype(np.int64), bottles + 1], axis=1)
        return np.ravel_multi_index(tuple(digits.T), self.radices)


def _tables(cfg: GameConfig, states: _States, mechanic_tiles: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """(next state, reward) for every state x joint action, for a step without and with a bottle advance."""
    p, actions = cfg.n_pickup, N_ACTIONS**cfg.n_pickup
    if states.count * actions > MAX_TRANSITIONS:
        raise ValueError(
            f"invalid layout for the exact optimum: {states.count:,} states x {actions} joint actions "
            f"is over {MAX_TRANSITIONS:,} transitions"
        )
    game = cfg.replace(n_mechanic=len(mechanic_tiles), error_rate=0.0, max_steps=10**9)
    index = np.repeat(np.arange(states.count), actions)
    joint = np.tile(np.array(list(itertools.product(range(N_ACTIONS), repeat=p))), (states.count, 1))
    pos, carrying, bottles = states.decode(index)
    out = []
    for t in (0, cfg.milk_period - 1):  # a step with no advance, then one after which the bottles move
        following = np.empty(len(index), dtype=np.int64)
        reward = np.empty(len(index))
        for start in range(0, len(index), CHUNK):
            part = slice(start, start + CHUNK)
            engine = _NeverFails(game, len(index[part]))
            engine.pos[:, :p] = pos[part]
            for m, tile in enumerate(mechanic_tiles):
                engine.pos[:, p + m] = (1 + tile // cfg.width, tile % cfg.width)
            engine.carrying[:] = carrying[part]
            engine.bottles[:] = bottles[part]
            engine.t[:] = t
            parked = np.full((engine.num_games, len(mechanic_tiles)), 4)  # 'act' with no robot failed: stay
            rewards, _ = engine.step(np.concatenate([joint[part], parked], axis=1))
            following[part] = states.encode(engine.pos[:, :p], engine.carrying, engine.bottles)
            reward[part] = rewards.sum(axis=1)
        out += [following.reshape(states.count, actions), reward.reshape(states.count, actions)]
    return tuple(out)


def _values_at_start(cfg: GameConfig, states: _States, mechanic_tiles: tuple[int, ...]) -> np.ndarray:
    """The best total reward over ``cfg.max_steps`` steps from every state at step 0 (backward induction)."""
    still_next, still_reward, advance_next, advance_reward = _tables(cfg, states, mechanic_tiles)
    value = np.zeros(states.count)
    for t in reversed(range(cfg.max_steps)):
        advancing = (t + 1) % cfg.milk_period == 0
        following, reward = (advance_next, advance_reward) if advancing else (still_next, still_reward)
        value = (reward + value[following]).max(axis=1)
    return value


def optimum(cfg: GameConfig, mechanics: str = "removed") -> Optimum:
    """The expected best score at ER 0 over the game's random starts (distinct floor tiles, robot order).

    ``mechanics``: ``removed`` (an upper bound on the real game) or ``parked`` (a lower bound).
    """
    if mechanics not in ("removed", "parked"):
        raise ValueError(f"invalid mechanics={mechanics!r}: allowed: removed, parked")
    states = _States(cfg)
    n_mech = cfg.n_mechanic if mechanics == "parked" else 0
    scores = []
    layouts = itertools.permutations(range(states.tiles), n_mech) if n_mech else [()]
    for mechanic_tiles in layouts:
        value = _values_at_start(cfg, states, mechanic_tiles)
        free = [t for t in range(states.tiles) if t not in mechanic_tiles]
        for tiles in itertools.permutations(free, cfg.n_pickup):
            scores.append(value[_start_index(states, [(1 + t // cfg.width, t % cfg.width) for t in tiles])])
    values = np.array(scores)
    return Optimum(float(values.mean()), float(values.min()), float(values.max()), len(values))


def best_from(
    cfg: GameConfig, pickup_tiles: Sequence[tuple[int, int]], mechanic_tiles: Sequence[tuple[int, int]] = ()
) -> float:
    """The exact best score at ER 0 from one start: the pick-up robots on ``pickup_tiles`` (row, col).

    Mechanics parked on ``mechanic_tiles`` give what that start surely allows; none (removed)
    the most it can allow. How far a policy's episode from this start falls short of either.
    """
    states = _States(cfg)
    parked = tuple((row - 1) * cfg.width + col for row, col in mechanic_tiles)
    return float(_values_at_start(cfg, states, parked)[_start_index(states, pickup_tiles)])


def _start_index(states: _States, pickup_tiles: Sequence[tuple[int, int]]) -> int:
    """The state of an episode's first step: robots on these tiles, empty-handed, the bottles in their first columns."""
    cfg = states.cfg
    pos = np.array([list(pickup_tiles)])
    start_bottles = np.arange(cfg.n_bottles)[None, :]
    return int(states.encode(pos, np.zeros((1, cfg.n_pickup), bool), start_bottles)[0])
