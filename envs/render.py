"""Sprites, tile mosaics and the agents' grey frames (grid, holder band, separate maps, each robot's window).

Every tile of a picture shows one *tile code*: a background (floor, box, belt, band slot, the
wall beyond the factory in a robot's own window) with at most one thing on it (a bottle,
robot i in some look, a status icon). The codes of
a batch of games are computed with numpy from the engine state, and a frame is a mosaic
of pre-drawn patches, one per tile. Each patch is drawn once with OpenCV at a 60 px master
size (the authors' pygame tile) and shrunk with ``INTER_AREA`` to the tile's size in the
84 x 84 frame, so a frame equals the grey picture resized to 84 x 84 tile by tile, without
paying a resize per game per step. Only the tiles whose code changed are written (compiled loops, numba).

Grey levels are chosen, not derived from the colours, so that every object keeps its own
level after the resize: floor 30, belt 90, box 140 (ringed), bottle 235, robots spread
over 160..255 (discs for pick-up robots, diamonds for mechanics), band black, wall 110.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from envs.compiled import compiled
from envs.config import GameConfig
from envs.engine import BUSY, FAILED, MilkFactoryEngine

MASTER = 60
"""Side in pixels of a tile as drawn (the authors' pygame tile size)."""

# Tile codes -------------------------------------------------------------------------------
FLOOR, BOX, BELT, BELT_BOTTLE, SLOT_EMPTY, SLOT_BUSY, SLOT_FAILED, SLOT_REPAIR, WALL = range(9)
ROBOT_BASE = 9
"""Robot ``r`` drawn in look ``status`` on a floor (0) or box (1) tile has code
``ROBOT_BASE + (r * 3 + status) * 2 + on_box``: written by :func:`_grid_codes`, read by :func:`draw_code`."""


@dataclass(frozen=True)
class Palette:
    """Colours (RGB) of one picture style: the agents' grey one or the people's colour one."""

    floor: tuple[int, int, int]
    belt: tuple[int, int, int]
    belt_mark: tuple[int, int, int]
    bottle: tuple[int, int, int]
    bottle_cap: tuple[int, int, int]
    box: tuple[int, int, int]
    box_inner: tuple[int, int, int]
    band: tuple[int, int, int]
    wall: tuple[int, int, int]
    question: tuple[int, int, int]
    wrench: tuple[int, int, int]
    pickups: tuple[tuple[int, int, int], ...]
    mechanics: tuple[tuple[int, int, int], ...]
    labels: bool


def _grey(v: int) -> tuple[int, int, int]:
    return (v, v, v)


def grey_palette(n_pickup: int, n_mechanic: int) -> Palette:
    """The agents' palette: one distinct grey level per robot, spread over 160..255."""
    n = n_pickup + n_mechanic
    levels = [int(round(255 - i * (95 / max(n - 1, 1)))) for i in range(n)]
    return Palette(
        floor=_grey(30),
        belt=_grey(90),
        belt_mark=_grey(90),
        bottle=_grey(235),
        bottle_cap=_grey(235),
        box=_grey(140),
        box_inner=_grey(70),
        band=_grey(0),
        wall=_grey(110),
        question=_grey(200),
        wrench=_grey(170),
        pickups=tuple(_grey(v) for v in levels[:n_pickup]),
        mechanics=tuple(_grey(v) for v in levels[n_pickup:]),
        labels=False,
    )


# Drawing ----------------------------------------------------------------------------------


def _tile(colour: tuple[int, int, int]) -> np.ndarray:
    return np.full((MASTER, MASTER, 3), colour, dtype=np.uint8)


def _draw_bottle(img: np.ndarray, p: Palette, scale: float = 1.0) -> None:
    s, m = MASTER, MASTER // 2
    w, h = int(s * 0.34 * scale), int(s * 0.50 * scale)
    top = m - h // 2 + int(s * 0.08 * scale)
    cv2.rectangle(img, (m - w // 2, top), (m + w // 2, top + h), p.bottle, -1)
    neck = int(s * 0.16 * scale)
    cv2.rectangle(img, (m - neck // 2, top - int(s * 0.16 * scale)), (m + neck // 2, top), p.bottle, -1)
    cv2.rectangle(
        img,
        (m - neck // 2, top - int(s * 0.22 * scale)),
        (m + neck // 2, top - int(s * 0.14 * scale)),
        p.bottle_cap,
        -1,
    )


def _draw_question(img: np.ndarray, p: Palette) -> None:
    m = MASTER // 2
    cv2.ellipse(img, (m, int(MASTER * 0.32)), (int(MASTER * 0.17), int(MASTER * 0.15)), 0, 180, 405, p.question, 6)
    cv2.line(img, (m + 4, int(MASTER * 0.44)), (m, int(MASTER * 0.62)), p.question, 6)
    cv2.circle(img, (m, int(MASTER * 0.80)), 5, p.question, -1)


def _draw_wrench(img: np.ndarray, p: Palette) -> None:
    cv2.line(img, (14, 46), (42, 18), p.wrench, 8)
    cv2.circle(img, (44, 16), 10, p.wrench, -1)
    cv2.circle(img, (50, 10), 5, p.band, -1)


def _draw_box(img: np.ndarray, p: Palette) -> None:
    cv2.rectangle(img, (6, 6), (MASTER - 7, MASTER - 7), p.box, -1)
    cv2.rectangle(img, (16, 16), (MASTER - 17, MASTER - 17), p.box_inner, -1)


def _draw_robot(img: np.ndarray, p: Palette, cfg: GameConfig, robot: int, status: int) -> None:
    m = MASTER // 2
    if robot < cfg.n_pickup:
        colour = p.pickups[robot]
        cv2.circle(img, (m, m), int(MASTER * 0.36), colour, -1, lineType=cv2.LINE_AA)
        label = f"P{robot}"
    else:
        colour = p.mechanics[robot - cfg.n_pickup]
        r = int(MASTER * 0.40)
        diamond = np.array([[m, m - r], [m + r, m], [m, m + r], [m - r, m]], dtype=np.int32)
        cv2.fillPoly(img, [diamond], colour, lineType=cv2.LINE_AA)
        label = f"M{robot - cfg.n_pickup}"
    if p.labels:
        cv2.putText(img, label, (m - 14, m + 7), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    if cfg.status_on_robots and status == BUSY:
        mark = np.zeros_like(img)
        _draw_bottle(mark, p, scale=0.5)
        img[mark.any(axis=2)] = mark[mark.any(axis=2)]
    elif cfg.status_on_robots and status == FAILED:
        cv2.line(img, (14, 14), (MASTER - 15, MASTER - 15), p.band, 6)
        cv2.line(img, (MASTER - 15, 14), (14, MASTER - 15), p.band, 6)


def draw_code(code: int, cfg: GameConfig, p: Palette) -> np.ndarray:
    """The master (60 x 60 RGB) picture of one tile code."""
    if code == FLOOR:
        return _tile(p.floor)
    if code == WALL:
        return _tile(p.wall)
    if code == BOX:
        img = _tile(p.floor)
        _draw_box(img, p)
        return img
    if code in (BELT, BELT_BOTTLE):
        img = _tile(p.belt)
        for x in range(0, MASTER, 20):
            cv2.line(img, (x, MASTER - 4), (x + 10, MASTER - 4), p.belt_mark, 3)
        if code == BELT_BOTTLE:
            _draw_bottle(img, p)
        return img
    if code in (SLOT_EMPTY, SLOT_BUSY, SLOT_FAILED, SLOT_REPAIR):
        img = _tile(p.band)
        {SLOT_BUSY: _draw_bottle, SLOT_FAILED: _draw_question, SLOT_REPAIR: _draw_wrench}.get(code, lambda *_: None)(
            img, p
        )
        return img
    robot, rest = divmod(code - ROBOT_BASE, 6)
    status, on_box = divmod(rest, 2)
    img = _tile(p.floor)
    if on_box:
        _draw_box(img, p)
    _draw_robot(img, p, cfg, robot, status)
    return img


def n_codes(cfg: GameConfig) -> int:
    return ROBOT_BASE + cfg.n_robots * 6


def slot_codes(cfg: GameConfig, status: np.ndarray) -> np.ndarray:
    """(G, M) band-slot codes of the mapped robots: bottle for busy, '?' for failed, empty for idle.

    A mapped mechanic's busy (it has a repair to do) shows a wrench: the paper leaves the
    mechanic's icon open since its condensed rule does not map mechanics.
    """
    mapped = status[:, : cfg.n_mapped]
    codes = np.where(mapped == FAILED, SLOT_FAILED, np.where(mapped == BUSY, SLOT_BUSY, SLOT_EMPTY))
    if cfg.n_mapped > cfg.n_pickup:
        mech = mapped[:, cfg.n_pickup :]
        codes[:, cfg.n_pickup :] = np.where(mech == BUSY, SLOT_REPAIR, SLOT_EMPTY)
    return codes


# Tile codes of a batch -------------------------------------------------------------------


class TileLayout:
    """Which tile code sits on each tile of a picture of ``rows`` x ``cols`` tiles: the factory, the band below."""

    def __init__(self, cfg: GameConfig, band_rows: int) -> None:
        self.cfg = cfg
        self.rows = cfg.height + band_rows
        self.cols = cfg.width
        self.n_tiles = self.rows * cfg.width
        base = np.full((self.rows, cfg.width), FLOOR, dtype=np.int64)
        base[0] = BELT
        for row, col in cfg.boxes:
            base[row, col] = BOX
        base[cfg.height :] = SLOT_EMPTY
        self.base = base.reshape(-1)
        self.is_box = base.reshape(-1) == BOX
        self.band_rows = band_rows

    def codes(self, engine: MilkFactoryEngine, status: np.ndarray) -> np.ndarray:
        """(G, tiles) codes from the engine state; the band (if any) from ``status``."""
        cfg = self.cfg
        codes = np.empty((engine.num_games, self.n_tiles), dtype=np.int64)
        look = status if cfg.status_on_robots else np.zeros_like(status)
        _grid_codes(self.base, self.is_box, engine.bottles, engine.pos, look, cfg.width, codes)
        if self.band_rows and cfg.comm_map != "blank":
            start = cfg.height * cfg.width
            codes[:, start : start + cfg.n_mapped] = slot_codes(cfg, status)
        return codes


@compiled
def _grid_codes(
    base: np.ndarray,
    is_box: np.ndarray,
    bottles: np.ndarray,
    pos: np.ndarray,
    look: np.ndarray,
    width: int,
    codes: np.ndarray,
) -> None:
    """Fill ``codes`` (G, tiles): the layout's ``base``, the belt's bottles, each robot in its look.

    Compiled for the same reason as the rules (:func:`envs.engine._advance`): a loop over
    bottles and robots of a few tiles each, which as numpy calls costs more than it does.
    """
    for g in range(codes.shape[0]):
        codes[g, :] = base
        for bottle in range(bottles.shape[1]):
            col = bottles[g, bottle]
            if 0 <= col < width:
                codes[g, col] = BELT_BOTTLE
        for robot in range(pos.shape[1]):
            tile = pos[g, robot, 0] * width + pos[g, robot, 1]
            codes[g, tile] = ROBOT_BASE + (robot * 3 + look[g, robot]) * 2 + is_box[tile]


class WindowLayout:
    """The tile codes of every robot's own window (``observation_radius`` R): K x K tiles centred on it, K = 2R + 1,
    wall beyond the factory, and below them the holder's band, its slots in rows of K (whole: every robot's status).

    A batch of G games gives G x N pictures, game-major: a :class:`MosaicRenderer` of G x N pictures draws them.
    """

    def __init__(self, cfg: GameConfig) -> None:
        self.cfg = cfg
        self.factory = TileLayout(cfg, band_rows=0)
        self.cols = cfg.view_side
        self.rows = cfg.view_side + cfg.view_band_rows
        self.n_tiles = self.rows * self.cols

    def codes(self, engine: MilkFactoryEngine, status: np.ndarray) -> np.ndarray:
        """(G x N, tiles) codes: robot i of game g's window in row g x N + i."""
        cfg, side = self.cfg, self.cols
        whole = self.factory.codes(engine, status)
        codes = np.full((engine.num_games, cfg.n_robots, self.n_tiles), SLOT_EMPTY, dtype=np.int64)
        _window_codes(whole, engine.pos, cfg.observation_radius, cfg.width, codes)
        if cfg.view_band_rows and cfg.comm_map != "blank":
            codes[:, :, side * side : side * side + cfg.n_mapped] = slot_codes(cfg, status)[:, None]
        return codes.reshape(-1, self.n_tiles)


@compiled
def _window_codes(whole: np.ndarray, pos: np.ndarray, radius: int, width: int, codes: np.ndarray) -> None:
    """Fill the first K x K tiles of ``codes`` (G, N, tiles): robot i's window of the factory's codes ``whole``
    (G, H x W), centred on it, WALL beyond the factory."""
    height = whole.shape[1] // width
    side = 2 * radius + 1
    for g in range(codes.shape[0]):
        for robot in range(codes.shape[1]):
            top, left = pos[g, robot, 0] - radius, pos[g, robot, 1] - radius
            for y in range(side):
                for x in range(side):
                    row, col = top + y, left + x
                    inside = 0 <= row < height and 0 <= col < width
                    codes[g, robot, y * side + x] = whole[g, row * width + col] if inside else WALL


def tile_edges(n: int, size: int) -> np.ndarray:
    """Pixel edges of ``n`` tiles spread over ``size`` pixels (integer, as even as can be)."""
    return np.round(np.linspace(0, size, n + 1)).astype(np.int64)


class MosaicRenderer:
    """Keeps the current picture of every game of a batch and redraws only changed tiles."""

    def __init__(
        self,
        layout: TileLayout | WindowLayout,
        palette: Palette,
        height_px: int,
        width_px: int,
        channels: int,
        num_games: int,
    ) -> None:
        cfg, cols = layout.cfg, layout.cols
        self.layout = layout
        ys, xs = tile_edges(layout.rows, height_px), tile_edges(cols, width_px)
        masters = [draw_code(code, cfg, palette) for code in range(n_codes(cfg))]
        sizes = sorted(
            {(int(ys[r + 1] - ys[r]), int(xs[c + 1] - xs[c])) for r in range(layout.rows) for c in range(cols)}
        )
        # every code's patch at each tile size, padded to the largest: (sizes, codes, h, w, channels)
        self._patches = np.zeros(
            (len(sizes), len(masters), max(sizes)[0], max(w for _, w in sizes), channels), np.uint8
        )
        for i, (h, w) in enumerate(sizes):
            for code, master in enumerate(masters):
                self._patches[i, code, :h, :w] = shrink(master, h, w, channels).reshape(h, w, channels)
        row, col = np.divmod(np.arange(layout.n_tiles), cols)
        self._bounds = np.stack([ys[row], ys[row + 1], xs[col], xs[col + 1]], axis=1)  # (tiles, 4) pixel edges
        self._size_of_tile = np.array([sizes.index((int(y1 - y0), int(x1 - x0))) for y0, y1, x0, x1 in self._bounds])
        shape = (num_games, height_px, width_px) + ((channels,) if channels > 1 else ())
        self.pictures = np.zeros(shape, dtype=np.uint8)
        self._channels_last = self.pictures.reshape(num_games, height_px, width_px, channels)  # a view
        self._drawn = np.full((num_games, layout.n_tiles), -1, dtype=np.int64)

    def forget(self, games: np.ndarray | list[int]) -> None:
        """Mark games as redrawn from scratch at the next update (after a reset)."""
        self._drawn[games] = -1

    def update(self, codes: np.ndarray) -> np.ndarray:
        """Redraw the tiles whose code changed; return the (G, h, w[, 3]) pictures."""
        _draw_changed(codes, self._drawn, self._channels_last, self._bounds, self._size_of_tile, self._patches)
        return self.pictures


@compiled
def _draw_changed(
    codes: np.ndarray,
    drawn: np.ndarray,
    pictures: np.ndarray,
    bounds: np.ndarray,
    size_of_tile: np.ndarray,
    patches: np.ndarray,
) -> None:
    """Copy the patch of each (game, tile) whose code differs from the one ``drawn``, and note it."""
    for g in range(codes.shape[0]):
        for tile in range(codes.shape[1]):
            code = codes[g, tile]
            if code == drawn[g, tile]:
                continue
            y0, y1, x0, x1 = bounds[tile, 0], bounds[tile, 1], bounds[tile, 2], bounds[tile, 3]
            patch = patches[size_of_tile[tile], code]
            pictures[g, y0:y1, x0:x1] = patch[: y1 - y0, : x1 - x0]
            drawn[g, tile] = code


def shrink(master: np.ndarray, h: int, w: int, channels: int) -> np.ndarray:
    img = master[:, :, 0] if channels == 1 else master
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


__all__ = ["MosaicRenderer", "Palette", "TileLayout", "WindowLayout", "grey_palette"]
