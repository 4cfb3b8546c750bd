"""What the robots see (SPEC section 2): hidden status, the map, the 84 x 84 frames, the stack."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from helpers import ACT, set_state

import envs
from envs.game import BatchedMilkFactory
from envs.render import tile_edges
from envs.validation import ConfigError

# Four games of three-agent that differ only in the pick-up robots' status:
#   0 idle/idle, 1 busy/idle, 2 failed/idle, 3 failed and carrying/busy.
POS = [(2, 1), (3, 3), (2, 3)]
CARRYING = [[False, False], [True, False], [False, False], [True, True]]
FAILED = [[False, False], [False, False], [True, False], [True, False]]


def status_batch(**overrides) -> BatchedMilkFactory:
    """The four games above, observed once (the stacks hold their first picture)."""
    cfg = envs.make_config("three-agent", error_rate=0.0, **overrides)
    game = BatchedMilkFactory(cfg, len(CARRYING))
    game.reset_games(range(len(CARRYING)), [np.random.default_rng(g) for g in range(len(CARRYING))])
    for g, (carrying, failed) in enumerate(zip(CARRYING, FAILED, strict=True)):
        set_state(game.engine, POS, carrying=carrying, failed=failed, bottles=[0, 1], game=g)
    return game


def pictures(**overrides) -> np.ndarray:
    """The latest picture of each of the four games."""
    game = status_batch(**overrides)
    stack = game.observe()
    if game.config.observation == "pixels" and game.config.comm_map == "separate":
        return stack[:, :, -1]  # (G, 1 + M, F, F)
    return stack[:, -1]


def tile_box(cfg, row: int, col: int, band: int = 0) -> tuple[slice, slice]:
    ys, xs = tile_edges(cfg.height + band, cfg.frame_size), tile_edges(cfg.width, cfg.frame_size)
    return slice(ys[row], ys[row + 1]), slice(xs[col], xs[col + 1])


def centre(frame: np.ndarray, cfg, row: int, col: int, band: int = 0) -> int:
    ys, xs = tile_box(cfg, row, col, band)
    return int(frame[(ys.start + ys.stop) // 2, (xs.start + xs.stop) // 2])


# -- status is hidden from the robots' looks; the map shows it ------------------------------------


def test_status_never_changes_the_picture_without_a_map():
    frames = pictures(comm_map="none")
    for g in range(1, 4):
        np.testing.assert_array_equal(frames[g], frames[0])


def test_holder_status_changes_only_the_band():
    cfg = envs.make_config("three-agent", comm_map="holder")
    frames = pictures(comm_map="holder")
    band_top = tile_edges(cfg.height + cfg.band_rows, cfg.frame_size)[cfg.height]
    grid, band = frames[:, :band_top], frames[:, band_top:]
    for g in range(1, 4):
        np.testing.assert_array_equal(grid[g], grid[0])  # the robots look the same whatever their status
    for a in range(4):
        for b in range(a + 1, 4):
            assert not np.array_equal(band[a], band[b]), (a, b)  # every status vector has its own band


def test_blank_holder_is_the_holder_picture_with_an_empty_band_whatever_the_status():
    """The control of the holder's scale: its picture when every robot is idle, in every game."""
    blank, holder = pictures(comm_map="blank"), pictures(comm_map="holder")
    assert blank.shape == holder.shape
    for g in range(4):
        np.testing.assert_array_equal(blank[g], holder[0])  # game 0: all idle, so the holder's band is empty
    assert not np.array_equal(holder[1], holder[0])


@pytest.mark.parametrize("comm_map", ["none", "blank", "holder", "separate", "vector"])
@pytest.mark.parametrize("algo", ["a3c", "vma3c", "ppo", "vmappo"])
def test_an_algo_without_the_map_takes_none_or_blank_and_one_with_it_a_status_map(algo, comm_map):
    """Every learner meets every channel, under the algo that names the pair; the other pairings are refused in one
    line naming the map and the algo (blank: A3C's or PPO's control, the band with nothing in it)."""
    from vmap_cli.store.config import resolve

    def resolved():
        return resolve(cli_values={"run": {"algo": algo}, "game": {"comm_map": comm_map}})

    with_map = algo in ("vma3c", "vmappo")
    if with_map == (comm_map in ("holder", "separate", "vector")):
        config = resolved()
        assert config.game.comm_map == comm_map and config.learner.learner == ("ppo" if "ppo" in algo else "a2c")
        assert config.game.band_rows == (1 if comm_map in ("blank", "holder") else 0)
        return
    said = f"{algo.upper()} needs a map" if with_map else f"{algo.upper()} sees no map"
    with pytest.raises(ConfigError, match=f"comm_map='{comm_map}' for algo.*{algo}.*{said}"):
        resolved()


def test_holder_slot_i_shows_robot_i():
    cfg = envs.make_config("three-agent", comm_map="holder")
    frames = pictures(comm_map="holder")
    slot = [tile_box(cfg, cfg.height, i, cfg.band_rows) for i in range(cfg.width)]
    empty = frames[0][slot[0]]
    assert not empty.any()
    assert not np.array_equal(frames[1][slot[0]], empty)  # robot 0 busy
    np.testing.assert_array_equal(frames[1][slot[1]], empty)  # robot 1 idle
    assert not np.array_equal(frames[2][slot[0]], frames[1][slot[0]])  # failed is not busy
    np.testing.assert_array_equal(frames[3][slot[0]], frames[2][slot[0]])  # failed wins over busy
    np.testing.assert_array_equal(frames[3][slot[1]], frames[1][slot[0]])  # robot 1 busy: the same icon
    for i in range(cfg.n_mapped, cfg.width):  # no slots for unmapped robots (condensed rule)
        for g in range(4):
            assert not frames[g][slot[i]].any()  # black, as the empty slot


def test_status_on_robots_ablation_draws_status_into_the_robot():
    cfg = envs.make_config("three-agent", comm_map="holder", status_on_robots=True)
    frames = pictures(comm_map="holder", status_on_robots=True)
    robot0 = tile_box(cfg, *POS[0], band=cfg.band_rows)
    idle, busy, failed = frames[0][robot0], frames[1][robot0], frames[2][robot0]
    assert not np.array_equal(idle, busy)
    assert not np.array_equal(idle, failed)
    assert not np.array_equal(busy, failed)
    robot1 = tile_box(cfg, *POS[1], band=cfg.band_rows)
    np.testing.assert_array_equal(frames[0][robot1], frames[2][robot1])  # robot 1 is idle in both


def test_status_on_robots_without_map_changes_the_robot_pixels():
    """Robot 0 busy (game 1): its own tile changes and nothing else; failed (game 2): the mechanic's too
    (busy with a repair to do), and nothing else in the picture."""
    cfg = envs.make_config("three-agent", comm_map="none", status_on_robots=True)
    frames = pictures(comm_map="none", status_on_robots=True)
    for game, changed in ((1, [POS[0]]), (2, [POS[0], POS[2]])):
        inside = np.zeros(frames[0].shape, bool)
        for tile in changed:
            inside[tile_box(cfg, *tile)] = True
            assert not np.array_equal(frames[0][tile_box(cfg, *tile)], frames[game][tile_box(cfg, *tile)])
        np.testing.assert_array_equal(frames[0][~inside], frames[game][~inside])


def test_separate_maps_change_with_status_the_grid_picture_does_not():
    frames = pictures(comm_map="separate")  # (G, 1 + M, F, F)
    assert frames.shape[1] == 3
    for g in range(1, 4):
        np.testing.assert_array_equal(frames[g, 0], frames[0, 0])
    assert not np.array_equal(frames[1, 1], frames[0, 1])  # robot 0: busy vs idle
    assert not np.array_equal(frames[2, 1], frames[0, 1])  # failed vs idle
    assert not np.array_equal(frames[2, 1], frames[1, 1])  # failed vs busy
    np.testing.assert_array_equal(frames[1, 2], frames[0, 2])  # robot 1 idle in both
    assert not np.array_equal(frames[3, 2], frames[0, 2])  # robot 1 busy
    assert not frames[0, 1].any()  # an idle robot's map is empty (black)


def test_separate_grid_picture_is_the_none_picture():
    np.testing.assert_array_equal(pictures(comm_map="separate")[:, 0], pictures(comm_map="none"))


def test_map_all_maps_the_mechanic_too():
    cfg = envs.make_config("three-agent", comm_map="holder", map_all=True)
    assert cfg.n_mapped == 3
    frames = pictures(comm_map="holder", map_all=True)
    slot2 = tile_box(cfg, cfg.height, 2, cfg.band_rows)
    np.testing.assert_array_equal(frames[1][slot2], frames[0][slot2])  # nobody failed: mechanic idle
    assert not np.array_equal(frames[2][slot2], frames[0][slot2])  # a repair to do


@pytest.mark.parametrize("comm_map", ["none", "holder", "separate", "blank"])
def test_grid_observation_hides_status_except_in_the_map_planes(comm_map):
    planes = pictures(comm_map=comm_map, observation="grid")  # (G, C, H, W)
    n_robots = 3
    for g in range(1, 4):
        np.testing.assert_array_equal(planes[g, : 2 + n_robots], planes[0, : 2 + n_robots])
    if comm_map in ("none", "blank"):
        assert planes.shape[1] == 2 + n_robots
        np.testing.assert_array_equal(planes[1], planes[0])
    else:
        assert not np.array_equal(planes[1], planes[0])
        assert not np.array_equal(planes[2], planes[1])


# The four games' statuses as the vector channel's one-hot entries (idle, busy, failed, repairing a robot).
ONE_HOT = [
    [1, 0, 0, 0, 1, 0, 0, 0],
    [0, 1, 0, 0, 1, 0, 0, 0],
    [0, 0, 1, 0, 1, 0, 0, 0],
    [0, 0, 1, 0, 0, 1, 0, 0],  # failed while carrying reads failed, as the holder's icon does
]


def test_vector_frames_are_the_none_picture_and_a_row_of_the_one_hot_status():
    cfg = envs.make_config("three-agent", comm_map="vector")
    frames = pictures(comm_map="vector")
    assert frames.shape == (4, cfg.frame_size + 1, cfg.frame_size) and cfg.status_vector_size == 8
    np.testing.assert_array_equal(frames[:, : cfg.frame_size], pictures(comm_map="none"))
    row = frames[:, cfg.frame_size]
    np.testing.assert_array_equal(row[:, :8], np.array(ONE_HOT, dtype=np.uint8) * 255)
    assert not row[:, 8:].any()


def test_vector_grid_observation_has_one_status_plane_and_no_map_planes():
    planes = pictures(comm_map="vector", observation="grid")
    none = pictures(comm_map="none", observation="grid")
    assert planes.shape[1] == none.shape[1] + 1
    np.testing.assert_array_equal(planes[:, :-1], none)
    np.testing.assert_array_equal(planes[:, -1].reshape(4, -1)[:, :8], ONE_HOT)
    assert not planes[:, -1].reshape(4, -1)[:, 8:].any()


def test_vector_with_map_all_says_the_mechanic_is_repairing():
    row = pictures(comm_map="vector", map_all=True)[:, -1, :12]
    mechanic = row[:, 8:12] // 255
    np.testing.assert_array_equal(mechanic, [[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 1]])


def test_vector_is_vma3cs_and_a3c_refuses_it():
    from vmap_cli.store.config import resolve

    assert resolve(cli_values={"run": {"algo": "vma3c"}, "game": {"comm_map": "vector"}}).game.comm_map == "vector"
    with pytest.raises(ConfigError, match="A3C sees no map"):
        resolve(cli_values={"run": {"algo": "a3c"}, "game": {"comm_map": "vector"}})


def test_grid_observation_planes():
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", observation="grid", comm_map="holder")
    env.reset(seed=0)
    engine = env.unwrapped.game.engine
    set_state(engine, [(2, 1), (3, 3)], carrying=[True], bottles=[4])
    obs, *_ = env.step(np.array([ACT, ACT]))
    planes = obs[-1]
    assert planes[0].sum() == 1 and planes[0, 0, 4] == 1  # the bottle, on the belt
    assert planes[1].sum() == 1 and planes[1, 4, 2] == 1  # the box
    assert planes[2].sum() == 1 and planes[2, 2, 1] == 1  # robot 0
    assert planes[3].sum() == 1 and planes[3, 3, 3] == 1  # robot 1
    assert planes[4].all() and not planes[5].any()  # robot 0 busy, not failed
    for _ in range(3):
        obs, *_ = env.step(np.array([ACT, ACT]))  # step 3 moves the bottle past the edge
    assert engine.bottles[0, 0] == 5
    assert not obs[-1, 0].any()  # the invisible column is not drawn


# -- the 84 x 84 frames: every object keeps its own grey level ---------------------------------


def frame_of(preset, pos, bottles, carrying=None, failed=None, comm_map="holder", **overrides):
    env = gymnasium.make("MilkFactory-v0", preset=preset, comm_map=comm_map, error_rate=0.0, **overrides)
    env.reset(seed=0)
    engine = env.unwrapped.game.engine
    set_state(engine, pos, carrying=carrying, failed=failed, bottles=bottles)
    env.unwrapped.game.observer.reset([0])  # the next picture starts the stack afresh
    obs = env.unwrapped.game.observe()[0]
    return env.unwrapped.config, obs[-1]


@pytest.mark.parametrize(
    ("preset", "overrides", "pos", "bottles"),
    [
        ("two-agent", {}, [(2, 1), (3, 3)], [2]),
        ("three-agent", {}, [(2, 1), (3, 3), (2, 3)], [2, 3]),
        (
            None,
            dict(width=7, height=6, n_pickup=3, n_mechanic=2, n_bottles=3, boxes=((5, 0), (5, 3), (5, 6))),
            [(2, 1), (2, 3), (3, 5), (4, 2), (3, 0)],
            [1, 3, 5],
        ),
        ("four-agent", {}, [(2, 1), (3, 3), (2, 3), (1, 0)], [1, 2, 3]),
        ("six-agent", {}, [(1, 0), (1, 2), (2, 4), (3, 6), (2, 1), (3, 3)], [0, 2, 4, 6]),
        (
            "ten-agent",
            {},
            [(1, 0), (1, 2), (1, 4), (1, 6), (1, 8), (2, 1), (2, 3), (3, 5), (4, 7), (3, 0)],
            [0, 1, 2, 3, 4, 5],
        ),
    ],
)
def test_every_object_has_a_distinct_grey_level(preset, overrides, pos, bottles):
    cfg, frame = frame_of(preset, pos, bottles, **overrides)
    assert frame.shape == (84, 84) and frame.dtype == np.uint8
    band = cfg.band_rows
    robots = [centre(frame, cfg, r, c, band) for r, c in pos]
    assert len(set(robots)) == len(robots), robots  # robot i can be told from robot j
    robot_tiles = set(map(tuple, pos))
    floor = [(r, c) for r in range(1, cfg.height) for c in range(cfg.width)]
    free = [t for t in floor if t not in robot_tiles and t not in cfg.boxes]
    floors = {centre(frame, cfg, r, c, band) for r, c in free}
    boxes = {centre(frame, cfg, r, c, band) for r, c in cfg.boxes if (r, c) not in robot_tiles}
    with_bottle = {centre(frame, cfg, 0, c, band) for c in bottles}
    belts = {centre(frame, cfg, 0, c, band) for c in range(cfg.width) if c not in bottles}
    kinds = [floors, boxes, with_bottle, belts]
    assert all(len(k) == 1 for k in kinds), kinds  # one level per kind of tile
    levels = [k.pop() for k in kinds] + robots
    assert len(set(levels)) == len(levels), levels


def test_a_robot_on_a_box_looks_like_the_robot():
    _, frame = frame_of("two-agent", [(2, 1), (3, 3)], [2])
    cfg, on_box = frame_of("two-agent", [(4, 2), (3, 3)], [2])
    band = cfg.band_rows
    assert centre(on_box, cfg, 4, 2, band) == centre(frame, cfg, 2, 1, band)
    assert centre(on_box, cfg, 4, 2, band) != centre(frame, cfg, 4, 2, band)


def test_band_icons_differ_from_the_empty_slot():
    pos, bottles = [(2, 1), (3, 3)], [2]
    cfg, idle = frame_of("two-agent", pos, bottles)
    _, busy = frame_of("two-agent", pos, bottles, carrying=[True])
    _, failed = frame_of("two-agent", pos, bottles, failed=[True])
    slot = tile_box(cfg, cfg.height, 0, cfg.band_rows)
    empty, bottle, question = idle[slot], busy[slot], failed[slot]
    assert not empty.any()  # the empty slot is black
    assert bottle.max() > 100 and question.max() > 100  # icons are bright on it
    assert not np.array_equal(bottle, question)
    assert np.abs(bottle.astype(int) - question.astype(int)).sum() > 10 * 255


def test_colour_render_is_a_bigger_rgb_image():
    env = gymnasium.make("MilkFactory-v0", preset="three-agent", render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    assert image.shape[0] > 84 and image.shape[1] > 84
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 8  # in colour, not grey
    env.step(env.action_space.sample())
    assert env.render().shape == image.shape
    assert gymnasium.make("MilkFactory-v0").unwrapped.render() is None  # no render_mode: nothing


def test_vector_render_gives_one_image_per_game():
    vec = envs.make_vec(2, render_mode="rgb_array")
    vec.reset(seed=0)
    images = vec.render()
    assert len(images) == 2 and images[0].shape[2] == 3
    assert not np.array_equal(images[0], images[1])  # different start positions


# -- the frame stack -------------------------------------------------------------------------------


@pytest.mark.parametrize(("comm_map", "axis"), [("holder", 0), ("none", 0), ("separate", 1)])
def test_reset_fills_the_stack_with_the_first_picture_then_it_shifts(comm_map, axis):
    env = gymnasium.make("MilkFactory-v0", preset="three-agent", comm_map=comm_map)
    obs, _ = env.reset(seed=0)
    frames = np.moveaxis(obs, axis, 0)
    assert frames.shape[0] == 4
    for k in range(1, 4):
        np.testing.assert_array_equal(frames[k], frames[0])
    rng = np.random.default_rng(0)
    history = [frames[0]]
    for _ in range(12):
        obs, *_ = env.step(rng.integers(0, 5, size=3))
        frames = np.moveaxis(obs, axis, 0)
        history.append(frames[-1])
        np.testing.assert_array_equal(frames, np.stack(([history[0]] * 4 + history)[-4:]))
    assert any(not np.array_equal(history[k], history[0]) for k in range(1, 13))


def test_frame_stack_is_a_parameter():
    env = gymnasium.make("MilkFactory-v0", frame_stack=2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 84, 84)
