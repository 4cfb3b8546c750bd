"""The scaling study's rows and figure: a method's fraction of the ceiling and its steps to 90 %, by robots."""

from __future__ import annotations

from pathlib import Path

from vmap_cli.analysis.report_figures import draw_scaling
from vmap_cli.analysis.scaling import figure_stem, scaling_markdown, scaling_rows


def cell(method: str, robots: int, ceiling: float, finals: list[float], reached: dict) -> dict:
    return {
        "method": method,
        "error_rate": 0.05,
        "finals": finals,
        "ceiling": ceiling,
        "n_robots": robots,
        "steps_to": {"0.9": reached, "0.95": {}},
        "machines": {"amd-epyc-avx2": len(finals)},
    }


def experiments() -> list[dict]:
    sizes = {"two-agent": (2, 500.0), "four-agent": (4, 1000.0), "ten-agent": (10, 2000.0)}
    found = []
    for preset, (robots, ceiling) in sizes.items():
        cells = [
            cell("VMA3C", robots, ceiling, [0.9 * ceiling, 0.8 * ceiling], {1: 400_000, 2: None}),
            cell("A3C", robots, ceiling, [0.2 * ceiling, 0.2 * ceiling], {1: None, 2: None}),
        ]
        if preset != "ten-agent":  # a series on two presets: not a study of scale
            cells.append(cell("A3C memory=lstm", robots, ceiling, [0.5 * ceiling], {1: None}))
        cells.append(cell("VMA3C (greedy)", robots, ceiling, [0.7 * ceiling], {}))  # a replay: no curve from 0
        found.append({"preset": preset, "total_steps": 1_000_000, "checkpoints": 40, "eval_steps": 10_000})
        found[-1]["cells"] = cells
    # the same method on one preset under another protocol: not a point of the series above
    other = {"preset": "ten-agent", "total_steps": 1_000_000, "checkpoints": 10, "eval_steps": 2_000}
    other["cells"] = [cell("VMA3C", 10, 2000.0, [100.0], {1: None})]
    return [*found, other]


def test_a_series_on_three_presets_is_a_row_a_preset_in_robot_order() -> None:
    rows = scaling_rows(experiments())
    assert {r["method"] for r in rows} == {"A3C", "VMA3C", "VMA3C (greedy)"}
    for method in ("A3C", "VMA3C"):
        assert [r["robots"] for r in rows if r["method"] == method] == [2, 4, 10]  # one protocol's points alone
    vma3c = [r for r in rows if r["method"] == "VMA3C"]
    assert [round(r["fraction"]["mean"], 6) for r in vma3c] == [0.85, 0.85, 0.85]  # over each preset's ceiling
    assert (vma3c[0]["fraction"]["low"], vma3c[0]["fraction"]["high"]) == (0.8, 0.9)
    assert vma3c[0]["reached"] == 1 and vma3c[0]["median_steps_to_reach"] == 400_000
    assert all(r["reached"] == 0 and r["median_steps_to_reach"] is None for r in rows if r["method"] == "A3C")
    greedy = [r for r in rows if r["method"] == "VMA3C (greedy)"]
    assert all(r["measured"] == 0 and r["fraction"]["low"] is None for r in greedy)  # one seed, no curve


def test_the_markdown_and_the_figure(tmp_path: Path) -> None:
    rows = scaling_rows(experiments())
    paths = draw_scaling(rows, tmp_path)
    stem = figure_stem(0.05, 1_000_000)
    assert sorted(p.name for p in paths) == [f"{stem}.png", f"{stem}.svg"] and all(p.stat().st_size for p in paths)
    text = "\n".join(scaling_markdown(rows, str, [str(p) for p in paths]))
    assert "### ER 0.05, 1 M steps" in text
    assert "| VMA3C | ten-agent | 10 | 85 [80, 90] | 2 | 1 of 2, median 0.40 M |" in text
    assert "| VMA3C (greedy) | ten-agent | 10 | 70 (1 seed) | 1 | - |" in text
    assert f"![{stem}]({tmp_path / stem}.png)" in text
    assert scaling_markdown([], str, []) == []
