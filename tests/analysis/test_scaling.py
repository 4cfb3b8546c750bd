"""The scaling study's rows and figure: a method's fraction of the ceiling and its steps to 90 %, by robots.

Built from RunResults through ``build_report``, as an exported results folder is, so that the
rows are the report's own cells and not a hand-written copy of their keys.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import GRID_ROBOTS, grid_result

from vmap_cli.analysis.report import build_report
from vmap_cli.analysis.report_figures import draw_scaling, scaling_label, scaling_styles
from vmap_cli.analysis.scaling import figure_stem, scaling_markdown, view_of
from vmap_cli.analysis.stats import median_first_reach


def study() -> list:
    """VMA3C on three presets, six-agent at 2 M steps (its budget to flatten out), one of whose three seeds never
    reaches 90 %; A3C never reaching; VMA3C with R = 1 on two presets (not a series); VMA3C under another
    protocol on one preset (not a point of the paper-protocol series)."""
    found = []
    for preset in GRID_ROBOTS:
        budget = 2_000_000 if preset == "six-agent" else 1_000_000
        firsts = (200_000, 400_000, None) if preset == "six-agent" else (200_000, 300_000, 400_000)
        found += [
            grid_result(preset, "vma3c", s, 0.89, at, steps=budget) for s, at in zip((1, 2, 3), firsts, strict=True)
        ]
        found += [grid_result(preset, "a3c", s, 0.2, None, steps=budget) for s in (1, 2)]
        if preset != "six-agent":
            found.append(grid_result(preset, "vma3c", 1, 0.3, None, radius=1))
    found.append(grid_result("six-agent", "vma3c", 1, 0.8, 500_000, checkpoints=10))
    found.append(
        grid_result("six-agent", "vma3c", 1, 0.6, None)
    )  # six-agent also at 1 M: a row, not the figure's point
    return found


def test_the_median_seed_that_never_reached_is_not_reached() -> None:
    assert median_first_reach([200_000, 400_000, None]) == 400_000
    assert median_first_reach([200_000, None, None]) is None  # one lucky seed of three is no median
    assert median_first_reach([200_000, 400_000, 600_000, None]) == 500_000
    assert median_first_reach([200_000, None]) is None and median_first_reach([]) is None


def test_a_series_spans_budgets_and_keeps_protocols_apart() -> None:
    rows = build_report(study())["scaling"]
    vma3c = [r for r in rows if r["method"] == "VMA3C observation=grid precision=fp32"]
    assert [(r["preset"], r["total_steps"], r["drawn"]) for r in vma3c] == [
        ("two-agent", 1_000_000, True),
        ("four-agent", 1_000_000, True),
        ("six-agent", 1_000_000, False),
        ("six-agent", 2_000_000, True),
    ]
    assert {r["checkpoints"] for r in rows} == {40}  # the 10-checkpoint run is one preset: no series
    six = vma3c[-1]
    assert six["fraction"]["mean"] == pytest.approx(0.89) and six["robots"] == 6
    assert (six["reached"], six["measured"], six["median_steps_to_reach"]) == (2, 3, 400_000)
    a3c = [r for r in rows if r["method"].startswith("A3C")]
    assert len(a3c) == 3 and all(r["median_steps_to_reach"] is None and r["reached"] == 0 for r in a3c)
    assert not [r for r in rows if "observation_radius" in r["method"]]  # R = 1 on two presets: no series


def test_the_markdown_says_budgets_ranges_and_not_reached(tmp_path: Path) -> None:
    rows = build_report(study())["scaling"]
    paths = draw_scaling(rows, tmp_path)
    stem = figure_stem(0.05, 40, 10_000)
    assert stem == "scaling-er0.05" and figure_stem(0.05, 10, 2_000) == "scaling-er0.05-10x2000"
    assert sorted(p.name for p in paths) == [f"{stem}.png", f"{stem}.svg"] and all(p.stat().st_size for p in paths)
    text = "\n".join(scaling_markdown(rows, str, [str(p) for p in paths]))
    assert "### ER 0.05, 40 checkpoints of 10,000 evaluation steps" in text
    assert "final / ceiling (%) [range or CI]" in text
    method = "VMA3C observation=grid precision=fp32"
    assert f"| {method} | six-agent | 6 | 2 M | 89 [89, 89] | 3 | 2 of 3, median 0.40 M |" in text
    assert "| 2 of 2, median not reached |" not in text and "0 of 2, median not reached" in text
    assert f"![{stem}]({tmp_path / stem}.png)" in text
    assert scaling_markdown([], str, []) == []


def test_a_panel_per_view_and_no_two_lines_alike() -> None:
    assert view_of("VMA3C observation=grid precision=fp32") == "whole view"
    assert view_of("VMA3C observation=grid observation_radius=2") == "R = 2"
    common = {"observation=grid", "precision=fp32"}
    assert scaling_label("VMA3C map_all=True observation=grid observation_radius=1 precision=fp32", common) == (
        "VMA3C map_all=True"
    )
    labels = ["A3C", "VMA3C", "VMA3C map_all=True", "VMA3C memory=lstm", "VMA3C a=1", "VMA3C b=2", "VMAPPO"]
    styles = scaling_styles(labels)
    assert len(set(styles.values())) == len(labels)
    assert styles["A3C"][0] != styles["VMA3C"][0] != styles["VMAPPO"][0]  # colour by algorithm
