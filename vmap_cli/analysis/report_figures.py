"""The report's figures: the paper's kinds (Figs. 8-13) with across-seed bands, final reward
against ER, and the steps each seed took to reach 90 % of the scripted ceiling."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from vmap_cli.analysis.plot import COLOURS, draw_boxes, draw_seed_curve, millions_axis, save_figure
from vmap_cli.analysis.questions import figure_stem
from vmap_cli.analysis.report import ExperimentKey, MethodCell
from vmap_cli.analysis.scaling import RADIUS as SCALING_RADIUS
from vmap_cli.analysis.scaling import REACH as SCALING_REACH
from vmap_cli.analysis.scaling import figure_stem as scaling_stem
from vmap_cli.analysis.scaling import groups as scaling_groups
from vmap_cli.store.results import RunResult

MAX_PANELS = 5
"""Distribution figures show at most this many seeds, one panel each."""
MIN_CURVES_WIDTH = 7.0
"""Inches: a legend of long method names is wider than one 4-inch column, which collapses a constrained layout."""


def draw_curves(name: str, cells: list[MethodCell], out: Path) -> list[Path]:
    """Figs. 9, 11-13: per ER a column; per method the mean over seeds with its band.

    The paper's two methods in the first row, the variants in the rows below, at most
    :data:`MAX_SERIES` a row; a panel whose methods were not run at its ER is left empty.
    """
    ers = sorted({c.error_rate for c in cells})
    rows = final_vs_er_panels(sorted({c.method for c in cells}))
    width = max(4 * len(ers), MIN_CURVES_WIDTH)
    fig, axes = plt.subplots(
        len(rows), len(ers), figsize=(width, 3.4 * len(rows)), sharey=True, squeeze=False, layout="constrained"
    )
    for row, methods in zip(axes, rows, strict=True):
        for ax, er in zip(row, ers, strict=True):
            mine = [c for c in cells if c.error_rate == er and c.method in methods]
            if not mine:
                ax.axis("off")
                continue
            for cell in mine:
                runs = [(r.steps, r.means) for r in cell.runs]
                colour, style = method_style(cell.method, methods)
                draw_seed_curve(ax, runs, cell.method, colour, say_seeds=False, linestyle=style)
            ceilings = [r.row["ceiling_mean"] for c in mine for r in c.runs if r.row["ceiling_mean"] is not None]
            if ceilings:
                ax.axhline(np.mean(ceilings), linestyle="--", color="grey", linewidth=1, label="scripted ceiling")
            millions_axis(ax)
            ax.set_title(f"ER = {er:g}")
            ax.legend(fontsize=7, loc="best")
        row[0].set_ylabel("mean total reward")
    band = "the seed range below 5 seeds, a 95 % bootstrap interval from 5 (none: one seed)"
    fig.suptitle(f"mean over seeds; band: {band}", fontsize=9)
    return save_figure(fig, out, f"{name}-curves")


MAX_SERIES = 4
"""Methods a final-vs-ER panel: with the scripted ceiling and the random policy, 6 legend entries."""
ER_STEP = 0.01
"""The paper's ER grid (Figs. 12, 13): points further apart are not joined, nothing was run between them."""
VARIANT_STYLES = ("-", "--", ":", "-.")
"""Line style by variant within a panel; colour is by algorithm."""
VARIANT_MARKERS = ("s", "^", "D", "v")
"""Marker by variant within a panel, where there are no lines."""


def _segments(xs: list[float]) -> list[slice]:
    """Runs of consecutive ERs at most :data:`ER_STEP` apart (a line is drawn within a run only)."""
    cuts = [i for i in range(1, len(xs)) if xs[i] - xs[i - 1] > ER_STEP * 1.001]
    bounds = [0, *cuts, len(xs)]
    return [slice(a, b) for a, b in zip(bounds, bounds[1:], strict=False)]


def _joined(ax: Any, xs: list[float], ys: list[float], **style: Any) -> None:
    """``ys`` against ``xs`` as markers, joined by a line only between neighbouring ERs of the grid."""
    label = style.pop("label", None)
    for k, part in enumerate(_segments(xs)):
        ax.plot(xs[part], ys[part], label=label if k == 0 else None, **style)


def _bracket(interval: dict[str, Any]) -> tuple[float, float, float]:
    """Mean, low, high of an interval's JSON (one seed: low and high are the mean)."""
    mean = interval["mean"]
    low, high = interval["low"], interval["high"]
    return mean, mean if low is None else low, mean if high is None else high


def method_style(method: str, panel: list[str]) -> tuple[str, str]:
    """Colour by algorithm (the paper's two colours), line style by the method's place among its panel's variants.

    A plain method (every setting at its default) is solid; where one shares the panel, the variants
    take the other styles, so that none is drawn like it."""
    colour = COLOURS.get(method.split()[0].lower(), "tab:green")
    if " " not in method:
        return colour, "-"
    variants = [m for m in panel if " " in m]
    styles = VARIANT_STYLES[1:] if len(variants) < len(panel) else VARIANT_STYLES
    return colour, styles[variants.index(method) % len(styles)]


def final_vs_er_panels(methods: list[str]) -> list[list[str]]:
    """The paper's two methods in the first panel, the variants after them, at most :data:`MAX_SERIES` a panel."""
    paper = [m for m in methods if " " not in m]
    variants = [m for m in methods if " " in m]
    panels = [paper] if paper else []
    panels += [variants[i : i + MAX_SERIES] for i in range(0, len(variants), MAX_SERIES)]
    return panels


def draw_final_vs_er(name: str, summaries: list[dict[str, Any]], out: Path) -> list[Path]:
    """Final performance (last 5 checkpoints) per method against ER, over seeds, at the ERs that were run.

    Colour by algorithm, line style by variant, at most :data:`MAX_SERIES` methods a panel;
    brackets as the report's tables (seed range below 5 seeds, 95 % bootstrap interval from 5).
    """
    panels = final_vs_er_panels(sorted({s["method"] for s in summaries}))
    by_er = {s["error_rate"]: s for s in summaries}
    ers = sorted(by_er)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), sharey=True, squeeze=False)
    for ax, methods in zip(axes[0], panels, strict=True):
        for method in methods:
            mine = sorted((s for s in summaries if s["method"] == method and s["final"]), key=lambda s: s["error_rate"])
            x = [s["error_rate"] for s in mine]
            if not mine:  # no evaluation yet at any ER
                continue
            y, low, high = (np.array(v) for v in zip(*(_bracket(s["final"]) for s in mine), strict=True))
            colour, style = method_style(method, methods)
            ax.errorbar(x, y, yerr=[y - low, high - y], fmt="o", capsize=3, color=colour, markersize=4)
            _joined(ax, x, list(y), color=colour, linestyle=style, label=method)
        _joined(ax, ers, [by_er[e]["ceiling"] for e in ers], color="k", linestyle="--", linewidth=1,
                marker="_", label="scripted ceiling")  # fmt: skip
        _joined(ax, ers, [by_er[e]["random"] for e in ers], color="k", linestyle=":", linewidth=1,
                marker="_", label="random policy")  # fmt: skip
        ax.set_xticks(ers)
        ax.set_xlabel("error rate")
        ax.set_title("the paper's methods" if all(" " not in m for m in methods) else "variants", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel("final mean total reward (last 5 checkpoints)")
    return save_figure(fig, out, f"{name}-final-vs-er")


def draw_steps_to_threshold(name: str, summaries: list[dict[str, Any]], out: Path, fraction: str = "0.9") -> list[Path]:
    """Per method and ER, the step at which each seed first reached the fraction of the ceiling.

    Panels as the final-vs-ER figure's; colour by algorithm, marker by variant."""
    panels = final_vs_er_panels(sorted({s["method"] for s in summaries}))
    top = max((max(s["total_steps"]) for s in summaries), default=1)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), sharey=True, squeeze=False)
    for ax, methods in zip(axes[0], panels, strict=True):
        for i, method in enumerate(methods):
            offset = (i - (len(methods) - 1) / 2) * 0.002
            xs, ys, missed = [], [], []
            for s in (s for s in summaries if s["method"] == method):
                for step in s["steps_to"].get(fraction, {}).values():
                    (xs if step is not None else missed).append(s["error_rate"] + offset)
                    if step is not None:
                        ys.append(step)
            colour, _ = method_style(method, methods)
            marker = (
                "o" if " " not in method else ("s", "^", "D", "v")[[m for m in methods if " " in m].index(method) % 4]
            )
            ax.scatter(xs, ys, label=method, color=colour, s=18, marker=marker)
            if missed:
                ax.scatter(missed, [top * 1.05] * len(missed), marker="x", color=colour, s=18)
        ax.axhline(top * 1.05, color="grey", linewidth=0.5)
        ax.set_ylim(0, top * 1.1)
        ax.text(0.01, 0.97, "x: never reached", transform=ax.transAxes, fontsize=7, va="top")
        ax.set_xlabel("error rate")
        ax.set_xticks(sorted({s["error_rate"] for s in summaries}))
        ax.yaxis.set_major_formatter(plt.matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1e6:g} M"))
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel(f"steps to {float(fraction):.0%} of the scripted ceiling")
    return save_figure(fig, out, f"{name}-steps-to-{int(float(fraction) * 100)}")


def draw_distributions(name: str, cell: MethodCell, out: Path) -> list[Path]:
    """Figs. 8, 10: every evaluation episode's total per checkpoint, one panel per seed."""
    runs: list[RunResult] = cell.runs[:MAX_PANELS]
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 3.4), sharey=True, squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        evals = [e for e in run.evaluations if e["episode_rewards"]]
        if evals:
            steps = [e["step"] for e in evals]
            width = steps[-1] / max(len(steps), 1) * 0.6
            draw_boxes(ax, [e["episode_rewards"] for e in evals], steps, width, flier_size=6)
            ax.set_xlim(0, steps[-1] * 1.03)
        millions_axis(ax)
        ax.set_title(f"seed {run.row['seed']}", fontsize=9)
    axes[0][0].set_ylabel("total reward per episode")
    shown = f" (the first {len(runs)} of {len(cell.runs)} seeds)" if len(runs) < len(cell.runs) else ""
    fig.suptitle(f"{cell.method}, ER {cell.error_rate:g}: reward distribution per checkpoint{shown}", y=1.03)
    slug = re.sub(r"[^a-z0-9._-]", "", cell.method.lower().replace(" ", "_").replace("=", "-"))  # a plain file name
    return save_figure(fig, out, f"{name}-distribution-{slug}-er{cell.error_rate:g}")


SUMMARY_STYLES = {"1 M": "o", "4 M": "s"}
"""Marker by budget; colour by precision or shared settings (at most a few series a panel)."""


def draw_summary(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """VMA3C - A3C against ER, one panel per preset, a series per budget and precision: only the ERs run."""
    return draw_differences(rows, out, "summary-difference-vs-er", "VMA3C - A3C, final performance", "precision")


def draw_questions(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """One figure per question of :mod:`vmap_cli.analysis.questions`: its a - b against ER, as the summary's."""
    paths = []
    for text in dict.fromkeys(r["question"] for r in rows):
        mine = [r for r in rows if r["question"] == text]
        paths += draw_differences(mine, out, figure_stem(text), f"{mine[0]['a']} - {mine[0]['b']}", "settings")
    return paths


def draw_differences(rows: list[dict[str, Any]], out: Path, stem: str, ylabel: str, series: str) -> list[Path]:
    """A difference of final performances against ER, one panel per preset, a series per budget and value of
    ``series`` (the rows' precision, or the settings both methods share)."""
    presets = sorted({r["preset"] for r in rows})
    if not presets:
        return []
    fig, axes = plt.subplots(1, len(presets), figsize=(5.5 * len(presets), 4), squeeze=False)
    values = sorted({r[series] for r in rows})
    palette = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:olive")
    colours = {value: palette[i % len(palette)] for i, value in enumerate(values)}
    for ax, preset in zip(axes[0], presets, strict=True):
        mine = [r for r in rows if r["preset"] == preset]
        for budget, value in sorted({(f"{r['total_steps'] / 1e6:g} M", r[series]) for r in mine}):
            points = sorted(
                (r for r in mine if f"{r['total_steps'] / 1e6:g} M" == budget and r[series] == value),
                key=lambda r: r["error_rate"],
            )
            ers = [r["error_rate"] for r in points]
            gaps = [r["difference"] for r in points]
            means = [g["mean"] for g in gaps]
            below = [g["mean"] - g["low"] if g["low"] is not None else 0.0 for g in gaps]
            above = [g["high"] - g["mean"] if g["high"] is not None else 0.0 for g in gaps]
            ax.errorbar(
                ers, means, yerr=[below, above], fmt=SUMMARY_STYLES.get(budget, "^"), capsize=3, linestyle="none",
                color=colours[value], label=f"{budget}, {value}",
            )  # fmt: skip
        ax.axhline(0.0, color="grey", linewidth=0.8)
        ax.set_title(preset)
        ax.set_xlabel("error rate")
        ax.set_ylabel(ylabel)
        ax.set_xticks(sorted({r["error_rate"] for r in mine}))
        ax.legend(fontsize=8)
    return save_figure(fig, out, stem)


def scaling_label(method: str, common: set[str]) -> str:
    """A method as a scaling panel's legend shows it: without its view (the panel's) and the settings every
    method of the figure shares (the figure's title)."""
    algo, *settings = method.split()
    return " ".join([algo, *(s for s in settings if s not in common and not s.startswith(SCALING_RADIUS))])


def scaling_styles(labels: list[str]) -> dict[str, tuple[str, str, str]]:
    """Colour by algorithm; line style and marker by a label's place among those of its colour, so no two are alike
    (algorithms without a colour of their own share the fallback, and are told apart the same way)."""
    colours = {label: COLOURS.get(label.split()[0].lower(), "tab:green") for label in labels}
    styles = {}
    for label in labels:
        k = [other for other in labels if colours[other] == colours[label]].index(label)
        colour = colours[label]
        marker = ("o", *VARIANT_MARKERS)[k // len(VARIANT_STYLES) % (len(VARIANT_MARKERS) + 1)]
        styles[label] = (colour, VARIANT_STYLES[k % len(VARIANT_STYLES)], marker)
    return styles


def draw_scaling(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Per ER and protocol: final performance over the ceiling (top) and the median steps to 90 % of it (bottom)
    against the number of robots, a panel per view, a line per method; each preset at the largest budget its methods
    share (``drawn``), named under its robots."""
    paths = []
    for (er, checkpoints, eval_steps), group in scaling_groups(rows).items():
        drawn = [r for r in group if r["drawn"]]
        views = sorted({r["view"] for r in drawn}, key=lambda v: (v != "whole view", v))
        common = set.intersection(*(set(r["method"].split()[1:]) for r in drawn))
        labels = sorted({scaling_label(r["method"], common) for r in drawn})
        styles = scaling_styles(labels)
        top = max(r["total_steps"] for r in drawn) * 1.05
        fig, axes = plt.subplots(
            2, len(views), figsize=(5 * len(views), 7), sharey="row", squeeze=False, layout="constrained"
        )
        for (share, reach), view in zip(axes.T, views, strict=True):
            mine = [r for r in drawn if r["view"] == view]
            for label in sorted({scaling_label(r["method"], common) for r in mine}):
                points = sorted(
                    (r for r in mine if scaling_label(r["method"], common) == label), key=lambda r: r["robots"]
                )
                colour, style, marker = styles[label]
                robots = np.array([r["robots"] for r in points])
                y, low, high = (np.array(v) for v in zip(*(_bracket(r["fraction"]) for r in points), strict=True))
                line = {"color": colour, "linestyle": style, "marker": marker, "markersize": 4, "label": label}
                share.errorbar(robots, y, yerr=[y - low, high - y], capsize=3, **line)
                measured = [r for r in points if r["steps_to_reach"]]
                medians = [r["median_steps_to_reach"] for r in measured]
                steps = np.array([np.nan if m is None else m for m in medians])  # NaN: the line breaks there
                xs = np.array([r["robots"] for r in measured])
                reach.plot(xs, steps, **line)
                never = np.isnan(steps)
                reach.scatter(xs[never], [top] * int(never.sum()), marker="x", color=colour, s=24)
            share.axhline(1.0, color="grey", linestyle="--", linewidth=1, label="scripted ceiling")
            floors = sorted({(r["robots"], r["random_fraction"]) for r in mine if r["random_fraction"] is not None})
            if floors:
                share.plot(*zip(*floors, strict=True), color="grey", linestyle=":", linewidth=1, label="random policy")
            share.set_title(view)
            share.legend(fontsize=7, loc="best")
            reach.axhline(top, color="grey", linewidth=0.5)
            never_text = "x: the median seed never reached it"
            reach.text(0.99, 0.02, never_text, transform=reach.transAxes, fontsize=7, ha="right", va="bottom")
            reach.set_ylim(0, top * 1.05)
            reach.yaxis.set_major_formatter(plt.matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1e6:g} M"))
            reach.set_xlabel("robots (budget)")
            ticks = sorted({r["robots"] for r in mine})  # each panel its own: its budgets may differ
            budgets = [sorted({r["total_steps"] for r in mine if r["robots"] == n}) for n in ticks]
            names = [
                f"{n}\n" + ", ".join(f"{b / 1e6:g} M" for b in steps) for n, steps in zip(ticks, budgets, strict=True)
            ]
            reach.set_xticks(ticks, names)
            share.set_xticks(ticks)
        axes[0][0].set_ylabel("final performance / scripted ceiling")
        axes[1][0].set_ylabel(f"median steps to {SCALING_REACH * 100:g} % of the ceiling")
        shared = f"; every method {' '.join(sorted(common))}" if common else ""
        bars = "bars: the seed range below 5 seeds, a 95 % bootstrap interval from 5"
        title = f"ER {er:g}, {checkpoints} checkpoints of {eval_steps:,} evaluation steps{shared}\n{bars}"
        fig.suptitle(title, fontsize=9)
        paths += save_figure(fig, out, scaling_stem(er, checkpoints, eval_steps))
    return paths


def draw_figures(
    results: list[RunResult], experiments: dict[ExperimentKey, list[MethodCell]], report: dict[str, Any], out: Path
) -> dict[str, list[str]]:
    """Every figure of every experiment; returns experiment name -> its files."""
    figures: dict[str, list[str]] = {"summary": [str(p) for p in draw_summary(report.get("summary", []), out)]}
    figures["questions"] = [str(p) for p in draw_questions(report.get("questions", []), out)]
    figures["scaling"] = [str(p) for p in draw_scaling(report.get("scaling", []), out)]
    for exp, cells in zip(report["experiments"], experiments.values(), strict=True):
        name = exp["name"]
        paths = draw_curves(name, cells, out)
        paths += draw_final_vs_er(name, exp["cells"], out)
        paths += draw_steps_to_threshold(name, exp["cells"], out)
        lowest = min(c.error_rate for c in cells)
        for cell in cells:
            if cell.error_rate == lowest:
                paths += draw_distributions(name, cell, out)
        figures[name] = [str(p) for p in paths]
    return figures
