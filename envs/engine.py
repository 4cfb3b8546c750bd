"""The rules of Milk Factory (SPEC section 1), for a batch of games at once.

This is the one place where the game's rules live. The Gymnasium env is a batch of one,
the PettingZoo env wraps that, and the vector env is a batch of many: all three call
:meth:`MilkFactoryEngine.step`, so they cannot drift apart.

The state is numpy arrays whose first axis is the game; the step is one compiled (numba)
function that walks the games and, in each, the robots in order (:func:`_advance`).

Randomness: each game owns one ``numpy.random.Generator`` (Gymnasium's ``np_random``),
used for the start positions. Failures come from a second generator that is seeded
from the first whenever the game is seeded; its uniforms are drawn in blocks of
:data:`FAILURE_BLOCK` steps, so a batch of games does not pay one generator call per
game per step. Blocks do not change the stream (``Generator.random`` draws one 64-bit
word per double), so a game gives the same episode alone or inside a batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.compiled import compiled
from envs.config import GameConfig

LEFT, RIGHT, UP, DOWN, ACT = range(5)
ACTION_NAMES = ("left", "right", "up", "down", "act")
N_ACTIONS = len(ACTION_NAMES)
ACTION_DELTAS = np.array([[0, -1], [0, 1], [-1, 0], [1, 0], [0, 0]], dtype=np.int64)

IDLE, BUSY, FAILED = range(3)
STATUS_NAMES = ("idle", "busy", "failed")

REWARD = 10.0
FAILURE_BLOCK = 256


class MilkFactoryEngine:
    """The state of ``num_games`` Milk Factory games and the step function that advances them.

    State arrays (first axis: the game):
        ``pos`` (G, N, 2) robot (row, col), pick-up robots first;
        ``carrying`` and ``failed`` (G, P) per pick-up robot;
        ``bottles`` (G, K) column of each bottle (-1: picked, ``width``: just past the edge);
        ``t`` (G,) steps taken in the episode; ``score`` (G,) team reward so far.
    """

    def __init__(self, config: GameConfig, num_games: int = 1) -> None:
        if num_games < 1:
            raise ValueError(f"invalid num_games={num_games!r}: must be >= 1")
        self.config = config
        self.num_games = num_games
        self.error_rate = config.error_rate
        """Failure probability per step: the config's, unless a training curriculum moves it (agents.curriculum)."""
        c = config
        self.pos = np.zeros((num_games, c.n_robots, 2), dtype=np.int64)
        self.carrying = np.zeros((num_games, c.n_pickup), dtype=bool)
        self.failed = np.zeros((num_games, c.n_pickup), dtype=bool)
        self.bottles = np.zeros((num_games, c.n_bottles), dtype=np.int64)
        self.t = np.zeros(num_games, dtype=np.int64)
        self.score = np.zeros(num_games, dtype=np.float64)
        self.is_box = np.zeros((c.height, c.width), dtype=bool)
        for row, col in c.boxes:
            self.is_box[row, col] = True
        self.floor_tiles = np.arange(c.width, c.width * c.height)  # flat indices of rows 1..H-1
        self._rngs: list[np.random.Generator | None] = [None] * num_games
        self._failure_rngs: list[np.random.Generator | None] = [None] * num_games
        self._failure_buf = np.zeros((num_games, FAILURE_BLOCK, c.n_pickup))
        self._failure_cursor = np.full(num_games, FAILURE_BLOCK, dtype=np.int64)
        self._games = np.arange(num_games)

    # -- episodes -------------------------------------------------------------------------

    def seed_game(self, game: int, rng: np.random.Generator) -> None:
        """Give a game its generator (Gymnasium's ``np_random``) and derive its failure stream."""
        self._rngs[game] = rng
        self._failure_rngs[game] = np.random.Generator(np.random.PCG64(int(rng.integers(2**63 - 1))))
        self._failure_cursor[game] = FAILURE_BLOCK

    def reset_game(self, game: int) -> None:
        """Start a new episode: robots on distinct random floor tiles, bottle j at column j."""
        rng = self._rngs[game]
        if rng is None:
            raise RuntimeError(f"game {game} has no generator: call seed_game first")
        c = self.config
        tiles = rng.choice(self.floor_tiles, size=c.n_robots, replace=False)
        self.pos[game, :, 0] = tiles // c.width
        self.pos[game, :, 1] = tiles % c.width
        self.carrying[game] = False
        self.failed[game] = False
        self.bottles[game] = np.arange(c.n_bottles)
        self.t[game] = 0
        self.score[game] = 0.0

    # -- the rules ------------------------------------------------------------------------

    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance the games one step; return per-robot rewards (G, N) and ``truncated`` (G,).

        Order (SPEC): robots act in index order, each seeing the positions that earlier
        robots already took -> bottles advance -> failures are drawn -> the step counter grows.
        Games outside ``active`` (a (G,) mask) are left exactly as they are, their random
        streams included.
        """
        c = self.config
        actions = np.ascontiguousarray(actions, dtype=np.int64).reshape(self.num_games, c.n_robots)
        if actions.min() < 0 or actions.max() >= N_ACTIONS:  # the compiled step does not check its indices
            raise ValueError(f"invalid actions {np.unique(actions).tolist()}: each must be in 0..{N_ACTIONS - 1}")
        active = np.ones(self.num_games, dtype=bool) if active is None else np.ascontiguousarray(active, dtype=bool)
        rewards = np.zeros((self.num_games, c.n_robots), dtype=np.float32)
        _advance(
            self.pos,
            self.carrying,
            self.failed,
            self.bottles,
            self.t,
            self.score,
            actions,
            active,
            self._failure_uniforms(active) < self.error_rate,
            self.is_box,
            c.milk_period,
            rewards,
        )
        return rewards, (self.t >= c.max_steps) & active

    def _failure_uniforms(self, active: np.ndarray) -> np.ndarray:
        """One uniform per pick-up robot per game, from each game's failure stream, in blocks.

        Inactive games draw nothing (their rows are garbage for the caller to mask).
        """
        empty = np.flatnonzero(active & (self._failure_cursor >= FAILURE_BLOCK))
        for game in empty:
            rng = self._failure_rngs[game]
            if rng is None:
                raise RuntimeError(f"game {game} has no generator: call seed_game first")
            self._failure_buf[game] = rng.random((FAILURE_BLOCK, self.config.n_pickup))
            self._failure_cursor[game] = 0
        uniforms = self._failure_buf[self._games, np.minimum(self._failure_cursor, FAILURE_BLOCK - 1)]
        self._failure_cursor += active
        return uniforms

    # -- saving and restoring (exact resumption of training) --------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the future of the games: arrays and generator states."""
        return {
            "pos": self.pos.copy(),
            "carrying": self.carrying.copy(),
            "failed": self.failed.copy(),
            "bottles": self.bottles.copy(),
            "t": self.t.copy(),
            "score": self.score.copy(),
            "failure_buf": self._failure_buf.copy(),
            "failure_cursor": self._failure_cursor.copy(),
            "rngs": [None if r is None else r.bit_generator.state for r in self._rngs],
            "failure_rngs": [None if r is None else r.bit_generator.state for r in self._failure_rngs],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if np.asarray(state["pos"]).shape != self.pos.shape:
            raise ValueError(
                f"invalid engine state: pos shape {np.asarray(state['pos']).shape}, this engine has {self.pos.shape}"
            )
        c, pos, bottles = self.config, np.asarray(state["pos"]), np.asarray(state["bottles"])
        # the compiled loops index the factory with these unchecked: a state from elsewhere is refused, not trusted
        rows, cols = pos[..., 0], pos[..., 1]
        if not ((rows >= 1) & (rows < c.height) & (cols >= 0) & (cols < c.width)).all():
            raise ValueError(f"invalid engine state: a robot off the {c.width} x {c.height} factory's floor")
        if not ((bottles >= -1) & (bottles <= c.width)).all():
            raise ValueError(f"invalid engine state: a bottle's column outside -1..{c.width}")
        for name in ("pos", "carrying", "failed", "bottles", "t", "score"):
            getattr(self, name)[...] = np.asarray(state[name])
        self._failure_buf[...] = np.asarray(state["failure_buf"])
        self._failure_cursor[...] = np.asarray(state["failure_cursor"])
        self._rngs = [_generator(s) for s in state["rngs"]]
        self._failure_rngs = [_generator(s) for s in state["failure_rngs"]]

    # -- what can be read from outside ------------------------------------------------------

    def status(self) -> np.ndarray:
        """(G, N) status codes: a pick-up robot is failed, else busy when carrying, else idle.

        A mechanic (never failed, never carrying) is busy while some pick-up robot of its game
        is failed, i.e. while it has a repair to do: its status follows from theirs, which is
        why the paper's condensed rule leaves it off the map.
        """
        c = self.config
        status = np.zeros((self.num_games, c.n_robots), dtype=np.int64)
        status[:, : c.n_pickup] = np.where(self.failed, FAILED, np.where(self.carrying, BUSY, IDLE))
        status[:, c.n_pickup :] = np.where(self.failed.any(axis=1), BUSY, IDLE)[:, None]
        return status


def _generator(state: dict[str, Any] | None) -> np.random.Generator | None:
    """A generator restored from ``bit_generator.state`` (PCG64, what Gymnasium seeds)."""
    if state is None:
        return None
    bit_generator = getattr(np.random, state["bit_generator"])()
    bit_generator.state = state
    return np.random.Generator(bit_generator)


@compiled
def _advance(
    pos: np.ndarray,
    carrying: np.ndarray,
    failed: np.ndarray,
    bottles: np.ndarray,
    t: np.ndarray,
    score: np.ndarray,
    actions: np.ndarray,
    active: np.ndarray,
    fails: np.ndarray,
    is_box: np.ndarray,
    milk_period: int,
    rewards: np.ndarray,
) -> None:
    """One step of every active game, in place: the rules of SPEC section 1, a game at a time.

    Compiled (numba) because the rules are a loop over robots, each seeing the moves before
    it: as numpy operations over the games that is some 15 small array calls a robot, which at
    the paper's 16 games cost more than the rules themselves. ``fails`` (G, P) says which
    pick-up robots' failure uniform fell under the ER this step.
    """
    n_games, n_robots = actions.shape
    n_pickup = carrying.shape[1]
    height, width = is_box.shape
    for g in range(n_games):
        if not active[g]:
            continue
        for robot in range(n_robots):
            if robot < n_pickup and failed[g, robot]:
                continue
            action = actions[g, robot]
            row, col = pos[g, robot, 0], pos[g, robot, 1]
            if action != ACT:  # moves into an edge, into the belt row or onto another robot do nothing
                row += ACTION_DELTAS[action, 0]
                col += ACTION_DELTAS[action, 1]
                if row < 1 or row >= height or col < 0 or col >= width:
                    continue
                free = True
                for other in range(n_robots):
                    free = free and not (pos[g, other, 0] == row and pos[g, other, 1] == col)
                if free:
                    pos[g, robot, 0], pos[g, robot, 1] = row, col
            elif robot < n_pickup:  # drop on a box when carrying, else pick the lowest-index bottle above
                if carrying[g, robot]:
                    if is_box[row, col]:
                        carrying[g, robot] = False
                        rewards[g, robot] += REWARD
                elif row == 1:
                    for bottle in range(bottles.shape[1]):
                        if bottles[g, bottle] == col:
                            bottles[g, bottle] = -1
                            carrying[g, robot] = True
                            rewards[g, robot] += REWARD
                            break
            else:  # a mechanic repairs one 4-adjacent failed pick-up robot, the lowest index first
                for other in range(n_pickup):
                    if failed[g, other] and abs(pos[g, other, 0] - row) + abs(pos[g, other, 1] - col) == 1:
                        failed[g, other] = False
                        rewards[g, robot] += REWARD
                        break
        if (t[g] + 1) % milk_period == 0:  # all bottles move right; past the edge or picked: back at column 0
            for bottle in range(bottles.shape[1]):
                col = bottles[g, bottle]
                bottles[g, bottle] = 0 if col == width or col == -1 else col + 1
        for robot in range(n_pickup):
            if fails[g, robot]:
                failed[g, robot] = True
        t[g] += 1
        team = np.float32(0.0)
        for robot in range(n_robots):
            team += rewards[g, robot]
        score[g] += team
