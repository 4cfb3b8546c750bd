"""ScriptedPolicy: hand-written rules that play Milk Factory well, the ceiling for learners.

It reads only ``info`` (the true state), so it plays any layout the config can express:

* A pick-up robot with a bottle walks the shortest free path to the nearest box and drops.
* An empty-handed one predicts where every bottle will be in each coming step, and heads
  for the row-1 tile and bottle it can pick soonest (bottles claimed by an earlier robot
  are left to it); it waits there and picks the moment the bottle is above it.
* A mechanic goes to the nearest failed robot and repairs it at once; otherwise it waits
  next to the pick-up robots (for one robot: beside it, off its path), so that a failure
  costs one step. With several mechanics, each (in index order) takes the nearest failed
  robot that no earlier mechanic has taken, and waits on a tile no earlier one has chosen:
  two never walk to one repair while another robot waits.

Robots are planned in index order, as the engine moves them, so a plan never walks into
a tile that an earlier robot has just taken.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from envs.config import GameConfig
from envs.engine import ACT, ACTION_DELTAS, DOWN, LEFT, RIGHT, UP

Tile = tuple[int, int]
_MOVES = ((LEFT, (0, -1)), (RIGHT, (0, 1)), (UP, (-1, 0)), (DOWN, (1, 0)))


class ScriptedPolicy:
    """``act(info) -> joint action`` for a Milk Factory env (any face with a ``config``)."""

    def __init__(self, env: Any) -> None:
        config = getattr(env, "config", None) or getattr(getattr(env, "unwrapped", None), "config", None)
        if not isinstance(config, GameConfig):
            raise ValueError(f"invalid env={env!r}: ScriptedPolicy needs a Milk Factory env (with .config)")
        self.config = config

    # -- the plan of one step -------------------------------------------------------------

    def act(self, info: dict[str, Any]) -> np.ndarray:
        c = self.config
        pos = [tuple(int(v) for v in p) for p in info["robots"]]
        failed = [info["status"][i] == "failed" for i in range(c.n_pickup)]
        carrying = [bool(v) for v in info["carrying"]]
        boxes = [tuple(int(v) for v in b) for b in info["boxes"]]
        future = self._bottle_forecast(np.asarray(info["bottles"]), int(info["step"]))
        actions = np.full(c.n_robots, ACT, dtype=np.int64)
        claimed: set[int] = set()
        paths: list[list[Tile]] = []
        for robot in range(c.n_pickup):
            if failed[robot]:
                paths.append([pos[robot]])
                continue
            if carrying[robot]:
                target = min(boxes, key=lambda b: _manhattan(pos[robot], b))
                action, path = self._go(robot, pos, target, act_at_target=True)
            else:
                action, path = self._fetch(robot, pos, future, claimed)
                target = path[-1]
                box = min(boxes, key=lambda b: _manhattan(target, b))
                path = path + _lane(target, box)
            actions[robot] = action
            paths.append(path)
            pos[robot] = self._moved(pos, robot, action)
        taken: set[int] = set()  # failed robots an earlier mechanic is repairing or walking to
        waits: set[Tile] = set()  # tiles earlier mechanics stand by on (or walk to)
        for robot in range(c.n_pickup, c.n_robots):
            actions[robot] = self._mechanic(robot, pos, failed, paths, taken, waits)
            pos[robot] = self._moved(pos, robot, actions[robot])
        return actions

    def _fetch(self, robot: int, pos: list[Tile], future: np.ndarray, claimed: set[int]) -> tuple[int, list[Tile]]:
        """Head for the (tile, bottle) that can be picked soonest; pick when it is overhead."""
        best: tuple[int, int, int] | None = None  # (step, distance, column)
        best_bottle = -1
        for col in range(self.config.width):
            dist = _manhattan(pos[robot], (1, col))  # the free-floor distance: a stable choice
            for step in range(dist, future.shape[0]):
                hits = [b for b in np.flatnonzero(future[step] == col) if b not in claimed]
                if hits:
                    if best is None or (step, dist) < best[:2]:
                        best, best_bottle = (step, dist, col), int(hits[0])
                    break
        if best is None:
            return self._noop(robot, pos), [pos[robot]]
        claimed.add(best_bottle)
        return self._go(robot, pos, (1, best[2]), act_at_target=best[0] == 0 and best[1] == 0)

    def _mechanic(
        self,
        robot: int,
        pos: list[Tile],
        failed: list[bool],
        paths: list[list[Tile]],
        taken: set[int],
        waits: set[Tile],
    ) -> int:
        c = self.config
        broken = [i for i in range(c.n_pickup) if failed[i] and i not in taken]
        if broken:
            beside = [i for i in broken if _manhattan(pos[robot], pos[i]) == 1]
            if beside:
                taken.add(beside[0])  # the engine repairs the lowest index beside it
                return ACT
            target = min(broken, key=lambda i: _manhattan(pos[robot], pos[i]))
            taken.add(target)
            spots = [t for t in _neighbours(pos[target], c) if t not in pos]
            if not spots:
                return ACT
            goal = min(spots, key=lambda t: self._distance(robot, pos, t) or 99)
            return self._go(robot, pos, goal, act_at_target=True)[0]
        # Stand by: next to the pick-up robots, off the tiles they are about to walk.
        busy_tiles = {t for path in paths for t in path} | set(pos[: c.n_pickup])
        floor = [(r, col) for r in range(1, c.height) for col in range(c.width)]
        free = [t for t in floor if t not in busy_tiles | waits and (t not in pos or t == pos[robot])]
        if not free:
            return ACT
        watched = [pos[i] for i in range(c.n_pickup)]

        def cost(tile: Tile) -> tuple[int, int]:
            return (max(_manhattan(tile, w) for w in watched), _manhattan(tile, pos[robot]))

        goal = min(free, key=cost)
        waits.add(goal)
        if goal == pos[robot]:
            return ACT
        path = self._path(robot, pos, goal, avoid_robots=True, avoid=busy_tiles)
        path = path or self._path(robot, pos, goal, avoid_robots=True)
        if not path or len(path) < 2:
            return ACT
        delta = (path[1][0] - pos[robot][0], path[1][1] - pos[robot][1])
        return next(a for a, d in _MOVES if d == delta)

    # -- movement ---------------------------------------------------------------------------

    def _go(self, robot: int, pos: list[Tile], target: Tile, act_at_target: bool) -> tuple[int, list[Tile]]:
        """The first move of the shortest free path to ``target`` (or act/wait once there).

        A pick-up robot walks its lane (vertical first, then along the row) and waits for a
        mechanic in the way; it detours only around another pick-up robot. Also returns the
        lane: the tiles the mechanics keep clear.
        """
        if pos[robot] == target:
            return (ACT if act_at_target else self._noop(robot, pos)), [target]
        ideal = _lane(pos[robot], target)
        blocker = next((i for i, p in enumerate(pos) if p == ideal[1] and i != robot), None)
        if blocker is None:
            step = ideal[1]
        elif blocker >= self.config.n_pickup:
            return self._noop(robot, pos), ideal  # a mechanic keeps off our lane: it will move
        else:
            detour = self._path(robot, pos, target, avoid_robots=True)
            if not detour or len(detour) < 2 or detour[1] in pos:
                return self._noop(robot, pos), ideal
            step = detour[1]
        delta = (step[0] - pos[robot][0], step[1] - pos[robot][1])
        return next(a for a, d in _MOVES if d == delta), ideal

    def _path(
        self,
        robot: int,
        pos: list[Tile],
        target: Tile,
        avoid_robots: bool,
        avoid: set[Tile] | frozenset[Tile] = frozenset(),
    ) -> list[Tile] | None:
        """Shortest path by breadth-first search, around other robots and ``avoid`` if asked."""
        c = self.config
        blocked = ({p for i, p in enumerate(pos) if i != robot} if avoid_robots else set()) | set(avoid)
        start = pos[robot]
        parent: dict[Tile, Tile | None] = {start: None}
        queue = deque([start])
        while queue:
            tile = queue.popleft()
            if tile == target:
                out = [tile]
                while parent[out[-1]] is not None:
                    out.append(parent[out[-1]])  # type: ignore[arg-type]
                return out[::-1]
            for nxt in _neighbours(tile, c):
                if nxt not in parent and (nxt not in blocked or nxt == target):
                    parent[nxt] = tile
                    queue.append(nxt)
        return None

    def _distance(self, robot: int, pos: list[Tile], target: Tile) -> int | None:
        path = self._path(robot, pos, target, avoid_robots=True)
        if path is None:
            path = self._path(robot, pos, target, avoid_robots=False)
        return None if path is None else len(path) - 1

    def _noop(self, robot: int, pos: list[Tile]) -> int:
        """An action that changes nothing: up from row 1 (the belt blocks), else a blocked move or act."""
        c = self.config
        if pos[robot][0] == 1:
            return UP
        for action, (dr, dc) in _MOVES:
            r, col = pos[robot][0] + dr, pos[robot][1] + dc
            if not (1 <= r < c.height and 0 <= col < c.width) or (r, col) in pos:
                return action
        # No blocked move here: act changes nothing either, since a waiting robot is never in
        # row 1 (handled above) nor carrying on a box (it would have dropped).
        return ACT

    def _moved(self, pos: list[Tile], robot: int, action: int) -> Tile:
        if action == ACT:
            return pos[robot]
        dr, dc = ACTION_DELTAS[action]
        r, col = pos[robot][0] + int(dr), pos[robot][1] + int(dc)
        c = self.config
        if 1 <= r < c.height and 0 <= col < c.width and (r, col) not in pos:
            return (r, col)
        return pos[robot]

    def _bottle_forecast(self, bottles: np.ndarray, step: int) -> np.ndarray:
        """(horizon, K) columns of every bottle during the action phase of each coming step."""
        c = self.config
        horizon = (c.width + 2) * c.milk_period + c.width + c.height + 2
        out = np.empty((horizon, bottles.size), dtype=np.int64)
        cols = bottles.copy()
        for j in range(horizon):
            out[j] = cols
            if (step + j + 1) % c.milk_period == 0:
                cols = np.where((cols == c.width) | (cols == -1), 0, cols + 1)
        return out


def _manhattan(a: Tile, b: Tile) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def _lane(start: Tile, goal: Tile) -> list[Tile]:
    """The Manhattan path from start to goal that moves vertically first: a robot's fixed lane."""
    (r0, c0), (r1, c1) = start, goal
    rows = range(r0, r1 + (1 if r1 >= r0 else -1), 1 if r1 >= r0 else -1)
    cols = range(c0, c1 + (1 if c1 >= c0 else -1), 1 if c1 >= c0 else -1)
    return [(r, c0) for r in rows] + [(r1, c) for c in list(cols)[1:]]


def _neighbours(tile: Tile, c: GameConfig) -> list[Tile]:
    out = []
    for _, (dr, dc) in _MOVES:
        r, col = tile[0] + dr, tile[1] + dc
        if 1 <= r < c.height and 0 <= col < c.width:
            out.append((r, col))
    return out
