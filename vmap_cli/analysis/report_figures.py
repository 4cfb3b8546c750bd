"""The report's figures: the paper's kinds (Figs. 8-13) with across-seed bands, final reward
against ER, and the steps each seed took to reach 90 % of the scripted ceiling."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from vmap_cli.analysis.plot import COLOURS, draw_seed_curve, millions_axis, save_figure
from vmap_cli.analysis.report import ExperimentKey, MethodCell
from vmap_cli.store.results import RunResult

MAX_PANELS = 5
"""Distribution figures show at most this many seeds, one panel each."""


def colours_of(methods: list[str]) -> dict[str, str]:
    """One colour per method in every figure: the paper's two for the default methods."""
    others = [m for m in sorted(set(methods)) if m.lower() not in COLOURS]
    taken = {matplotlib.colors.to_rgb(c) for c in COLOURS.values()}
    palette = [c for c in plt.get_cmap("tab10").colors if matplotlib.colors.to_rgb(c) not in taken]
    found = {m: COLOURS[m.lower()] for m in methods if m.lower() in COLOURS}
    found.update({m: matplotlib.colors.to_hex(palette[(i + 2) % len(palette)]) for i, m in enumerate(others)})
    return found


def draw_curves(name: str, cells: list[MethodCell], out: Path) -> list[Path]:
    """Figs. 9, 11-13: per ER a panel; per method the mean over seeds with its 95 % band."""
    ers = sorted({c.error_rate for c in cells})
    colours = colours_of([c.method for c in cells])
    fig, axes = plt.subplots(1, len(ers), figsize=(4 * len(ers), 3.6), sharey=True, squeeze=False)
    for ax, er in zip(axes[0], ers, strict=True):
        mine = [c for c in cells if c.error_rate == er]
        for cell in mine:
            runs = [(r.steps, r.means) for r in cell.runs]
            draw_seed_curve(ax, runs, cell.method, colours[cell.method], say_seeds=False)
        ceilings = [r.row["ceiling_mean"] for c in mine for r in c.runs if r.row["ceiling_mean"] is not None]
        if ceilings:
            ax.axhline(np.mean(ceilings), linestyle="--", color="grey", linewidth=1, label="scripted ceiling")
        millions_axis(ax)
        ax.set_title(f"ER = {er:g}")
    axes[0][0].set_ylabel("mean total reward")
    _legend_below(fig, axes[0])
    fig.suptitle("mean over seeds; band: 95 % bootstrap CI over seeds (none: one seed)", fontsize=9, y=1.02)
    return save_figure(fig, out, f"{name}-curves")


def _legend_below(fig: plt.Figure, axes: Any) -> None:
    """One legend for every panel: each method once, under the figure."""
    handles: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    fig.legend(handles.values(), handles.keys(), loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=2, fontsize=8)


def draw_final_vs_er(name: str, summaries: list[dict[str, Any]], out: Path) -> list[Path]:
    """Final performance (last 5 checkpoints) per method against ER, with 95 % intervals over seeds."""
    fig, ax = plt.subplots(figsize=(6, 4))
    methods = sorted({s["method"] for s in summaries})
    colours = colours_of(methods)
    for method in methods:
        mine = sorted((s for s in summaries if s["method"] == method and s["final"]), key=lambda s: s["error_rate"])
        x = [s["error_rate"] for s in mine]
        y = np.array([s["final"]["mean"] for s in mine])
        low = np.array([s["final"]["low"] if s["final"]["low"] is not None else s["final"]["mean"] for s in mine])
        high = np.array([s["final"]["high"] if s["final"]["high"] is not None else s["final"]["mean"] for s in mine])
        ax.errorbar(x, y, yerr=[y - low, high - y], marker="o", capsize=3, label=method, color=colours[method])
    by_er = {s["error_rate"]: s for s in summaries}
    ers = sorted(by_er)
    ax.plot(ers, [by_er[e]["ceiling"] for e in ers], "k--", linewidth=1, label="scripted ceiling")
    ax.plot(ers, [by_er[e]["random"] for e in ers], "k:", linewidth=1, label="random policy")
    ax.set_xlabel("error rate")
    ax.set_ylabel("final mean total reward (last 5 checkpoints)")
    _legend_below(fig, [ax])
    return save_figure(fig, out, f"{name}-final-vs-er")


def draw_steps_to_threshold(name: str, summaries: list[dict[str, Any]], out: Path, fraction: str = "0.9") -> list[Path]:
    """Per method and ER, the step at which each seed first reached the fraction of the ceiling."""
    fig, ax = plt.subplots(figsize=(6, 4))
    methods = sorted({s["method"] for s in summaries})
    colours = colours_of(methods)
    top = max((max(s["total_steps"]) for s in summaries), default=1)
    for i, method in enumerate(methods):
        offset = (i - (len(methods) - 1) / 2) * 0.002
        xs, ys, missed = [], [], []
        for s in (s for s in summaries if s["method"] == method):
            for step in s["steps_to"].get(fraction, {}).values():
                (xs if step is not None else missed).append(s["error_rate"] + offset)
                if step is not None:
                    ys.append(step)
        colour = colours[method]
        ax.scatter(xs, ys, label=method, color=colour, s=18)
        if missed:
            ax.scatter(missed, [top * 1.05] * len(missed), marker="x", color=colour, s=18)
    ax.axhline(top * 1.05, color="grey", linewidth=0.5)
    ax.set_ylim(0, top * 1.1)
    ax.text(0.01, 0.97, "x: never reached", transform=ax.transAxes, fontsize=7, va="top")
    ax.set_xlabel("error rate")
    ax.set_ylabel(f"steps to {float(fraction):.0%} of the scripted ceiling")
    ax.yaxis.set_major_formatter(plt.matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1e6:g} M"))
    _legend_below(fig, [ax])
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
            ax.boxplot([e["episode_rewards"] for e in evals], positions=steps, widths=width, manage_ticks=False)
            ax.set_xlim(0, steps[-1] * 1.03)
        millions_axis(ax)
        ax.set_title(f"seed {run.row['seed']}", fontsize=9)
    axes[0][0].set_ylabel("total reward per episode")
    shown = f" (the first {len(runs)} of {len(cell.runs)} seeds)" if len(runs) < len(cell.runs) else ""
    fig.suptitle(f"{cell.method}, ER {cell.error_rate:g}: reward distribution per checkpoint{shown}", y=1.03)
    slug = re.sub(r"[^a-z0-9._-]", "", cell.method.lower().replace(" ", "_").replace("=", "-"))  # a plain file name
    return save_figure(fig, out, f"{name}-distribution-{slug}-er{cell.error_rate:g}")


SUMMARY_STYLES = {"1 M": "o", "4 M": "s"}
"""Marker by budget; colour by precision (at most a few series a panel)."""


def draw_summary(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """VMA3C - A3C against ER, one panel per preset, a series per budget and precision: only the ERs run."""
    presets = sorted({r["preset"] for r in rows})
    if not presets:
        return []
    fig, axes = plt.subplots(1, len(presets), figsize=(5.5 * len(presets), 4), squeeze=False)
    precisions = sorted({r["precision"] for r in rows})
    colours = dict(zip(precisions, ("tab:blue", "tab:orange", "tab:green", "tab:purple"), strict=False))
    for ax, preset in zip(axes[0], presets, strict=True):
        mine = [r for r in rows if r["preset"] == preset]
        for budget, precision in sorted({(f"{r['total_steps'] / 1e6:g} M", r["precision"]) for r in mine}):
            series = sorted(
                (r for r in mine if f"{r['total_steps'] / 1e6:g} M" == budget and r["precision"] == precision),
                key=lambda r: r["error_rate"],
            )
            ers = [r["error_rate"] for r in series]
            gaps = [r["difference"] for r in series]
            means = [g["mean"] for g in gaps]
            below = [g["mean"] - g["low"] if g["low"] is not None else 0.0 for g in gaps]
            above = [g["high"] - g["mean"] if g["high"] is not None else 0.0 for g in gaps]
            ax.errorbar(
                ers, means, yerr=[below, above], fmt=SUMMARY_STYLES.get(budget, "^"), capsize=3, linestyle="none",
                color=colours[precision], label=f"{budget}, {precision}",
            )  # fmt: skip
        ax.axhline(0.0, color="grey", linewidth=0.8)
        ax.set_title(preset)
        ax.set_xlabel("error rate")
        ax.set_ylabel("VMA3C - A3C, final performance")
        ax.set_xticks(sorted({r["error_rate"] for r in mine}))
        ax.legend(fontsize=8)
    return save_figure(fig, out, "summary-difference-vs-er")


def draw_figures(
    results: list[RunResult], experiments: dict[ExperimentKey, list[MethodCell]], report: dict[str, Any], out: Path
) -> dict[str, list[str]]:
    """Every figure of every experiment; returns experiment name -> its files."""
    figures: dict[str, list[str]] = {"summary": [str(p) for p in draw_summary(report.get("summary", []), out)]}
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
