"""The exact optimum at ER 0 (envs.optimum) against the SPEC's hand count and the scripted policy."""

from __future__ import annotations

import pytest

from agents.evaluate import evaluate, scripted_policy
from envs.config import make_config
from envs.optimum import best_from, optimum


def test_two_agent_matches_the_specs_count_of_440_and_450_near_the_bottle():
    """SPEC 1: a round takes 9 steps, 22 rounds x 20 = 440; 450 when the robot starts at the bottle.

    The search finds 450 from 3 of the 20 start tiles ((1,0), (1,1), (2,0): close enough to
    catch the bottle in its first columns), 440 from the others.
    """
    cfg = make_config("two-agent", error_rate=0.0)
    best = optimum(cfg, "removed")
    assert (best.low, best.high, best.starts) == (440.0, 450.0, 20)
    assert best.mean == pytest.approx((17 * 440 + 3 * 450) / 20)
    floor = [(row, col) for row in range(1, cfg.height) for col in range(cfg.width)]
    assert {tile for tile in floor if best_from(cfg, [tile]) == 450.0} == {(1, 0), (1, 1), (2, 0)}
    assert {best_from(cfg, [tile]) for tile in floor} == {440.0, 450.0}


@pytest.mark.slow  # backward induction over three-agent states
def test_the_parked_mechanic_bound_lies_below_and_the_scripted_policy_between():
    cfg = make_config("two-agent", error_rate=0.0)
    upper, lower = optimum(cfg, "removed"), optimum(cfg, "parked")
    assert lower.mean < upper.mean and lower.starts == 20 * 19
    scripted = evaluate(cfg, scripted_policy, steps=4000, seed=0).episode_rewards
    assert max(scripted) <= upper.high and lower.mean <= sum(scripted) / len(scripted) <= upper.mean


def test_a_layout_too_big_to_tabulate_is_refused():
    cfg = make_config("three-agent", error_rate=0.0, n_pickup=3, n_bottles=3, width=7, boxes=((4, 0), (4, 6)))
    with pytest.raises(ValueError, match="joint actions"):
        optimum(cfg)


def test_a_layout_too_big_for_the_tables_is_refused_with_its_exact_state_count():
    """ten-agent has about 8.5e19 states: numpy's int64 product overflowed to a 'negative dimension'."""
    with pytest.raises(ValueError, match=r"84,733,213,446,090,000,000 states x 78125 joint actions"):
        optimum(make_config("ten-agent", error_rate=0.0), "removed")
