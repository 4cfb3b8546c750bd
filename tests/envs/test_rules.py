"""Each rule of SPEC section 1, on a hand-built state of the engine.

two-agent: robot 0 is the pick-up robot, robot 1 the mechanic, 5 x 5 tiles, box at (4, 2).
three-agent: robots 0 and 1 pick up, robot 2 is the mechanic, boxes at (4, 0) and (4, 4).
Unless a test says otherwise the error rate is 0, so nothing fails by chance.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from helpers import ACT, DOWN, LEFT, RIGHT, UP, make_engine, positions, set_state, step

import envs  # noqa: F401  (registers MilkFactory-v0)

PARK = (3, 4)  # a floor tile where the two-agent mechanic's act does nothing


# -- picking ---------------------------------------------------------------------------------


def test_pick_from_row_1_directly_below_the_bottle():
    e = make_engine()
    set_state(e, [(1, 2), PARK], bottles=[2])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [10.0, 0.0]
    assert e.carrying[0, 0]
    assert e.bottles[0, 0] == -1  # the picked bottle leaves the belt


@pytest.mark.parametrize("tile", [(1, 1), (1, 3), (2, 2), (3, 2)])
def test_no_pick_unless_directly_below_in_row_1(tile):
    e = make_engine()
    set_state(e, [tile, PARK], bottles=[2])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]
    assert not e.carrying[0, 0]
    assert e.bottles[0, 0] == 2


def test_no_pick_while_carrying():
    e = make_engine()
    set_state(e, [(1, 2), PARK], carrying=[True], bottles=[2])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]
    assert e.carrying[0, 0]
    assert e.bottles[0, 0] == 2  # the bottle stays on the belt


def test_no_pick_of_a_bottle_past_the_edge_or_already_picked():
    e = make_engine(width=5)
    for col in (5, -1):  # column width (invisible) and -1 (picked) are under no tile
        set_state(e, [(1, 4), PARK], bottles=[col])
        assert step(e, ACT, ACT)[0].tolist() == [0.0, 0.0]
        set_state(e, [(1, 0), PARK], bottles=[col])
        assert step(e, ACT, ACT)[0].tolist() == [0.0, 0.0]
        assert not e.carrying[0, 0]


def test_pick_takes_the_bottle_in_its_own_column_only():
    e = make_engine("three-agent")
    set_state(e, [(1, 1), (3, 3), (3, 2)], bottles=[0, 1])
    rewards, _ = step(e, ACT, ACT, ACT)
    assert rewards.tolist() == [10.0, 0.0, 0.0]
    assert e.bottles[0].tolist() == [0, -1]
    assert e.carrying[0].tolist() == [True, False]


# -- dropping ----------------------------------------------------------------------------------


def test_drop_on_a_box_while_carrying():
    e = make_engine()
    set_state(e, [(4, 2), PARK], carrying=[True], bottles=[-1])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [10.0, 0.0]
    assert not e.carrying[0, 0]


@pytest.mark.parametrize("tile", [(4, 1), (4, 3), (3, 2), (1, 2)])
def test_no_drop_off_a_box(tile):
    e = make_engine()
    set_state(e, [tile, PARK], carrying=[True], bottles=[-1])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]
    assert e.carrying[0, 0]


def test_no_drop_with_empty_hands():
    e = make_engine()
    set_state(e, [(4, 2), PARK], bottles=[0])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]
    assert not e.carrying[0, 0]


def test_drop_on_either_box_of_three_agent():
    e = make_engine("three-agent")
    set_state(e, [(4, 0), (4, 4), (2, 2)], carrying=[True, True], bottles=[-1, -1])
    rewards, _ = step(e, ACT, ACT, ACT)
    assert rewards.tolist() == [10.0, 10.0, 0.0]
    assert e.carrying[0].tolist() == [False, False]


# -- failed robots -----------------------------------------------------------------------------


@pytest.mark.parametrize("action", [LEFT, RIGHT, UP, DOWN, ACT])
def test_a_failed_robot_does_not_move(action):
    e = make_engine()
    set_state(e, [(2, 2), PARK], failed=[True], bottles=[0])
    rewards, _ = step(e, action, ACT)
    assert positions(e)[0] == (2, 2)
    assert rewards.tolist() == [0.0, 0.0]
    assert e.failed[0, 0]


def test_a_failed_robot_does_not_pick():
    e = make_engine()
    set_state(e, [(1, 2), PARK], failed=[True], bottles=[2])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]
    assert not e.carrying[0, 0]
    assert e.bottles[0, 0] == 2


def test_a_failed_robot_does_not_drop_and_keeps_its_bottle():
    e = make_engine()
    set_state(e, [(4, 2), PARK], carrying=[True], failed=[True], bottles=[-1])
    for _ in range(5):
        rewards, _ = step(e, ACT, ACT)
        assert rewards.tolist() == [0.0, 0.0]
        assert e.carrying[0, 0] and e.failed[0, 0]
    assert positions(e)[0] == (4, 2)


def test_a_failed_robot_still_blocks_moves():
    e = make_engine()
    set_state(e, [(2, 2), (2, 3)], failed=[True])
    step(e, UP, LEFT)
    assert positions(e) == [(2, 2), (2, 3)]


# -- repairs -------------------------------------------------------------------------------------


@pytest.mark.parametrize("mechanic", [(1, 2), (3, 2), (2, 1), (2, 3)])
def test_repair_when_4_adjacent(mechanic):
    e = make_engine()
    set_state(e, [(2, 2), mechanic], failed=[True])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 10.0]  # the mechanic earns the repair
    assert not e.failed[0, 0]
    assert positions(e) == [(2, 2), mechanic]


@pytest.mark.parametrize("mechanic", [(1, 1), (1, 3), (3, 1), (3, 3), (2, 4), (4, 2)])
def test_no_repair_diagonally_or_from_afar(mechanic):
    e = make_engine()
    set_state(e, [(2, 2), mechanic], failed=[True])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]
    assert e.failed[0, 0]


def test_no_repair_of_a_working_robot():
    e = make_engine()
    set_state(e, [(2, 2), (2, 3)])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0]


def test_repair_needs_the_act_action():
    e = make_engine()
    set_state(e, [(2, 2), (2, 3)], failed=[True])
    rewards, _ = step(e, ACT, RIGHT)
    assert rewards.tolist() == [0.0, 0.0]
    assert e.failed[0, 0]


def test_one_repair_per_act_lowest_index_first():
    e = make_engine("three-agent")
    set_state(e, [(2, 1), (2, 3), (2, 2)], failed=[True, True], bottles=[0, 1])
    rewards, _ = step(e, ACT, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0, 10.0]
    assert e.failed[0].tolist() == [False, True]
    rewards, _ = step(e, UP, ACT, ACT)  # pick-up 0 was repaired last step: it moves again
    assert rewards.tolist() == [0.0, 0.0, 10.0]
    assert e.failed[0].tolist() == [False, False]
    assert positions(e)[0] == (1, 1)


def test_repair_picks_the_adjacent_one_not_the_lowest_overall():
    e = make_engine("three-agent")
    set_state(e, [(4, 0), (2, 3), (2, 2)], failed=[True, True], bottles=[0, 1])
    rewards, _ = step(e, ACT, ACT, ACT)
    assert rewards.tolist() == [0.0, 0.0, 10.0]
    assert e.failed[0].tolist() == [True, False]


def test_two_mechanics_one_failed_robot_only_one_repair():
    e = make_engine(None, n_pickup=1, n_mechanic=2)
    set_state(e, [(2, 2), (2, 1), (2, 3)], failed=[True])
    rewards, _ = step(e, ACT, ACT, ACT)
    assert rewards.tolist() == [0.0, 10.0, 0.0]  # the first mechanic in index order repairs


def test_a_repaired_robot_acts_only_from_the_next_step():
    # Pick-up robots act before mechanics: the robot repaired this step ignored this step's action.
    e = make_engine()
    set_state(e, [(1, 2), (2, 2)], failed=[True], bottles=[2])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 10.0]
    assert not e.carrying[0, 0]
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [10.0, 0.0]


# -- moves ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("action", "to"), [(LEFT, (2, 1)), (RIGHT, (2, 3)), (UP, (1, 2)), (DOWN, (3, 2))])
def test_moves(action, to):
    e = make_engine()
    set_state(e, [(2, 2), PARK])
    step(e, action, ACT)
    assert positions(e) == [to, PARK]


@pytest.mark.parametrize(
    ("tile", "action"),
    [((2, 0), LEFT), ((2, 4), RIGHT), ((4, 1), DOWN), ((1, 1), UP), ((1, 0), LEFT), ((4, 4), RIGHT)],
)
def test_moves_into_an_edge_or_the_belt_do_nothing(tile, action):
    e = make_engine()
    set_state(e, [tile, (3, 2)])
    step(e, action, ACT)
    assert positions(e)[0] == tile
    assert (e.pos[0, :, 0] >= 1).all()


def test_mechanic_cannot_enter_the_belt_either():
    e = make_engine()
    set_state(e, [(3, 0), (1, 3)])
    step(e, ACT, UP)
    assert positions(e)[1] == (1, 3)


@pytest.mark.parametrize(
    ("mover", "other", "action"), [((2, 2), (2, 3), RIGHT), ((2, 2), (2, 1), LEFT), ((2, 2), (3, 2), DOWN)]
)
def test_moves_onto_another_robot_do_nothing(mover, other, action):
    e = make_engine()
    set_state(e, [mover, other])
    step(e, action, ACT)
    assert positions(e) == [mover, other]
    set_state(e, [other, mover])
    step(e, ACT, action)  # the mechanic is blocked by the pick-up robot too
    assert positions(e) == [other, mover]


def test_boxes_do_not_block():
    e = make_engine()
    set_state(e, [(3, 2), PARK])
    step(e, DOWN, ACT)
    assert positions(e)[0] == (4, 2)  # onto the box
    step(e, LEFT, ACT)
    assert positions(e)[0] == (4, 1)  # and off it
    set_state(e, [(2, 0), (4, 1)])
    step(e, ACT, RIGHT)
    assert positions(e)[1] == (4, 2)  # mechanics too


def test_a_later_robot_sees_the_new_position_of_an_earlier_one():
    e = make_engine()
    set_state(e, [(2, 2), (3, 2)])
    step(e, RIGHT, UP)  # pick-up leaves (2, 2) first, the mechanic takes it
    assert positions(e) == [(2, 3), (2, 2)]
    set_state(e, [(2, 2), (2, 4)])
    step(e, RIGHT, LEFT)  # pick-up takes (2, 3) first, the mechanic is blocked
    assert positions(e) == [(2, 3), (2, 4)]


def test_an_earlier_robot_is_blocked_by_the_old_position_of_a_later_one():
    e = make_engine()
    set_state(e, [(2, 2), (2, 3)])
    step(e, RIGHT, RIGHT)  # the mechanic moves on only after the pick-up robot tried
    assert positions(e) == [(2, 2), (2, 4)]


def test_index_order_among_pickup_robots():
    e = make_engine("three-agent")
    set_state(e, [(2, 1), (2, 2), (4, 2)], bottles=[0, 1])
    step(e, RIGHT, RIGHT, ACT)  # robot 0 is blocked by robot 1's old tile
    assert positions(e)[:2] == [(2, 1), (2, 3)]
    set_state(e, [(2, 2), (2, 1), (4, 2)], bottles=[0, 1])
    step(e, RIGHT, RIGHT, ACT)  # robot 1 follows robot 0 into the tile it left
    assert positions(e)[:2] == [(2, 3), (2, 2)]


def test_robots_keep_distinct_tiles_under_random_play():
    e = make_engine("three-agent", num_games=32, error_rate=0.1)
    rng = np.random.default_rng(0)
    for _ in range(300):
        e.step(rng.integers(0, 5, size=(32, 3)))
        flat = e.pos[:, :, 0] * 5 + e.pos[:, :, 1]
        assert all(len(set(row)) == 3 for row in flat.tolist())
        assert (e.pos[:, :, 0] >= 1).all() and (e.pos[:, :, 0] <= 4).all()
        assert (e.pos[:, :, 1] >= 0).all() and (e.pos[:, :, 1] <= 4).all()


# -- bottles -------------------------------------------------------------------------------------


def idle(e):
    """A step in which nobody changes anything (the two-agent robots parked off the belt)."""
    return step(e, ACT, ACT)


def test_bottles_advance_after_steps_3_6_9():
    e = make_engine()
    set_state(e, [(3, 0), PARK], bottles=[0])
    seen = []
    for _ in range(9):
        idle(e)
        seen.append(int(e.bottles[0, 0]))
    assert seen == [0, 0, 1, 1, 1, 2, 2, 2, 3]


def test_milk_period_is_a_parameter():
    e = make_engine(milk_period=2)
    set_state(e, [(3, 0), PARK], bottles=[0])
    seen = []
    for _ in range(6):
        idle(e)
        seen.append(int(e.bottles[0, 0]))
    assert seen == [0, 1, 1, 2, 2, 3]


def test_bottle_wraps_through_the_invisible_column():
    e = make_engine()
    set_state(e, [(3, 0), PARK], bottles=[4], t=2)
    idle(e)  # step 3
    assert e.bottles[0, 0] == 5  # column width: past the edge, invisible
    for _ in range(2):
        idle(e)
        assert e.bottles[0, 0] == 5
    idle(e)  # step 6
    assert e.bottles[0, 0] == 0


def test_a_picked_bottle_comes_back_at_column_0_at_the_next_advance():
    e = make_engine()
    set_state(e, [(1, 3), PARK], bottles=[3], t=0)
    step(e, ACT, ACT)  # step 1: pick
    assert e.bottles[0, 0] == -1
    idle(e)
    assert e.bottles[0, 0] == -1
    idle(e)  # step 3: the advance
    assert e.bottles[0, 0] == 0


def test_a_bottle_picked_on_an_advance_step_is_back_at_once():
    e = make_engine()
    set_state(e, [(1, 3), PARK], bottles=[3], t=2)
    step(e, ACT, ACT)  # step 3: pick, then the bottles advance
    assert e.carrying[0, 0]
    assert e.bottles[0, 0] == 0


def test_all_bottles_advance_on_the_same_steps():
    e = make_engine("three-agent")
    set_state(e, [(3, 1), (3, 3), (2, 2)], bottles=[0, 1])
    for _ in range(3):
        step(e, ACT, ACT, ACT)
    assert e.bottles[0].tolist() == [1, 2]
    set_state(e, [(3, 1), (3, 3), (2, 2)], bottles=[-1, 4], t=5)
    step(e, ACT, ACT, ACT)
    assert e.bottles[0].tolist() == [0, 5]


def test_two_bottles_in_one_column_one_pick_takes_the_lower_index():
    # A picked bottle (-1) and one past the edge (width) both come back at column 0.
    e = make_engine("three-agent")
    set_state(e, [(1, 0), (3, 3), (3, 1)], carrying=[False, True], bottles=[-1, 5], t=2)
    step(e, UP, ACT, ACT)  # step 3: both advance to column 0
    assert e.bottles[0].tolist() == [0, 0]
    rewards, _ = step(e, ACT, ACT, ACT)
    assert rewards.tolist() == [10.0, 0.0, 0.0]
    assert e.bottles[0].tolist() == [-1, 0]  # the other bottle stays for the next robot


def test_bottle_j_starts_at_column_j():
    e = make_engine(None, width=6, n_bottles=4)
    assert e.bottles[0].tolist() == [0, 1, 2, 3]


# -- failures ------------------------------------------------------------------------------------


def test_error_rate_1_fails_every_working_pickup_robot_at_the_end_of_the_step():
    e = make_engine("three-agent", error_rate=1.0)
    set_state(e, [(1, 0), (3, 3), (2, 2)], bottles=[0, 1])
    rewards, _ = step(e, ACT, UP, ACT)
    assert rewards.tolist() == [10.0, 0.0, 0.0]  # the pick happened before the failure
    assert positions(e)[1] == (2, 3)  # and so did the move
    assert e.failed[0].tolist() == [True, True]
    assert e.carrying[0].tolist() == [True, False]


def test_error_rate_0_never_fails():
    e = make_engine("three-agent", num_games=8, error_rate=0.0)
    rng = np.random.default_rng(1)
    for _ in range(400):
        e.step(rng.integers(0, 5, size=(8, 3)))
        assert not e.failed.any()


def test_failure_frequency_matches_the_error_rate():
    e = make_engine("three-agent", num_games=50, error_rate=0.2)
    fails = 0
    for _ in range(100):
        e.failed[:] = False
        e.step(np.full((50, 3), ACT))
        fails += int(e.failed.sum())
    rate = fails / (100 * 50 * 2)
    assert 0.18 < rate < 0.22


def test_a_robot_repaired_this_step_can_fail_again_at_once():
    e = make_engine(error_rate=1.0)
    set_state(e, [(2, 2), (2, 3)], failed=[True])
    rewards, _ = step(e, ACT, ACT)
    assert rewards.tolist() == [0.0, 10.0]  # the mechanic was paid for the repair
    assert e.failed[0, 0]  # and the repaired robot failed again right after


def test_a_failed_robot_stays_failed_without_a_repair():
    e = make_engine(error_rate=0.0)
    set_state(e, [(2, 2), (4, 4)], failed=[True])
    for _ in range(50):
        idle(e)
    assert e.failed[0, 0]


# -- episode end and rewards -----------------------------------------------------------------------


def test_engine_truncates_exactly_at_max_steps():
    e = make_engine(max_steps=200)
    set_state(e, [(3, 0), PARK], t=0)
    for n in range(1, 201):
        _, truncated = idle(e)
        assert truncated == (n == 200), n
    assert e.t[0] == 200


def test_gym_env_truncates_at_200_and_never_terminates():
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", observation="grid")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for n in range(1, 201):
        _, _, terminated, truncated, info = env.step(rng.integers(0, 5, size=2))
        assert terminated is False
        assert truncated is (n == 200), n
        assert info["step"] == n


def test_max_steps_is_a_parameter():
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", observation="grid", max_steps=7)
    env.reset(seed=0)
    flags = [env.step(np.array([ACT, ACT]))[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]


def test_team_reward_is_the_sum_of_the_robots_rewards():
    env = gymnasium.make("MilkFactory-v0", preset="three-agent", observation="grid", error_rate=0.0)
    env.reset(seed=0)
    engine = env.unwrapped.game.engine
    set_state(engine, [(1, 0), (2, 3), (2, 2)], failed=[False, True], bottles=[0, 1])
    _, reward, _, _, info = env.step(np.array([ACT, ACT, ACT]))
    assert info["agent_rewards"].tolist() == [10.0, 0.0, 10.0]
    assert reward == 20.0
    assert info["score"] == 20.0


@pytest.mark.parametrize("bad", [-1, 5, 99])
def test_the_engine_refuses_an_action_outside_0_to_4_and_changes_nothing(bad):
    """The compiled step indexes its move table with the action unchecked: the engine checks first."""
    engine = make_engine()
    before = engine.state_dict()
    with pytest.raises(ValueError, match=rf"invalid actions .*{bad}.*0\.\.4"):
        step(engine, bad, ACT)
    after = engine.state_dict()
    assert all(np.array_equal(before[k], after[k]) for k in ("pos", "carrying", "failed", "bottles", "t", "score"))


@pytest.mark.parametrize(
    ("name", "value", "says"),
    [("pos", (0, 2), "off the 5 x 5 factory's floor"), ("pos", (1, 5), "off the"), ("bottles", 6, "outside -1..5")],
)
def test_the_engine_refuses_a_saved_state_off_its_factory(name, value, says):
    """A state from another factory (or a damaged one) would send the compiled loops outside their arrays."""
    engine, other = make_engine(), make_engine()
    state = other.state_dict()
    state[name][0, 0] = value
    before = engine.state_dict()
    with pytest.raises(ValueError, match=says):
        engine.load_state_dict(state)
    assert np.array_equal(engine.state_dict()["pos"], before["pos"])
