"""The paper's figure kinds (SPEC section 4), drawn with matplotlib from MCAP logs alone.

* ``distribution-<run>``: every evaluation episode's total reward per checkpoint (Figs. 8, 10).
* ``mean``: mean total reward and standard error per checkpoint, one line per run (Figs. 9, 11).
* ``sweep-<preset>``: one panel per error rate, one line per algorithm: the mean over seeds with
  its 95 % bootstrap interval across seeds (:mod:`vmap_cli.analysis.stats`; no band for one seed) (Figs. 12, 13).

Each figure is written as PNG and SVG. The scripted policy's ceiling, which every run
logs on ``/ceiling`` at its start, is drawn as a dashed line.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
matplotlib.rcParams["svg.hashsalt"] = "vmap"  # the same ids in every SVG of the same figure
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from vmap_cli.analysis.stats import BOOTSTRAP_MIN_SEEDS, seed_curve  # noqa: E402
from vmap_cli.store.evaluations import RunEvaluations  # noqa: E402

COLOURS = {"a3c": "tab:red", "vma3c": "tab:blue", "ppo": "tab:orange", "vmappo": "tab:purple"}


@dataclass
class RunCurve:
    """What the figures need of one run, read from its log."""

    label: str
    preset: str
    algo: str
    error_rate: float
    steps: list[int]
    means: list[float]
    stderrs: list[float]
    episodes: list[list[float]]
    ceiling: float | None


def curve_of(label: str, preset: str, algo: str, error_rate: float, found: RunEvaluations) -> RunCurve:
    """A run's curve from its evaluations (see :func:`vmap_cli.store.evaluations.run_evaluations`)."""
    # an evaluation whose mean is null (non-finite when logged) has nothing to draw
    evals = [e for e in found.evaluations if e.get("mean") is not None]
    return RunCurve(
        label,
        preset,
        algo,
        error_rate,
        [int(m["step"]) for m in evals],
        [float(m["mean"]) for m in evals],
        [float(m["stderr"]) if m["stderr"] is not None else 0.0 for m in evals],
        [list(m["episode_rewards"]) for m in evals],
        found.ceiling,
    )


def save_figure(fig: plt.Figure, out: Path, name: str) -> list[Path]:
    """PNG and SVG, byte-identical for the same data (no date in the SVG, fixed SVG ids)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    for path in paths:
        fig.savefig(path, dpi=120, bbox_inches="tight", metadata={"Date": None} if path.suffix == ".svg" else None)
    plt.close(fig)
    return paths


def _ceiling(ax: plt.Axes, curves: list[RunCurve]) -> None:
    values = sorted({round(c.ceiling, 1) for c in curves if c.ceiling is not None})
    for i, value in enumerate(values):
        ax.axhline(value, linestyle="--", color="grey", linewidth=1, label="scripted ceiling" if i == 0 else None)


def millions_axis(ax: plt.Axes) -> None:
    ax.set_xlabel("training steps (millions)")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1e6:g}"))


def draw_boxes(
    ax: plt.Axes, samples: list[list[float]], positions: list[float], width: float, flier_size: float
) -> None:
    """Box plots of ``samples`` at ``positions``, as ``ax.boxplot`` draws them (quartile box, median, whiskers to
    1.5 IQR with caps, the points beyond as open circles), in three artists a panel.

    ``ax.boxplot`` makes seven artists a box; the report's distribution figures hold 40 boxes a seed
    (8,000 in the docs' report), and drawing that many artists twice (PNG, SVG) was most of ``vmap report``'s
    time. The statistics are matplotlib's own (``cbook.boxplot_stats``)."""
    stats = matplotlib.cbook.boxplot_stats(samples, whis=1.5)
    frames, medians, flier_x, flier_y = [], [], [], []
    for x, box in zip(positions, stats, strict=True):
        left, right, cap = x - width / 2, x + width / 2, width / 4
        q1, q3 = box["q1"], box["q3"]
        frames.append([(left, q1), (right, q1), (right, q3), (left, q3), (left, q1)])
        frames += [[(x, q1), (x, box["whislo"])], [(x, q3), (x, box["whishi"])]]
        frames += [
            [(x - cap, box["whislo"]), (x + cap, box["whislo"])],
            [(x - cap, box["whishi"]), (x + cap, box["whishi"])],
        ]
        medians.append([(left, box["med"]), (right, box["med"])])
        flier_x += [x] * len(box["fliers"])
        flier_y += list(box["fliers"])
    rc = matplotlib.rcParams
    ax.add_collection(
        LineCollection(frames, colors=rc["boxplot.boxprops.color"], linewidths=rc["boxplot.boxprops.linewidth"])
    )
    ax.add_collection(
        LineCollection(medians, colors=rc["boxplot.medianprops.color"], linewidths=rc["boxplot.medianprops.linewidth"])
    )
    ax.plot(
        flier_x,
        flier_y,
        linestyle="none",
        marker=rc["boxplot.flierprops.marker"],
        markersize=flier_size,
        markerfacecolor=rc["boxplot.flierprops.markerfacecolor"],
        markeredgecolor=rc["boxplot.flierprops.markeredgecolor"],
    )
    ax.autoscale_view()


def plot_distribution(curve: RunCurve, out: Path, name: str) -> list[Path]:
    """Figs. 8 and 10: every evaluation episode's total reward at each checkpoint."""
    fig, ax = plt.subplots(figsize=(8, 4))
    if curve.steps:
        width = (curve.steps[-1] / max(len(curve.steps), 1)) * 0.6
        draw_boxes(ax, curve.episodes, curve.steps, width, flier_size=2)
        ax.set_xlim(0, curve.steps[-1] * 1.03)
    _ceiling(ax, [curve])
    millions_axis(ax)
    ax.set_ylabel("total reward per episode")
    ax.set_title(f"Reward distribution per checkpoint: {curve.label}")
    if curve.ceiling is not None:
        ax.legend(loc="lower right")
    return save_figure(fig, out, name)


def plot_means(curves: list[RunCurve], out: Path, name: str = "mean", title: str | None = None) -> list[Path]:
    """Figs. 9 and 11: mean total reward and its standard error per checkpoint, one line per run."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for curve in curves:
        _line(
            ax,
            curve.steps,
            curve.means,
            curve.stderrs,
            curve.label,
            COLOURS.get(curve.algo) if len({c.algo for c in curves}) == len(curves) else None,
        )
    _ceiling(ax, curves)
    millions_axis(ax)
    ax.set_ylabel("mean total reward")
    ax.set_title(title or "Mean total reward per checkpoint")
    ax.legend(loc="best")
    return save_figure(fig, out, name)


def _line(
    ax: plt.Axes, steps: list[int], means: list[float], errs: list[float], label: str, colour: str | None
) -> None:
    m, e = np.asarray(means), np.asarray(errs)
    lines = ax.plot(steps, m, marker="o", markersize=3, label=label, color=colour)
    ax.fill_between(steps, m - e, m + e, alpha=0.25, color=lines[0].get_color())


def plot_sweep(curves: list[RunCurve], out: Path) -> list[Path]:
    """Figs. 12 and 13: per preset, one panel per ER; per algorithm the mean over seeds."""
    paths: list[Path] = []
    for preset in sorted({c.preset for c in curves}):
        mine = [c for c in curves if c.preset == preset]
        ers = sorted({c.error_rate for c in mine})
        fig, axes = plt.subplots(1, len(ers), figsize=(4 * len(ers), 3.6), sharey=True, squeeze=False)
        for ax, er in zip(axes[0], ers, strict=True):
            groups: dict[str, list[RunCurve]] = defaultdict(list)
            for c in mine:
                if c.error_rate == er:
                    groups[c.algo].append(c)
            for algo, runs in sorted(groups.items()):
                draw_seed_curve(ax, [(r.steps, r.means) for r in runs], algo.upper(), COLOURS.get(algo))
            _ceiling(ax, [c for c in mine if c.error_rate == er])
            millions_axis(ax)
            ax.set_title(f"ER = {er:g}")
        axes[0][0].set_ylabel("mean total reward")
        axes[0][-1].legend(loc="best", fontsize=8)
        fig.suptitle(f"Robustness to the error rate: {preset}", y=1.04)
        paths += save_figure(fig, out, f"sweep-{preset}")
    return paths


def draw_seed_curve(
    ax: plt.Axes,
    runs: list[tuple[list[int], list[float]]],
    label: str,
    colour: str | None,
    say_seeds: bool = True,
    linestyle: str = "-",
) -> None:
    """Mean over seeds (runs as steps, means) per checkpoint, with a band across seeds: the seed range
    below 5 seeds, the 95 % bootstrap interval from 5 (:func:`vmap_cli.analysis.stats.seed_interval`), none for one."""
    curve = seed_curve(runs)
    means = np.asarray([i.mean for i in curve.intervals])
    n = curve.seeds
    band = "95 % CI" if n >= BOOTSTRAP_MIN_SEEDS else "seed range"
    text = f"{label} ({n} seeds, {band})" if n > 1 else f"{label} (1 seed, no interval)"
    text = text if say_seeds else label
    lines = ax.plot(curve.steps, means, marker="o", markersize=3, label=text, color=colour, linestyle=linestyle)
    if n > 1:
        low = [i.low for i in curve.intervals]
        high = [i.high for i in curve.intervals]
        ax.fill_between(curve.steps, low, high, alpha=0.25, color=lines[0].get_color())
