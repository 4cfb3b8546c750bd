"""Statistics across seeds on numbers with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from vmap_cli.analysis.stats import (
    BOOTSTRAP,
    RANGE,
    difference,
    final_performance,
    late_rise,
    probability_of_improvement,
    seed_curve,
    seed_interval,
    steps_to_threshold,
)


def test_one_seed_is_a_point_that_says_so() -> None:
    found = seed_interval([431.0])
    assert (found.mean, found.low, found.high, found.seeds) == (431.0, None, None, 1)
    assert "one seed" in found.note and found.text() == "431.0 (1 seed)"


def test_below_five_seeds_the_interval_is_the_seed_range_and_says_so() -> None:
    found = seed_interval([10.0, 12.0, 14.0, 20.0])
    assert (found.mean, found.low, found.high, found.kind) == (14.0, 10.0, 20.0, RANGE)
    assert "not a confidence interval" in found.note and found.iqm is None


def test_three_seeds_bootstrap_to_their_range() -> None:
    """Why below 5 seeds the range is shown: the 95 % percentile bootstrap interval of 3 seeds is their range."""
    values = np.array([10.0, 12.0, 20.0])
    boot = sps.bootstrap((values,), np.mean, confidence_level=0.95, n_resamples=10_000, method="percentile",
                         random_state=np.random.default_rng(0)).confidence_interval  # fmt: skip
    assert (boot.low, boot.high) == (10.0, 20.0)


def test_from_five_seeds_a_reproducible_bootstrap_interval() -> None:
    values = [10.0, 12.0, 14.0, 16.0, 20.0, 11.0]
    found = seed_interval(values)
    assert found.kind == BOOTSTRAP and found.note is None
    assert 10.0 < found.low < found.mean < found.high < 20.0
    assert seed_interval(values) == found  # fixed resampling seed


def test_iqm_trims_a_quarter_each_side() -> None:
    # 8 values: the middle 4 are 3, 4, 5, 6 -> 4.5, whatever the outliers
    assert seed_interval([-1000, 1, 3, 4, 5, 6, 8, 1000]).iqm == pytest.approx(4.5)


def test_identical_seeds_give_a_zero_width_interval() -> None:
    found = seed_interval([5.0, 5.0, 5.0])
    assert (found.low, found.high) == (5.0, 5.0)


def test_coverage_over_synthetic_draws() -> None:
    """A 95 % interval of 10 seeds covers the true mean at about the nominal rate (percentile
    bootstrap undercovers somewhat at small n: 0.90-0.94 is its known range at n = 10)."""
    rng = np.random.default_rng(1)
    trials, covered = 300, 0
    for t in range(trials):
        draw = rng.normal(100.0, 15.0, size=10)
        found = seed_interval(draw, seed=t)
        covered += found.low <= 100.0 <= found.high
    assert 0.88 <= covered / trials <= 0.94  # measured 0.91 (seeded); a 90 % interval gives 0.85, a 99 % one 0.96


def test_final_performance_is_the_mean_of_the_last_five() -> None:
    assert final_performance([0, 0, 1, 2, 3, 4, 5]) == pytest.approx(3.0)
    assert final_performance([7.0]) == 7.0
    assert final_performance([]) is None


def test_the_late_rise_is_the_final_performance_against_the_same_mean_a_quarter_earlier() -> None:
    rising = [float(i) for i in range(40)]  # evaluations 26-30 average 27, 36-40 average 37
    assert late_rise(rising) == pytest.approx(10.0)
    assert late_rise([5.0] * 20 + [None] * 3) == 0.0  # flat; missing means are skipped
    assert late_rise([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) is None  # a quarter back leaves fewer than five
    assert late_rise([]) is None


def test_steps_to_threshold() -> None:
    steps, means = [100, 200, 300, 400], [10.0, 50.0, 40.0, 90.0]
    assert steps_to_threshold(steps, means, 45.0) == 200
    assert steps_to_threshold(steps, means, 90.0) == 400
    assert steps_to_threshold(steps, means, 91.0) is None


def test_probability_of_improvement_known_answers() -> None:
    assert probability_of_improvement([5, 6, 7], [1, 2, 3]).mean == 1.0
    assert probability_of_improvement([1, 2, 3], [5, 6, 7]).mean == 0.0
    assert probability_of_improvement([1, 2, 3], [1, 2, 3]).mean == pytest.approx(0.5)
    # 2 of 4 pairs greater, 1 tie: (2 + 0.5) / 4
    assert probability_of_improvement([1, 3], [2, 1]).mean == pytest.approx(0.625)
    found = probability_of_improvement([5, 6, 7, 1], [1, 2, 3, 4])
    assert (found.mean, found.low, found.high) == (0.78125, 0.34375, 1.0)  # 12.5 of 16 pairs; seeded bootstrap
    certain = probability_of_improvement([5, 6, 7], [1, 2, 3])
    assert (certain.low, certain.high) == (1.0, 1.0)
    assert probability_of_improvement([5], [1, 2]).low is None


def test_seed_curve_uses_the_checkpoints_every_seed_reached() -> None:
    curve = seed_curve([([1, 2, 3], [1.0, 2.0, 3.0]), ([1, 2], [3.0, 4.0])])
    assert curve.steps == [1, 2] and curve.seeds == 2
    assert [i.mean for i in curve.intervals] == [2.0, 3.0]


def test_a_difference_below_five_seeds_is_the_range_over_seed_pairs() -> None:
    found = difference([10.0, 12.0, 14.0], [1.0, 2.0])
    assert (found.mean, found.low, found.high, found.kind) == (10.5, 8.0, 13.0, RANGE)
    assert difference([5.0], [3.0]).low is None


def test_a_difference_from_five_seeds_a_side_is_a_bootstrap_interval() -> None:
    a, b = [10.0, 11.0, 12.0, 13.0, 14.0], [1.0, 2.0, 3.0, 4.0, 5.0]
    found = difference(a, b)
    assert found.kind == BOOTSTRAP and found.mean == pytest.approx(9.0)
    assert 5.0 < found.low < 9.0 < found.high < 13.0  # inside the pair range [5, 13]


def test_the_stratified_bootstrap_resamples_each_task_within_itself() -> None:
    """Tasks whose seeds agree leave nothing to resample: pooled, the same scores would give a wide interval."""
    from vmap_cli.analysis.stats import STRATIFIED, stratified_iqm_difference

    gap = stratified_iqm_difference([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert (gap.mean, gap.low, gap.high, gap.kind) == (0.5, 0.5, 0.5, STRATIFIED)


def test_the_stratified_iqm_difference_is_the_iqm_over_every_run() -> None:
    from scipy import stats as sps

    from vmap_cli.analysis.stats import stratified_iqm_difference

    a, b = [[0.9, 0.7, 0.8], [0.5, 0.1, 0.3, 0.2]], [[0.2, 0.1, 0.15], [0.05, 0.3, 0.1, 0.0]]
    gap = stratified_iqm_difference(a, b)
    expected = sps.trim_mean(sum(a, []), 0.25) - sps.trim_mean(sum(b, []), 0.25)
    assert gap.mean == pytest.approx(expected)
    assert gap.low < gap.mean < gap.high and gap.seeds == 3
    assert stratified_iqm_difference(a, b) == gap  # seeded: the same interval every time
    with pytest.raises(ValueError):
        stratified_iqm_difference(a, b[:1])
