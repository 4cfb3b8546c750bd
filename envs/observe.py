"""What the agents see (SPEC section 2): stacked grey frames with the map, or symbolic planes.

Observation shapes for ``frame_stack`` S, ``frame_size`` F and M mapped robots:

=================  ====================  ===============================================
mode               shape                 content
=================  ====================  ===============================================
pixels, none       (S, F, F)             the grid picture
pixels, holder     (S, F, F)             grid plus a band of slots below it (Lemma 1)
pixels, separate   (1 + M, S, F, F)      grid picture, then one map picture per robot
pixels, vector     (S, F + 1, F)         grid picture, then a status row (below)
pixels, radius R   (N, S, F, F)          each robot's own picture of its window (below)
grid (any map)     (S, C, H, W)          one plane per object kind, map as extra planes
grid, radius R     (N, S, C + 1, K, K)   each robot's own window, K = 2R + 1 (below)
=================  ====================  ===============================================

``vector`` draws no map: a frame's last row carries the mapped robots' status as one-hot
entries (robot-major, :data:`envs.config.STATUS_CODES` order, 255 for on so that the
network's 1/255 scaling makes them 1), the rest of the row 0; in grid mode the same entries
(1 for on) fill the first cells of one extra plane. The network reads that row as numbers
beside its convolutional features, never as part of the picture (:mod:`agents.network`).

``observation_radius`` R > 0 (beyond the paper, LBF's ``sight``): robot i's view is the
K x K window of the planes centred on it, padded beyond the factory, with one more plane that
is 1 on the padding (the wall); robot i sees the others' own planes where they are in its
window, so it knows whom it sees. The map's planes (and the vector entries) are whole in
every view: the one thing a robot learns of a robot out of its sight. In pixels robot i's
picture is its K x K window drawn over the whole frame (wall tiles beyond the factory), the
holder's band below it, whole, its slots in rows of K (:class:`envs.render.WindowLayout`); with
``vector`` each picture ends in the status row.

All are ``uint8``; at reset the stack is filled with the first picture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from envs.compiled import compiled
from envs.config import STATUS_CODES, GameConfig
from envs.engine import BUSY, FAILED, MilkFactoryEngine
from envs.render import (
    SLOT_BUSY,
    SLOT_EMPTY,
    SLOT_FAILED,
    SLOT_REPAIR,
    MosaicRenderer,
    TileLayout,
    WindowLayout,
    draw_code,
    grey_palette,
    shrink,
    slot_codes,
)


@dataclass(frozen=True)
class PlaneLayout:
    """Where each kind of plane sits in a symbolic observation, after the bottles, the boxes and one plane a robot."""

    map: slice
    """Two planes a mapped robot (busy, failed), each constant over the factory."""
    on_robots: slice
    """Two planes a robot (busy, failed), set on its own tile (``status_on_robots``)."""
    wall: int | None
    """The padding beyond the factory, in a partial view."""
    vector: int | None
    """The mapped robots' one-hot statuses in its first cells (``comm_map="vector"``)."""


def plane_layout(cfg: GameConfig) -> PlaneLayout:
    """The planes of ``cfg``'s observation, in the order :func:`grid_planes` counts them."""
    start = 2 + cfg.n_robots
    mapped = 2 * cfg.n_mapped if cfg.draws_status else 0
    on_robots = 2 * cfg.n_robots if cfg.status_on_robots else 0
    after = start + mapped + on_robots
    wall = after if cfg.partial_view else None
    vector = after + (wall is not None) if cfg.comm_map == "vector" else None
    return PlaneLayout(slice(start, start + mapped), slice(start + mapped, after), wall, vector)


def grid_planes(cfg: GameConfig) -> int:
    """Planes of the symbolic observation: bottles, boxes, one per robot, two per mapped robot."""
    layout = plane_layout(cfg)
    return layout.on_robots.stop + (layout.wall is not None) + (layout.vector is not None)


def observation_shape(cfg: GameConfig) -> tuple[int, ...]:
    """The shape of one game's observation for this config (see the module table)."""
    s, f = cfg.frame_stack, cfg.frame_size
    if cfg.observation == "grid" and cfg.partial_view:
        return (cfg.n_robots, s, grid_planes(cfg), cfg.view_side, cfg.view_side)
    if cfg.observation == "grid":
        return (s, grid_planes(cfg), cfg.height, cfg.width)
    if cfg.comm_map == "separate":
        return (1 + cfg.n_mapped, s, f, f)
    robots = (cfg.n_robots,) if cfg.partial_view else ()
    return (*robots, s, f + 1 if cfg.comm_map == "vector" else f, f)


def status_one_hot(cfg: GameConfig, status: np.ndarray) -> np.ndarray:
    """(G, M x len(STATUS_CODES)) 0/1 entries of the mapped robots' status, as the holder's icons say it."""
    codes = slot_codes(cfg, status) - SLOT_EMPTY  # (G, M) in 0..3, STATUS_CODES order
    one_hot = np.zeros((*codes.shape, len(STATUS_CODES)), dtype=np.uint8)
    np.put_along_axis(one_hot, codes[..., None], 1, axis=-1)
    return one_hot.reshape(codes.shape[0], -1)


def observation_space(cfg: GameConfig) -> spaces.Box:
    high = 1 if cfg.observation == "grid" else 255
    return spaces.Box(0, high, shape=observation_shape(cfg), dtype=np.uint8)


class Observer:
    """Turns engine state into the observations of a batch of games, frame stack included."""

    def __init__(self, cfg: GameConfig, num_games: int) -> None:
        self.cfg = cfg
        self.num_games = num_games
        self.stack = np.zeros((num_games, *observation_shape(cfg)), dtype=np.uint8)
        views = cfg.partial_view or (cfg.observation == "pixels" and cfg.comm_map == "separate")
        self._stack_first = np.moveaxis(self.stack, 2, 1) if views else self.stack
        """``stack`` with the frames' axis second (G, S, ...): a view, where the views of each game come first."""
        self.layout_of_planes = plane_layout(cfg)
        self._fresh = np.ones(num_games, dtype=bool)
        self._boxes = np.array(cfg.boxes, dtype=np.int64).reshape(-1, 2)
        self._n_planes = grid_planes(cfg)
        if cfg.observation == "pixels":
            self.layout = WindowLayout(cfg) if cfg.partial_view else TileLayout(cfg, band_rows=cfg.band_rows)
            self._pictures_a_game = cfg.n_robots if cfg.partial_view else 1
            self.renderer = MosaicRenderer(
                self.layout,
                grey_palette(cfg.n_pickup, cfg.n_mechanic),
                cfg.frame_size,
                cfg.frame_size,
                channels=1,
                num_games=num_games * self._pictures_a_game,
            )
            if cfg.comm_map == "separate":
                slot = [SLOT_EMPTY, SLOT_BUSY, SLOT_FAILED, SLOT_REPAIR]
                palette = grey_palette(cfg.n_pickup, cfg.n_mechanic)
                table = np.zeros((max(slot) + 1, cfg.frame_size, cfg.frame_size), dtype=np.uint8)
                for code in slot:
                    table[code] = shrink(draw_code(code, cfg, palette), cfg.frame_size, cfg.frame_size, 1)
                self._map_table = table

    def reset(self, games: np.ndarray | list[int]) -> None:
        """The next observation of these games starts a new stack (filled with its first picture)."""
        self._fresh[games] = True
        if self.cfg.observation == "pixels":
            self.renderer.forget(self._pictures_of(games))

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"stack": self.stack.copy(), "fresh": self._fresh.copy()}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        self.stack[...] = np.asarray(state["stack"])
        self._fresh[...] = np.asarray(state["fresh"])
        if self.cfg.observation == "pixels":
            self.renderer.forget(self._pictures_of(np.arange(self.num_games)))  # pictures are redrawn from the state

    def _pictures_of(self, games: np.ndarray | list[int]) -> np.ndarray:
        """The renderer's pictures of these games: the game's own, or (partial views) its robots' N, game-major."""
        n = self._pictures_a_game
        return (np.atleast_1d(np.asarray(games, dtype=np.int64))[:, None] * n + np.arange(n)).reshape(-1)

    def observe(self, engine: MilkFactoryEngine, status: np.ndarray, fresh_only: bool = False) -> np.ndarray:
        """Push the current picture of every game onto its stack; return the (G, ...) stack.

        ``fresh_only``: leave the stacks of games not reset since the last call untouched.
        """
        picture = self._picture(engine, status)
        stack = self._stack_first
        if not fresh_only:
            stack[:, :-1] = stack[:, 1:].copy()
            stack[:, -1] = picture
        fresh = np.flatnonzero(self._fresh)
        if fresh.size:
            stack[fresh] = picture[fresh][:, None]
            self._fresh[:] = False
        return self.stack

    def _picture(self, engine: MilkFactoryEngine, status: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        if cfg.observation == "grid":
            planes = self._planes(engine, status)
            return self._views(planes, engine, status) if cfg.partial_view else planes
        frames = self.renderer.update(self.layout.codes(engine, status))
        if cfg.partial_view:  # (G, N, F, F): robot i's own picture
            frames = frames.reshape(engine.num_games, cfg.n_robots, cfg.frame_size, cfg.frame_size)
        if cfg.comm_map == "vector":
            row = np.zeros((*frames.shape[:-2], 1, cfg.frame_size), dtype=np.uint8)
            entries = status_one_hot(cfg, status) * 255
            row[..., 0, : cfg.status_vector_size] = entries[:, None] if cfg.partial_view else entries
            return np.concatenate([frames, row], axis=-2)
        if cfg.comm_map != "separate":
            return frames
        maps = self._map_table[slot_codes(cfg, status)]  # (G, M, F, F)
        return np.concatenate([frames[:, None], maps], axis=1)

    def _planes(self, engine: MilkFactoryEngine, status: np.ndarray) -> np.ndarray:
        cfg, layout = self.cfg, self.layout_of_planes
        planes = np.zeros((engine.num_games, self._n_planes, cfg.height, cfg.width), dtype=np.uint8)
        spans = (layout.map.start, layout.map.stop), (layout.on_robots.start, layout.on_robots.stop)
        _fill_planes(engine.bottles, self._boxes, engine.pos, status, *spans, planes)
        if layout.vector is not None and not cfg.partial_view:  # a partial view's entries are its window's own
            cells = np.arange(cfg.status_vector_size)
            planes[:, layout.vector, cells // cfg.width, cells % cfg.width] = status_one_hot(cfg, status)
        return planes

    def _views(self, planes: np.ndarray, engine: MilkFactoryEngine, status: np.ndarray) -> np.ndarray:
        """(G, N, C, K, K): each robot's window of the whole-factory ``planes``, the map's planes whole in each."""
        cfg, r, k, layout = self.cfg, self.cfg.observation_radius, self.cfg.view_side, self.layout_of_planes
        views = np.empty((engine.num_games, cfg.n_robots, planes.shape[1], k, k), dtype=np.uint8)
        _crop_views(planes, engine.pos, r, layout.wall, (layout.map.start, layout.map.stop), views)
        if layout.vector is not None:
            cells = np.arange(cfg.status_vector_size)
            views[:, :, layout.vector, cells // k, cells % k] = status_one_hot(cfg, status)[:, None]
        return views


@compiled
def _fill_planes(
    bottles: np.ndarray,
    boxes: np.ndarray,
    pos: np.ndarray,
    status: np.ndarray,
    map_planes: tuple[int, int],
    on_robots_planes: tuple[int, int],
    planes: np.ndarray,
) -> None:
    """Set the ones of zeroed ``planes`` (G, C, H, W): the belt's bottles, the boxes, each robot, the
    map's planes (constant) and the statuses on the robots' own tiles, where :func:`plane_layout` puts them
    (``map_planes`` and ``on_robots_planes``: the (start, stop) of those planes, two a robot).

    Compiled (numba) as the rules are (:func:`envs.engine._advance`): a few cells a robot each.
    """
    width = planes.shape[3]
    for g in range(planes.shape[0]):
        for bottle in range(bottles.shape[1]):
            if 0 <= bottles[g, bottle] < width:
                planes[g, 0, 0, bottles[g, bottle]] = 1
        for box in range(boxes.shape[0]):
            planes[g, 1, boxes[box, 0], boxes[box, 1]] = 1
        for robot in range(pos.shape[1]):
            planes[g, 2 + robot, pos[g, robot, 0], pos[g, robot, 1]] = 1
        for robot in range((map_planes[1] - map_planes[0]) // 2):
            planes[g, map_planes[0] + 2 * robot] = status[g, robot] == BUSY
            planes[g, map_planes[0] + 2 * robot + 1] = status[g, robot] == FAILED
        for robot in range((on_robots_planes[1] - on_robots_planes[0]) // 2):
            row, col = pos[g, robot, 0], pos[g, robot, 1]
            planes[g, on_robots_planes[0] + 2 * robot, row, col] = status[g, robot] == BUSY
            planes[g, on_robots_planes[0] + 2 * robot + 1, row, col] = status[g, robot] == FAILED


@compiled
def _crop_views(
    planes: np.ndarray, pos: np.ndarray, radius: int, wall: int, map_planes: tuple[int, int], views: np.ndarray
) -> None:
    """Fill ``views`` (G, N, C, K, K): each robot's window of ``planes`` (G, C, H, W), centred on it.

    Beyond the factory the ``wall`` plane is 1 and every other plane 0; the map's planes
    (``map_planes``: their (start, stop)) are constant over the factory, so the same over the
    whole window, padding too.
    """
    height, width = planes.shape[2], planes.shape[3]
    side = 2 * radius + 1
    for g in range(views.shape[0]):
        for robot in range(views.shape[1]):
            top, left = pos[g, robot, 0] - radius, pos[g, robot, 1] - radius
            for c in range(planes.shape[1]):
                if map_planes[0] <= c < map_planes[1]:
                    views[g, robot, c] = planes[g, c, 0, 0]
                    continue
                for y in range(side):
                    for x in range(side):
                        row, col = top + y, left + x
                        inside = 0 <= row < height and 0 <= col < width
                        views[g, robot, c, y, x] = planes[g, c, row, col] if inside else (c == wall)
