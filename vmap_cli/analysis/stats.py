"""Statistics across seeds: what a claim about an RL method rests on.

Each seed is one sample; a run's 50 evaluation episodes are not (they share one network), so
every interval here is over seeds, never over pooled episodes. Following rliable (Agarwal et
al., NeurIPS 2021), intervals are percentile bootstrap intervals (``scipy.stats.bootstrap``,
``method="percentile"``): BCa, scipy's default, needs a jackknife that is degenerate at the
3-5 seeds RL papers run, and rliable itself uses the percentile method. scipy rather than
rliable: scipy is already a dependency of matplotlib's stack here, rliable pulls in arch and
pandas for the same few functions.

Below :data:`BOOTSTRAP_MIN_SEEDS` seeds no interval is claimed: the lowest and highest seed
are given and called the seed range. With 3 seeds the 95 % percentile bootstrap interval of
the mean is exactly that range anyway (a resample of the lowest seed alone has probability
1/27 > 2.5 %), so naming it a confidence interval would only mislead. One seed gives a point.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats as sps

CONFIDENCE = 0.95
RESAMPLES = 10_000
FINAL_LAST = 5
"""The final performance of a run: the mean of its last 5 checkpoints' evaluation means."""
IQM_MIN_SEEDS = 5
"""The interquartile mean trims a quarter each side: below 5 seeds it would trim nothing or one."""
BOOTSTRAP_MIN_SEEDS = 5
"""From this many seeds a 95 % bootstrap interval; below, the seed range (see the module's docstring)."""
RANGE, BOOTSTRAP, POINT = "seed range", "95 % bootstrap interval", "one seed"
STRATIFIED = "95 % stratified bootstrap interval"
"""What an :class:`Interval`'s low and high are."""


@dataclass(frozen=True)
class Interval:
    """A mean over seeds with its seed range (below 5 seeds) or 95 % bootstrap interval (None for one seed)."""

    mean: float
    low: float | None
    high: float | None
    seeds: int
    iqm: float | None = None
    """The interquartile mean, from 5 seeds on."""
    note: str | None = None
    kind: str = BOOTSTRAP
    """:data:`RANGE`, :data:`BOOTSTRAP` or :data:`POINT`: what ``low`` and ``high`` are."""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    def text(self, digits: int = 1) -> str:
        """``431.2 [425.0, 437.9]``, or ``431.2 (1 seed)``."""
        if self.low is None or self.high is None:
            return f"{self.mean:.{digits}f} ({self.seeds} seed{'s' if self.seeds != 1 else ''})"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def seed_interval(values: Sequence[float], seed: int = 0) -> Interval:
    """The mean of per-seed ``values`` with its seed range (2-4 seeds) or percentile bootstrap interval (5 or more)."""
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        raise ValueError("seed_interval needs at least one seed's value")
    mean = float(data.mean())
    iqm = float(sps.trim_mean(data, 0.25)) if data.size >= IQM_MIN_SEEDS else None
    if data.size == 1:
        return Interval(mean, None, None, 1, iqm, "one seed: a point, no interval across seeds", POINT)
    if data.size < BOOTSTRAP_MIN_SEEDS:
        note = f"{data.size} seeds: the lowest and highest seed, not a confidence interval"
        return Interval(mean, float(data.min()), float(data.max()), int(data.size), iqm, note, RANGE)
    if np.all(data == data[0]):  # every resample is the same: the interval is the point
        return Interval(mean, mean, mean, int(data.size), iqm)
    result = sps.bootstrap(
        (data,),
        np.mean,
        confidence_level=CONFIDENCE,
        n_resamples=RESAMPLES,
        method="percentile",
        random_state=np.random.default_rng(seed),
    )
    ci = result.confidence_interval
    return Interval(mean, float(ci.low), float(ci.high), int(data.size), iqm)


def final_performance(means: Sequence[float], last: int = FINAL_LAST) -> float | None:
    """A run's final performance: the mean of its last ``last`` evaluation means (None: none yet)."""
    tail = [m for m in means if m is not None][-last:]
    return float(np.mean(tail)) if tail else None


def late_rise(means: Sequence[float], share: float = 0.25, last: int = FINAL_LAST) -> float | None:
    """How much a curve still rose over its last ``share`` of evaluations: its final performance minus the same
    mean taken that many evaluations earlier (None: too short a curve to tell). A curve that still rises at the
    end has not flattened out at its budget, and a bigger one may change its result."""
    kept = [m for m in means if m is not None]
    back = round(len(kept) * share)
    if back < 1 or len(kept) - back < last:
        return None
    return final_performance(kept, last) - final_performance(kept[:-back], last)


def steps_to_threshold(steps: Sequence[int], means: Sequence[float], threshold: float) -> int | None:
    """The first checkpoint whose evaluation mean reaches ``threshold`` (None: never)."""
    for step, mean in zip(steps, means, strict=True):
        if mean is not None and mean >= threshold:
            return int(step)
    return None


def median_first_reach(firsts: Sequence[float | None]) -> float | None:
    """The median over seeds of when each first reached a level, a seed that never did counting as never.

    ``None`` where the median seed never reached it (half of the seeds or fewer did, or none was
    measured): a median of the seeds that made it alone would give one lucky seed of three as
    the method's value.
    """
    if not firsts:
        return None
    median = statistics.median(math.inf if s is None else s for s in firsts)
    return None if math.isinf(median) else float(median)


def first_reach_text(firsts: Sequence[float | None]) -> str:
    """``2/3, median 0.40 M``; ``1/3, median not reached``; ``0/3``; ``-`` where no seed has a curve from step 0
    (a replay's starts late): the one way every table says it."""
    if not firsts:
        return "-"
    reached = sum(s is not None for s in firsts)
    if not reached:
        return f"0/{len(firsts)}"
    median = median_first_reach(firsts)
    return f"{reached}/{len(firsts)}, median " + ("not reached" if median is None else f"{median / 1e6:.2f} M")


def _improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + P(X = Y) / 2 over every pair of a seed of X and a seed of Y (Mann-Whitney U / nm)."""
    greater = (x[:, None] > y[None, :]).mean()
    ties = (x[:, None] == y[None, :]).mean()
    return float(greater + 0.5 * ties)


def probability_of_improvement(a: Sequence[float], b: Sequence[float], seed: int = 0) -> Interval:
    """The probability that a seed of method A scores above a seed of method B, with its interval.

    rliable's definition on one task: the Mann-Whitney U statistic over ``len(a) * len(b)``;
    the interval resamples the seeds of each method independently.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.size == 0 or y.size == 0:
        raise ValueError("probability_of_improvement needs seeds of both methods")
    point = _improvement(x, y)
    if x.size == 1 or y.size == 1:
        return Interval(point, None, None, min(x.size, y.size), note="one seed of a method: no interval")

    def statistic(xs: np.ndarray, ys: np.ndarray, axis: int = -1) -> np.ndarray:
        greater = (xs[..., :, None] > ys[..., None, :]).mean(axis=(-1, -2))
        ties = (xs[..., :, None] == ys[..., None, :]).mean(axis=(-1, -2))
        return greater + 0.5 * ties

    low, high = _two_sample_bootstrap(x, y, statistic, seed)
    return Interval(point, low, high, min(x.size, y.size))


def _two_sample_bootstrap(x: np.ndarray, y: np.ndarray, statistic: Any, seed: int) -> tuple[float, float]:
    """The 95 % percentile bootstrap interval of ``statistic(x, y)``, each method's seeds resampled apart."""
    result = sps.bootstrap(
        (x, y),
        statistic,
        confidence_level=CONFIDENCE,
        n_resamples=RESAMPLES,
        method="percentile",
        vectorized=True,
        random_state=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def difference(a: Sequence[float], b: Sequence[float], seed: int = 0) -> Interval:
    """``mean(a) - mean(b)`` over seeds, with the seed-pair range below 5 seeds a side, else a bootstrap interval.

    Below 5 seeds a side the brackets are the lowest and highest difference of a seed of A and a
    seed of B (every pairing): no confidence is claimed. From 5 a side, a 95 % percentile
    bootstrap interval that resamples each method's seeds independently.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.size == 0 or y.size == 0:
        raise ValueError("difference needs seeds of both methods")
    point = float(x.mean() - y.mean())
    seeds = int(min(x.size, y.size))
    if x.size == 1 and y.size == 1:
        return Interval(point, None, None, 1, note="one seed a side: a point", kind=POINT)
    if seeds < BOOTSTRAP_MIN_SEEDS:
        pairs = x[:, None] - y[None, :]
        note = "fewer than 5 seeds a side: the range over seed pairs, not a confidence interval"
        return Interval(point, float(pairs.min()), float(pairs.max()), seeds, note=note, kind=RANGE)
    low, high = _two_sample_bootstrap(x, y, lambda xs, ys, axis=-1: xs.mean(axis=axis) - ys.mean(axis=axis), seed)
    return Interval(point, low, high, seeds)


def iqm(values: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """The interquartile mean: the mean of the middle half (rliable's aggregate; robust to an outlier seed)."""
    return sps.trim_mean(values, 0.25, axis=axis)


def _stratified_resamples(tasks: Sequence[Sequence[float]], rng: np.random.Generator) -> np.ndarray:
    """``RESAMPLES`` resamples of every task's seeds, each task resampled within itself: (RESAMPLES, all runs)."""
    parts = []
    for task in tasks:
        values = np.asarray(task, dtype=float)
        parts.append(values[rng.integers(0, values.size, size=(RESAMPLES, values.size))])
    return np.concatenate(parts, axis=1)


def stratified_iqm_difference(
    tasks_a: Sequence[Sequence[float]], tasks_b: Sequence[Sequence[float]], seed: int = 0
) -> Interval:
    """IQM(A) - IQM(B) over every run of every task, with rliable's stratified bootstrap interval.

    The aggregate claim of an experiment ("VMA3C over A3C across ER 0.01-0.05"): each task's
    scores are one stratum, resampled within itself (its seeds with replacement), A's and B's
    apart; the IQM is taken over all runs of all tasks, as rliable's ``aggregate_iqm`` does.
    Scores should be normalised (e.g. by the scripted ceiling) so that tasks weigh alike.
    rliable's own function wants a (runs x tasks) matrix, the same seeds a task, which these
    cells do not always have. ``Interval.seeds`` is the fewest seeds of any task.
    """
    if not tasks_a or len(tasks_a) != len(tasks_b) or any(len(t) == 0 for t in (*tasks_a, *tasks_b)):
        raise ValueError("stratified_iqm_difference needs the same tasks for both, each with a seed")
    point = float(iqm(np.concatenate([np.asarray(t, float) for t in tasks_a]))) - float(
        iqm(np.concatenate([np.asarray(t, float) for t in tasks_b]))
    )
    rng = np.random.default_rng(seed)
    draws = iqm(_stratified_resamples(tasks_a, rng), axis=1) - iqm(_stratified_resamples(tasks_b, rng), axis=1)
    low, high = np.percentile(draws, [100 * (1 - CONFIDENCE) / 2, 100 * (1 + CONFIDENCE) / 2])
    seeds = min(len(t) for t in (*tasks_a, *tasks_b))
    note = f"{len(tasks_a)} tasks, at least {seeds} seeds each: optimistic below 5 seeds a task"
    return Interval(point, float(low), float(high), seeds, note=note, kind=STRATIFIED)


def interval_text(data: dict[str, Any] | None, digits: int = 1) -> str:
    """An interval as reports print it (its JSON form): ``431.2 [425.0, 437.9]``, ``431.2 (1 seed)`` or ``-``."""
    if data is None:
        return "-"
    if data["low"] is None:
        return f"{data['mean']:.{digits}f} (1 seed)"
    return f"{data['mean']:.{digits}f} [{data['low']:.{digits}f}, {data['high']:.{digits}f}]"


def difference_text(data: dict[str, Any]) -> str:
    """A difference as reports print it: ``+204.7 [-0.6, +311.8]``, or ``+3.0`` where it has no bracket."""
    bracket = f" [{data['low']:+.1f}, {data['high']:+.1f}]" if data["low"] is not None else ""
    return f"{data['mean']:+.1f}{bracket}"


@dataclass(frozen=True)
class SeedCurve:
    """Per checkpoint, the mean over seeds with its interval, at the steps every seed reached."""

    steps: list[int]
    intervals: list[Interval]
    seeds: int


def seed_curve(curves: Sequence[tuple[Sequence[int], Sequence[float]]]) -> SeedCurve:
    """Across-seed curve of runs given as ``(steps, means)``: the checkpoints they all have."""
    if not curves:
        return SeedCurve([], [], 0)
    by_run = [dict(zip(steps, means, strict=True)) for steps, means in curves]
    common = sorted(set.intersection(*(set(k for k, v in run.items() if v is not None) for run in by_run)))
    return SeedCurve(common, [seed_interval([run[s] for run in by_run]) for s in common], len(curves))
