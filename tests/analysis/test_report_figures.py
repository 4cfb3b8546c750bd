"""The report's figures: a few series a panel, and no line across error rates that were never run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest

from vmap_cli.analysis import report_figures
from vmap_cli.analysis.plot import draw_boxes

METHODS = ["A3C", "VMA3C", *(f"VMA3C lr={k}" for k in range(5)), "A3C comm_map=blank"]


def summary(method: str, er: float) -> dict[str, Any]:
    final = {"mean": 100.0 + er * 1000, "low": 90.0, "high": 200.0}
    return {
        "method": method, "error_rate": er, "final": final, "ceiling": 500.0, "random": 30.0,
        "total_steps": [1_000_000], "steps_to": {"0.9": {1: None, 2: 500_000}},
    }  # fmt: skip


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    figures: list[Any] = []
    monkeypatch.setattr(report_figures, "save_figure", lambda fig, out, name: figures.append(fig) or [])
    return figures


def test_final_vs_er_has_at_most_six_legend_entries_a_panel_and_joins_only_neighbouring_ers(drawn) -> None:
    ers = {m: [0.01, 0.05] if "lr" in m else [0.01, 0.02, 0.03, 0.05] for m in METHODS}
    report_figures.draw_final_vs_er("x", [summary(m, er) for m in METHODS for er in ers[m]], Path("."))
    (fig,) = drawn
    assert len(fig.axes) == 3  # the paper's two, then 6 variants 4 a panel
    for ax in fig.axes:
        assert len(ax.get_legend().get_texts()) <= 6
        for line in ax.get_lines():
            xs = np.asarray(line.get_xdata(), dtype=float)
            if line.get_linestyle() not in ("None", "") and xs.size > 1:
                assert np.diff(xs).max() <= report_figures.ER_STEP * 1.001, line.get_label()
        assert sorted(ax.get_xticks()) == [0.01, 0.02, 0.03, 0.05]  # only the ERs run


def test_steps_to_threshold_panels_as_final_vs_er(drawn) -> None:
    report_figures.draw_steps_to_threshold("x", [summary(m, 0.01) for m in METHODS], Path("."))
    (fig,) = drawn
    assert len(fig.axes) == 3
    assert all(len(ax.get_legend().get_texts()) <= 4 for ax in fig.axes)


def test_the_curves_of_one_error_rate_keep_their_layout(tmp_path: Path) -> None:
    """One 4-inch column is narrower than a legend of long method names: the constrained layout must not collapse."""
    import warnings
    from types import SimpleNamespace

    from vmap_cli.analysis.report import MethodCell

    run = SimpleNamespace(steps=[512, 1_024], means=[30.0, 20.0], row={"ceiling_mean": 510.0})
    cells = [
        MethodCell(method, method.split()[0].lower(), 0.05, [run])
        for method in (
            f"{algo} observation=grid t_max=32 num_envs=4 precision=fp32 ppo_minibatches=2"
            for algo in ("PPO", "VMAPPO")
        )
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = report_figures.draw_curves("one-er", cells, tmp_path)
    assert sorted(p.name for p in paths) == ["one-er-curves.png", "one-er-curves.svg"]


def test_the_boxes_are_what_matplotlibs_boxplot_draws() -> None:
    """draw_boxes (three artists a panel) against ax.boxplot (seven a box) on the same samples: the same box,
    median, whiskers, caps and outliers."""
    rng = np.random.default_rng(0)
    samples = [list(rng.normal(100 * i, 10, 50)) + [100 * i + 80] for i in range(1, 4)]
    positions, width = [1000.0, 2000.0, 3000.0], 400.0
    fig, (mine, theirs) = plt.subplots(1, 2)
    draw_boxes(mine, samples, positions, width, flier_size=6)
    drawn = theirs.boxplot(samples, positions=positions, widths=width, manage_ticks=False)
    frames, medians = (np.concatenate(c.get_segments()) for c in mine.collections)
    expected = np.concatenate(
        [np.c_[line.get_xdata(), line.get_ydata()] for box in range(3) for kind in ("boxes", "whiskers", "caps")
         for line in (drawn[kind][box:box + 1] if kind == "boxes" else drawn[kind][2 * box:2 * box + 2])]
    )  # fmt: skip
    assert np.allclose(frames, expected)
    assert np.allclose(medians, np.concatenate([np.c_[m.get_xdata(), m.get_ydata()] for m in drawn["medians"]]))
    (fliers,) = mine.get_lines()
    theirs_fliers = np.concatenate([np.c_[f.get_xdata(), f.get_ydata()] for f in drawn["fliers"]])
    assert len(theirs_fliers) >= 3 and np.allclose(np.c_[fliers.get_xdata(), fliers.get_ydata()], theirs_fliers)
    plt.close(fig)
