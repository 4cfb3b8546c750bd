"""The people's colour view of a game (``render_mode="rgb_array"``): the agents' mosaic drawn at the master tile
size in colour, the status band always shown, a score header above; for videos and logs, never for the agents."""

from __future__ import annotations

import cv2
import numpy as np

from envs.config import GameConfig
from envs.engine import MilkFactoryEngine
from envs.render import MASTER, MosaicRenderer, Palette, TileLayout

_PICKUP_COLOURS = ((40, 110, 230), (40, 170, 80), (150, 60, 200), (0, 170, 170), (200, 60, 120))
_MECHANIC_COLOURS = ((240, 140, 20), (200, 40, 40), (120, 80, 20))


def colour_palette(n_pickup: int, n_mechanic: int) -> Palette:
    """The people's palette, used for videos and logs only."""
    return Palette(
        floor=(205, 205, 200),
        belt=(70, 70, 75),
        belt_mark=(230, 200, 40),
        bottle=(250, 250, 250),
        bottle_cap=(40, 90, 220),
        box=(160, 110, 60),
        box_inner=(110, 70, 35),
        band=(25, 25, 30),
        wall=(120, 120, 125),
        question=(250, 60, 60),
        wrench=(240, 140, 20),
        pickups=tuple(_PICKUP_COLOURS[i % len(_PICKUP_COLOURS)] for i in range(n_pickup)),
        mechanics=tuple(_MECHANIC_COLOURS[i % len(_MECHANIC_COLOURS)] for i in range(n_mechanic)),
        labels=True,
    )


HEADER = 36


def colour_frame(engine: MilkFactoryEngine, game: int, renderer: MosaicRenderer, status: np.ndarray) -> np.ndarray:
    """The colour picture of one game: grid, status band (always shown) and a score header."""
    body = renderer.update(renderer.layout.codes(engine, status)[game : game + 1])[0]
    header = np.full((HEADER, body.shape[1], 3), 245, dtype=np.uint8)
    text = f"step {int(engine.t[game])}  score {engine.score[game]:.0f}"
    cv2.putText(header, text, (8, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (20, 20, 20), 2, cv2.LINE_AA)
    return np.concatenate([header, body], axis=0)


def colour_renderer(cfg: GameConfig) -> MosaicRenderer:
    """A one-game colour renderer at the master tile size, with the status band always on."""
    layout = TileLayout(cfg, band_rows=cfg.map_rows)
    return MosaicRenderer(
        layout,
        colour_palette(cfg.n_pickup, cfg.n_mechanic),
        layout.rows * MASTER,
        cfg.width * MASTER,
        channels=3,
        num_games=1,
    )


__all__ = ["colour_frame", "colour_palette", "colour_renderer"]
