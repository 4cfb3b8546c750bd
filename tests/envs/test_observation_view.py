"""The observation as a person sees it in Foxglove: every image in its place, scaled, none lost."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from envs.observation_view import GAP, GAP_GREY, observation_picture
from envs.observe import observation_space

MODES = {
    "pixels holder": ("three-agent", {"comm_map": "holder"}),
    "pixels separate": ("three-agent", {"comm_map": "separate"}),
    "pixels vector": ("three-agent", {"comm_map": "vector"}),
    "pixels window": ("three-agent", {"comm_map": "holder", "observation_radius": 1}),
    "grid whole": ("three-agent", {"observation": "grid", "comm_map": "holder"}),
    "grid whole, not square": ("six-agent", {"observation": "grid", "comm_map": "holder"}),
    "grid window": ("three-agent", {"observation": "grid", "comm_map": "holder", "observation_radius": 2}),
}


def played_observation(cfg: envs.GameConfig) -> np.ndarray:
    """Game 0's observation after a few random steps (so the stack's frames differ)."""
    env = envs.MilkFactoryVectorEnv(1, config=cfg)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    env.close()
    return obs[0]


def image_boxes(picture: np.ndarray, rows: int, columns: int) -> list[list[tuple[slice, slice]]]:
    """Where each of a picture's (rows, columns) images lies, as (row slice, column slice)."""
    h = (picture.shape[0] + GAP) // rows - GAP
    w = (picture.shape[1] + GAP) // columns - GAP
    tops, lefts = range(0, rows * (h + GAP), h + GAP), range(0, columns * (w + GAP), w + GAP)
    return [[(slice(t, t + h), slice(x, x + w)) for x in lefts] for t in tops]


def images_of(picture: np.ndarray, rows: int, columns: int) -> np.ndarray:
    """Cut a picture back into its (rows, columns, h, w) images."""
    return np.stack([np.stack([picture[box] for box in row]) for row in image_boxes(picture, rows, columns)])


@pytest.mark.parametrize("mode", MODES)
def test_every_image_is_in_its_place(mode: str) -> None:
    preset, overrides = MODES[mode]
    cfg = envs.make_config(preset, **overrides)
    obs = played_observation(cfg)
    picture = observation_picture(cfg, obs)
    assert picture.dtype == np.uint8 and picture.ndim == 2
    columns = obs.shape[-3]
    rows = int(np.prod(obs.shape[:-3]))
    images = images_of(picture, rows, columns)
    height, width = obs.shape[-2:]
    zoom = images.shape[-1] // width
    assert images.shape[-2:] == (height * zoom, width * zoom) and min(images.shape[-2:]) >= 48
    scale = 255 // int(observation_space(cfg).high.max())
    expected = (obs.reshape(rows, columns, height, width) * scale).repeat(zoom, axis=-2).repeat(zoom, axis=-1)
    np.testing.assert_array_equal(images, expected)
    in_an_image = np.zeros(picture.shape, dtype=bool)
    for box in (box for row in image_boxes(picture, rows, columns) for box in row):
        in_an_image[box] = True
    assert (picture[~in_an_image] == GAP_GREY).all()


def test_a_grid_has_a_row_per_frame_and_a_column_per_plane() -> None:
    """Three-agent's grid is 4 frames x 9 planes of 5 x 5 tiles, each enlarged 10 times to 50 x 50 px."""
    cfg = envs.make_config("three-agent", observation="grid", comm_map="holder")
    assert observation_picture(cfg, played_observation(cfg)).shape == (4 * 50 + 3 * GAP, 9 * 50 + 8 * GAP)


def test_a_grid_plane_is_white_where_set() -> None:
    cfg = envs.make_config("two-agent", observation="grid")
    picture = observation_picture(cfg, played_observation(cfg))
    assert set(np.unique(picture)) <= {0, GAP_GREY, 255} and (picture == 255).any()


def test_an_observation_of_another_game_is_refused() -> None:
    cfg = envs.make_config("two-agent")
    with pytest.raises(ValueError, match=r"observation of shape \(4, 84\), but this game's is \(4, 84, 84\)"):
        observation_picture(cfg, np.zeros((4, 84), dtype=np.uint8))
