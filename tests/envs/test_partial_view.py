"""observation_radius: each robot's egocentric window of the grid planes or its own picture, walls beyond the
factory, the map whole; the Gymnasium and PettingZoo checkers on it, and each PettingZoo agent observing its own
window."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers import make_engine, set_state
from pettingzoo.test import parallel_api_test

import envs
from envs.config import make_config
from envs.engine import BUSY, FAILED, IDLE, MilkFactoryEngine
from envs.observe import Observer, grid_planes, observation_shape, status_one_hot
from envs.render import SLOT_BUSY, SLOT_EMPTY, SLOT_FAILED, WALL, TileLayout, WindowLayout, grey_palette
from envs.validation import ConfigError

CASES = [
    (preset, comm_map, radius)
    for preset in ("two-agent", "three-agent", "six-agent")
    for comm_map in ("none", "holder", "vector")
    for radius in (1, 2)
    if (preset, comm_map, radius) != ("six-agent", "vector", 1)  # 16 entries do not fit 3 x 3 (refused, below)
]


PIXEL_CASES = [
    (preset, comm_map, radius)
    for preset in ("two-agent", "three-agent", "ten-agent")
    for comm_map in ("none", "holder", "blank", "vector")
    for radius in (1, 2)
]


@pytest.mark.parametrize(("preset", "comm_map", "radius", "observation"), [
    *[(*case, "grid") for case in CASES], *[(*case, "pixels") for case in PIXEL_CASES]
])  # fmt: skip
def test_the_checkers_pass_on_partial_views(preset, comm_map, radius, observation):
    kwargs = dict(preset=preset, comm_map=comm_map, observation=observation, observation_radius=radius)
    env = gymnasium.make("MilkFactory-v0", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    parallel_api_test(envs.parallel_env(**kwargs), num_cycles=30)


def views_of(preset: str, pos, status=None, carrying=None, **overrides) -> tuple[np.ndarray, np.ndarray]:
    """(N, C, K, K) windows of one hand-built game, and its whole-factory planes (C - 1 or C - 2, H, W)."""
    engine = make_engine(preset, **overrides)
    set_state(engine, pos, carrying=carrying)
    cfg = engine.config
    status = np.array([status or [IDLE] * cfg.n_robots])
    whole = Observer(cfg.replace(observation_radius=0), 1)._planes(engine, status)[0]
    views = Observer(cfg, 1).observe(engine, status)[0, :, -1]
    return views, whole


def test_a_window_is_the_factory_around_its_robot_with_wall_beyond_it():
    views, whole = views_of(
        "three-agent", [(1, 0), (3, 3), (4, 4)], comm_map="none", observation="grid", observation_radius=1
    )
    assert views.shape == (3, 5 + 1, 3, 3)  # bottles, boxes, 3 robots, wall
    wall = views[:, -1]
    # robot 0 at (1, 0): the column left of it is outside the factory; robot 2 at (4, 4) in a corner
    assert wall[0].tolist() == [[1, 0, 0], [1, 0, 0], [1, 0, 0]]
    assert wall[2].tolist() == [[0, 0, 1], [0, 0, 1], [1, 1, 1]]
    assert wall[1].sum() == 0
    for robot, (row, col) in enumerate([(1, 0), (3, 3), (4, 4)]):
        assert views[robot, 2 + robot, 1, 1] == 1  # itself, at the centre
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = row + dr, col + dc
                if 0 <= r < 5 and 0 <= c < 5:
                    assert np.array_equal(views[robot, :-1, 1 + dr, 1 + dc], whole[:, r, c])
    # robot 1 sees robot 2 at its lower right; robot 0 sees neither
    assert views[1, 4, 2, 2] == 1 and views[0, 3:5].sum() == 0


def test_the_map_is_whole_in_every_window_and_a_far_robots_status_is_seen_through_it_alone():
    status = [FAILED, BUSY, IDLE]
    views, _ = views_of(
        "three-agent",
        [(1, 0), (4, 4), (2, 2)],
        status=status,
        carrying=[False, True],
        comm_map="holder",
        observation="grid",
        observation_radius=1,
    )
    planes = 2 + 3  # the map's: busy and failed of each pick-up robot (the condensed rule)
    for robot in range(3):
        assert (views[robot, planes] == 0).all() and (views[robot, planes + 1] == 1).all()  # pick-up 0 failed
        assert (views[robot, planes + 2] == 1).all() and (views[robot, planes + 3] == 0).all()  # pick-up 1 busy
    assert views[1, 2].sum() == 0  # pick-up 1 at (4, 4) cannot see pick-up 0 at (1, 0): only its icon


def test_the_vector_entries_fill_the_first_cells_of_every_window():
    views, _ = views_of(
        "two-agent", [(1, 0), (3, 2)], status=[FAILED, IDLE], comm_map="vector", observation="grid",
        observation_radius=1,
    )  # fmt: skip
    entries = views[:, -1].reshape(2, -1)
    assert entries[:, :4].tolist() == [[0, 0, 1, 0]] * 2  # idle, busy, failed, repairing
    assert entries[:, 4:].sum() == 0


def test_the_stack_and_the_spaces_follow_the_robots():
    cfg = make_config("three-agent", observation="grid", observation_radius=2, comm_map="holder")
    assert observation_shape(cfg) == (3, 4, grid_planes(cfg), 5, 5) and grid_planes(cfg) == 2 + 3 + 4 + 1
    env = envs.MilkFactoryVectorEnv(2, config=cfg)
    obs, _ = env.reset(seed=0)
    assert all(np.array_equal(obs[:, :, 0], obs[:, :, s]) for s in range(4))  # a fresh stack: the first picture
    rng = np.random.default_rng(0)
    for _ in range(5):
        before = obs.copy()
        obs, *_ = env.step(rng.integers(0, 5, size=(2, 3)))
        assert np.array_equal(obs[:, :, :-1], before[:, :, 1:])  # each robot's own stack shifts
    assert env.observation_space.contains(obs)


def test_each_pettingzoo_agent_observes_its_own_window():
    env = envs.parallel_env(preset="three-agent", observation="grid", observation_radius=1, error_rate=0.05)
    obs, _ = env.reset(seed=3)
    whole = env.state()
    assert whole.shape == (3, 4, 10, 3, 3)
    for i, agent in enumerate(env.possible_agents):
        assert obs[agent].shape == env.observation_space(agent).shape == (4, 10, 3, 3)
        assert np.array_equal(obs[agent], whole[i])
    assert not np.array_equal(obs["pickup_0"], obs["pickup_1"])


def pictures_of(preset: str, pos, status, carrying=None, **overrides) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each robot's latest picture (N, F, F) of one hand-built game, its window's tile codes (N, tiles) and the
    whole factory's (H, W)."""
    engine = make_engine(preset, **overrides)
    set_state(engine, pos, carrying=carrying)
    cfg = engine.config
    status = np.array([status])
    pictures = Observer(cfg, 1).observe(engine, status)[0, :, -1]
    factory = TileLayout(cfg, band_rows=0).codes(engine, status)[0].reshape(cfg.height, cfg.width)
    return pictures, WindowLayout(cfg).codes(engine, status), factory


def tile_centre(picture: np.ndarray, cfg, tile: int) -> int:
    """The grey level at the centre of tile ``tile`` (row-major) of a robot's own picture."""
    rows, cols = cfg.view_side + cfg.view_band_rows, cfg.view_side
    row, col = divmod(tile, cols)
    f = cfg.frame_size
    return int(picture[int((row + 0.5) * f / rows), int((col + 0.5) * f / cols)])


def test_a_pixel_window_draws_the_factory_around_its_robot_with_wall_beyond_it_and_the_band_whole():
    pos, status = [(1, 0), (4, 4), (2, 2)], [FAILED, BUSY, IDLE]
    overrides = dict(comm_map="holder", observation_radius=1)
    pictures, codes, factory = pictures_of("three-agent", pos, status, carrying=[False, True], **overrides)
    cfg = make_config("three-agent", **overrides)
    assert pictures.shape == (3, 84, 84) and cfg.view_band_rows == 1  # 2 slots in a row of 3
    for robot, (row, col) in enumerate(pos):
        window = codes[robot, :9].reshape(3, 3)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = row + dr, col + dc
                inside = 0 <= r < cfg.height and 0 <= c < cfg.width
                assert window[1 + dr, 1 + dc] == (factory[r, c] if inside else WALL)
        assert codes[robot, 9:].tolist() == [SLOT_FAILED, SLOT_BUSY, SLOT_EMPTY]  # the band: failed, busy
    palette = grey_palette(cfg.n_pickup, cfg.n_mechanic)
    others = [palette.floor, palette.belt, palette.box, palette.box_inner, palette.band, palette.bottle]
    assert palette.wall not in [*others, *palette.pickups, *palette.mechanics]  # the wall has a grey of its own
    assert tile_centre(pictures[0], cfg, 3) == palette.wall[0]  # left of pick-up 0 at (1, 0): outside
    assert tile_centre(pictures[1], cfg, 8) == palette.wall[0]  # below right of pick-up 1 in a corner
    for robot in range(3):  # every robot at its window's centre, in its own grey level
        own = palette.pickups[robot] if robot < cfg.n_pickup else palette.mechanics[robot - cfg.n_pickup]
        assert tile_centre(pictures[robot], cfg, 4) == own[0]
    band = [tile_centre(pictures[robot], cfg, 9) for robot in range(3)]
    assert len(set(band)) == 1 and band[0] != palette.band[0]  # pick-up 0's '?' in every robot's band


def test_each_robot_stacks_its_own_pictures():
    cfg = make_config("three-agent", comm_map="vector", observation_radius=2)
    assert observation_shape(cfg) == (3, 4, 85, 84)
    env = envs.MilkFactoryVectorEnv(2, config=cfg)
    obs, _ = env.reset(seed=0)
    assert all(np.array_equal(obs[:, :, 0], obs[:, :, s]) for s in range(4))
    rng = np.random.default_rng(0)
    for _ in range(5):
        before = obs.copy()
        obs, *_ = env.step(rng.integers(0, 5, size=(2, 3)))
        assert np.array_equal(obs[:, :, :-1], before[:, :, 1:])


TWO_GAMES = dict(  # two hand-built games of three-agent, apart in every robot's place and status
    pos=[[(1, 0), (3, 3), (4, 4)], [(2, 2), (1, 4), (3, 0)]],
    carrying=[[True, False], [False, False]],
    failed=[[False, False], [False, True]],
)


def two_games(**overrides) -> tuple[MilkFactoryEngine, np.ndarray]:
    """A two-game three-agent engine in the TWO_GAMES states, and its status."""
    engine = make_engine("three-agent", num_games=2, **overrides)
    for game in range(2):
        set_state(engine, TWO_GAMES["pos"][game], TWO_GAMES["carrying"][game], TWO_GAMES["failed"][game], game=game)
    return engine, engine.status()


@pytest.mark.parametrize("comm_map", ["holder", "vector"])
def test_each_game_s_robots_get_their_own_pictures_and_status_rows_in_order(comm_map):
    """A batch of games draws what one game alone draws, game by game and robot by robot."""
    engine, status = two_games(comm_map=comm_map, observation_radius=1)
    cfg = engine.config
    batch = Observer(cfg, 2).observe(engine, status)[:, :, -1]
    assert not np.array_equal(batch[0], batch[1])
    for game in range(2):
        alone = make_engine("three-agent", comm_map=comm_map, observation_radius=1)
        set_state(alone, TWO_GAMES["pos"][game], TWO_GAMES["carrying"][game], TWO_GAMES["failed"][game])
        assert np.array_equal(batch[game], Observer(cfg, 1).observe(alone, alone.status())[0, :, -1])
        if comm_map == "vector":
            rows = batch[game, :, -1, : cfg.status_vector_size]
            assert (rows == status_one_hot(cfg, status)[game] * 255).all()  # the same row in each robot's picture


def test_a_reset_redraws_every_picture_of_its_games_and_no_other():
    engine, status = two_games(comm_map="holder", observation_radius=1)
    cfg = engine.config
    observer = Observer(cfg, 2)
    drawn = observer.observe(engine, status)[:, :, -1].copy()
    observer.renderer.pictures[...] = 77  # a stale picture wherever a tile is not redrawn
    observer.reset([1])
    latest = observer.observe(engine, status)[:, :, -1]
    assert np.array_equal(latest[1], drawn[1])  # all three of game 1's robots drawn afresh
    assert (latest[0] == 77).all()  # game 0 unchanged since its last picture: nothing redrawn
    observer.load_state_dict(observer.state_dict())
    observer.reset([0, 1])
    assert np.array_equal(observer.observe(engine, status)[:, :, -1], drawn)


@pytest.mark.parametrize(
    ("overrides", "named"),
    [
        (
            {"observation_radius": 1, "comm_map": "separate"},
            "invalid comm_map='separate': 'separate' draws one map picture per robot",
        ),
        ({"observation_radius": 1, "frame_size": 12}, "invalid frame_size=12: must be >= 16"),
        ({"observation_radius": 1, "frame_size": 16}, "invalid frame_size=16: must be >= 20 .the pixel network"),
        ({"observation_radius": -1, "observation": "grid"}, "invalid observation_radius=-1"),
        (
            {"observation_radius": 1, "observation": "grid", "comm_map": "vector", "map_all": True},
            "invalid observation_radius=1: comm_map 'vector' needs a view of 12 cells",
        ),
    ],
)
def test_partial_views_that_cannot_be_drawn_are_refused_naming_the_value(overrides, named):
    with pytest.raises(ConfigError, match=named.replace("(", r"\(").replace("'", "'")):
        make_config("three-agent", **overrides)
