"""One game's observation as one grey picture a person can read (the MCAP log's ``/eval/observation``).

Every observation mode ends in images (its last two axes): the stacked frames, the map
pictures, a grid's planes, each robot's window. Laid end to end they would be a strip
many times taller than wide, and a grid's 0/1 planes would look black. The picture puts
the axis just before the images across (a pixel stack's frames, or a grid's planes) and
every axis before that down (the map pictures, each robot's window, a grid's stacked
frames), scales the values to 0..255 and enlarges small grids, so Foxglove's image panel
shows what the network saw.
"""

from __future__ import annotations

import numpy as np

from envs.config import GameConfig
from envs.observe import observation_space

MIN_IMAGE_SIDE = 48
"""A grid's images are enlarged (nearest neighbour, a whole factor) to at least this many pixels a side."""
GAP = 2
"""Pixels between two images."""
GAP_GREY = 128
"""The gaps' grey: apart from the empty floor (0) and a set grid plane (255)."""


def observation_picture(cfg: GameConfig, observation: np.ndarray) -> np.ndarray:
    """(H, W) uint8: ``observation`` (one game's, of ``cfg``'s shape) as rows and columns of its images."""
    obs, space = np.asarray(observation), observation_space(cfg)
    if obs.shape != space.shape:
        raise ValueError(f"observation of shape {obs.shape}, but this game's is {space.shape}")
    high = int(space.high.max())
    height, width = obs.shape[-2:]
    zoom = max(1, -(-MIN_IMAGE_SIDE // min(height, width)))
    images = (obs.astype(np.uint16) * (255 // high)).astype(np.uint8)
    images = images.repeat(zoom, axis=-2).repeat(zoom, axis=-1)
    grid = images.reshape(-1, obs.shape[-3], height * zoom, width * zoom)  # (rows, columns, h, w)
    rows, columns, h, w = grid.shape
    picture = np.full((rows * (h + GAP) - GAP, columns * (w + GAP) - GAP), GAP_GREY, dtype=np.uint8)
    for r in range(rows):
        for c in range(columns):
            picture[r * (h + GAP) : r * (h + GAP) + h, c * (w + GAP) : c * (w + GAP) + w] = grid[r, c]
    return picture
