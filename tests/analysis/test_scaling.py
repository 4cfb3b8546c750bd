"""The scaling study's rows and figure: a method's fraction of the ceiling and its steps to 90 %, by robots.

Built from RunResults through ``build_report``, as an exported results folder is, so that the
rows are the report's own cells and not a hand-written copy of their keys.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import GRID_CEILING, grid_result

from vmap_cli.analysis.questions import REACH as QUESTIONS_REACH
from vmap_cli.analysis.report import THRESHOLDS, build_report
from vmap_cli.analysis.report_figures import draw_scaling, scaling_label, scaling_styles
from vmap_cli.analysis.scaling import REACH, figure_stem, rise_text, scaling_markdown, view_of
from vmap_cli.analysis.stats import first_reach_text, median_first_reach

VMA3C = "VMA3C observation=grid precision=fp32"


def study() -> list:
    """VMA3C (3 seeds) and A3C (2, never reaching 90 %) on three presets, six-agent at 2 M steps (its budget to
    flatten out), where one VMA3C seed never reaches 90 %; VMA3C at 1 M there too (a row, not drawn beside A3C's
    2 M); VMA3C with R = 1 on the three presets at 1 M (a panel of its own), with R = 2 on two (no series); VMA3C
    under another protocol on one preset (no point of the paper-protocol series)."""
    found = []
    for preset in GRID_CEILING:
        budget = 2_000_000 if preset == "six-agent" else 1_000_000
        firsts = (200_000, 400_000, None) if preset == "six-agent" else (200_000, 300_000, 400_000)
        for seed, first in zip((1, 2, 3), firsts, strict=True):
            found.append(grid_result(preset, "vma3c", seed, 0.89, first, steps=budget))
        found += [grid_result(preset, "a3c", s, 0.2, None, steps=budget, stuck=True) for s in (1, 2)]
        found.append(grid_result(preset, "vma3c", 1, 0.3, None, radius=1))
        if preset != "six-agent":
            found.append(grid_result(preset, "vma3c", 1, 0.3, None, radius=2))
    found.append(grid_result("six-agent", "vma3c", 1, 0.8, 500_000, checkpoints=10))
    found.append(grid_result("six-agent", "vma3c", 1, 0.6, None))
    return found


def test_the_median_seed_that_never_reached_is_not_reached() -> None:
    assert median_first_reach([200_000, 400_000, None]) == 400_000
    assert median_first_reach([200_000, None, None]) is None  # one lucky seed of three is no median
    assert median_first_reach([200_000, 400_000, 600_000, None]) == 500_000
    assert median_first_reach([200_000, None]) is None and median_first_reach([]) is None


def test_every_table_says_a_first_reach_one_way() -> None:
    assert first_reach_text([200_000, 400_000, None]) == "2/3, median 0.40 M"
    assert first_reach_text([200_000, None, None]) == "1/3, median not reached"
    assert first_reach_text([None, None]) == "0/2" and first_reach_text([]) == "-"  # []: no curve from step 0


def test_the_sections_read_levels_the_report_computes() -> None:
    assert REACH in THRESHOLDS and QUESTIONS_REACH in THRESHOLDS


def test_a_series_spans_budgets_and_keeps_protocols_and_views_apart() -> None:
    rows = build_report(study())["scaling"]
    vma3c = [r for r in rows if r["method"] == VMA3C]
    assert [(r["preset"], r["total_steps"], r["drawn"]) for r in vma3c] == [
        ("two-agent", 1_000_000, True),
        ("four-agent", 1_000_000, True),
        ("six-agent", 1_000_000, False),  # A3C ran six-agent at 2 M alone: the panel draws 2 M
        ("six-agent", 2_000_000, True),
    ]
    assert {r["checkpoints"] for r in rows} == {40}  # the 10-checkpoint run is one preset: no series
    six = vma3c[-1]
    assert six["fraction"]["mean"] == pytest.approx(0.89) and six["robots"] == 6
    assert six["steps_to_reach"] == [200_000, 400_000, None] and six["median_steps_to_reach"] == 400_000
    assert six["late_rise"] == pytest.approx((-0.06 - 0.06 + 0.39) / 3)  # the seed that never reached 90 % rose late
    a3c = [r for r in rows if r["method"].startswith("A3C")]
    assert len(a3c) == 3 and all(r["median_steps_to_reach"] is None for r in a3c)
    narrow = [r for r in rows if r["view"] == "R = 1"]
    assert [(r["robots"], r["drawn"]) for r in narrow] == [(2, True), (4, True), (6, True)]  # its own panel's 1 M
    assert not [r for r in rows if r["view"] == "R = 2"]  # two presets: no series


def test_the_markdown_says_budgets_ranges_and_not_reached(tmp_path: Path) -> None:
    rows = build_report(study())["scaling"]
    paths = draw_scaling(rows, tmp_path)
    stem = figure_stem(0.05, 40, 10_000)
    assert stem == "scaling-er0.05" and figure_stem(0.05, 10, 2_000) == "scaling-er0.05-10x2000"
    assert sorted(p.name for p in paths) == [f"{stem}.png", f"{stem}.svg"] and all(p.stat().st_size for p in paths)
    text = "\n".join(scaling_markdown(rows, [str(p) for p in paths]))
    assert "### ER 0.05, 40 checkpoints of 10,000 evaluation steps" in text
    assert "final / ceiling (%) [range or CI]" in text
    assert f"| {VMA3C} | six-agent | 6 | 2 M | 89 [89, 89] | 1 | 3 | 2/3, median 0.40 M | +9, rising |" in text
    assert "| A3C observation=grid precision=fp32 | two-agent | 2 | 1 M | 20 [20, 20] | 2 | 2 | 0/2 | -30 |" in text
    assert f"![{stem}]({tmp_path / stem}.png)" in text
    assert scaling_markdown([], []) == []
    assert [rise_text(r) for r in (0.12, 0.05, -0.004, None)] == ["+12, rising", "+5", "0", "-"]


def test_the_figure_has_a_panel_per_view_and_no_two_lines_alike(tmp_path: Path, monkeypatch) -> None:
    import matplotlib.pyplot as plt

    drawn = []
    monkeypatch.setattr(plt, "close", lambda fig=None: drawn.append(fig))  # keep the figure to look at
    draw_scaling(build_report(study())["scaling"], tmp_path)
    fig = next(f for f in drawn if f is not None)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == ["whole view", "R = 1"]
    (floor,) = [line for line in fig.axes[0].get_lines() if line.get_label() == "random policy"]
    assert list(floor.get_xdata()) == [2, 4, 6]
    assert list(floor.get_ydata()) == pytest.approx([10 / GRID_CEILING[p] for p in GRID_CEILING])  # random: 10
    reach = fig.axes[len(titles)]  # the steps-to-90 % panel under the whole view's
    lines = {line.get_label(): (line.get_color(), line.get_linestyle()) for line in reach.get_lines()}
    assert {"A3C", "VMA3C"} <= set(lines) and lines["A3C"] != lines["VMA3C"]
    labels = [t.get_text() for t in reach.get_xticklabels()]
    assert labels == ["2\n1 M", "4\n1 M", "6\n2 M"]


def test_a_legend_drops_the_view_and_the_shared_settings_and_styles_are_unique() -> None:
    assert view_of(VMA3C) == "whole view"
    assert view_of("VMA3C observation=grid observation_radius=2") == "R = 2"
    common = {"observation=grid", "precision=fp32"}
    assert scaling_label("VMA3C map_all=True observation=grid observation_radius=1 precision=fp32", common) == (
        "VMA3C map_all=True"
    )
    labels = ["A3C", "VMA3C", "VMA3C map_all=True", "VMA3C memory=lstm", "VMA3C a=1", "VMA3C b=2", "VMAPPO", "X"]
    labels += ["Y", "Y z=1"]  # algorithms without a colour of their own share the fallback
    styles = scaling_styles(labels)
    assert len(set(styles.values())) == len(labels)
    assert len({styles[name][0] for name in ("A3C", "VMA3C", "VMAPPO")}) == 3  # colour by algorithm
