"""The verdicts on the paper's claims (vmap_cli/analysis/verdicts.py): each rule, on cells whose answer is known."""

from __future__ import annotations

import pytest

from envs.config import make_config
from envs.optimum import optimum
from vmap_cli.analysis.verdicts import OPTIMUM_AT_ER_0, judge, precision_of


def cell(method: str, er: float, mean: float, ceiling: float = 500.0, seeds: int = 3, pickup: float = 300.0) -> dict:
    algo = method.split()[0].lower()
    interval = {"mean": mean, "low": mean - 5 if seeds > 1 else None, "high": mean + 5 if seeds > 1 else None}
    return {
        "method": method,
        "algo": algo,
        "error_rate": er,
        "seeds": list(range(1, seeds + 1)),
        "final": interval,
        "robots": {"pickup_0": pickup, "mechanic_0": 20.0},
        "ceiling": ceiling,
        "random": 25.0,
        "fraction_of_ceiling": mean / ceiling,
    }


def verdicts(preset: str, *cells: dict) -> dict[str, str]:
    return {v["claim"]: v["verdict"] for v in judge({"preset": preset, "cells": list(cells)})}


def test_e1_a_high_vma3c_and_a_stuck_a3c_reproduce_the_paper():
    found = verdicts("two-agent", cell("VMA3C", 0.01, 460.0), cell("A3C", 0.01, 30.0, pickup=10.0))
    assert found == {
        "VMA3C, ER 0.01: ~500, about the optimum": "reproduced",
        "A3C, ER 0.01: poor, stuck after picking": "reproduced",
    }


def test_e1_levels_and_too_few_seeds():
    assert verdicts("two-agent", cell("VMA3C", 0.01, 300.0))["VMA3C, ER 0.01: ~500, about the optimum"] == "partly"
    assert (
        verdicts("two-agent", cell("VMA3C", 0.01, 50.0))["VMA3C, ER 0.01: ~500, about the optimum"] == "not reproduced"
    )
    one = verdicts("two-agent", cell("VMA3C", 0.01, 460.0, seeds=1))
    assert one["VMA3C, ER 0.01: ~500, about the optimum"] == "reproduced (provisional: 1 seed)"
    learning = verdicts("two-agent", cell("A3C", 0.01, 30.0, pickup=25.0))  # its pick-up robot drops: not stuck
    assert learning["A3C, ER 0.01: poor, stuck after picking"] == "not reproduced"


def test_e2_a3c_near_300_reproduces_and_at_the_random_level_does_not():
    near = verdicts("three-agent", cell("VMA3C", 0.01, 700.0, 770.0), cell("A3C", 0.01, 280.0, 770.0))
    assert near["A3C, ER 0.01: at most ~300"] == "reproduced"
    assert near["VMA3C ~200 % higher than A3C"] == "not reproduced"  # 700 / 280 = 2.5
    low = verdicts("three-agent", cell("VMA3C", 0.01, 700.0, 770.0), cell("A3C", 0.01, 60.0, 770.0))
    assert low["A3C, ER 0.01: at most ~300"] == "not reproduced" and low["VMA3C ~200 % higher than A3C"] == "reproduced"
    high = judge({"preset": "three-agent", "cells": [cell("A3C", 0.01, 700.0, 770.0)]})
    assert high[0]["verdict"] == "not reproduced" and "far above the paper's ~300" in high[0]["reason"]


def test_e3_vma3c_high_at_every_er_some_or_none_and_a_better_variant_is_named():
    high = [cell("VMA3C", er, 470.0) for er in (0.02, 0.05)]
    assert verdicts("two-agent", *high)["two-agent: VMA3C stays high whatever the ER"] == "reproduced"
    some = [cell("VMA3C", 0.02, 470.0), cell("VMA3C", 0.05, 100.0)]
    assert verdicts("two-agent", *some)["two-agent: VMA3C stays high whatever the ER"] == "partly"
    variant = cell("VMA3C er_schedule=0:0.01,600000", 0.05, 480.0)
    (e3,) = [
        v
        for v in judge({"preset": "two-agent", "cells": [cell("VMA3C", 0.05, 100.0), variant]})
        if "E3" in v["experiment"]
    ]
    assert (
        e3["verdict"] == "not reproduced"
        and "at ER 0.05 `VMA3C er_schedule=0:0.01,600000` reaches 480.0" in e3["reason"]
    )


def test_e3_a3c_must_be_poor_and_rise_with_the_er():
    rising = [cell("A3C", er, m) for er, m in ((0.01, 30.0), (0.03, 60.0), (0.05, 90.0))]
    assert verdicts("two-agent", *rising)["two-agent: A3C stays poor, its mean rising with the ER"] == "reproduced"
    flat = [cell("A3C", er, m) for er, m in ((0.01, 30.0), (0.03, 60.0), (0.05, 55.0))]
    assert verdicts("two-agent", *flat)["two-agent: A3C stays poor, its mean rising with the ER"] == "partly"
    good = [cell("A3C", er, m) for er, m in ((0.01, 30.0), (0.03, 400.0), (0.05, 300.0))]
    assert verdicts("two-agent", *good)["two-agent: A3C stays poor, its mean rising with the ER"] == "not reproduced"


def test_the_papers_methods_in_fp32_are_judged_apart_and_labelled():
    """A3C/VMA3C precision=fp32 get verdicts of their own ("E1 (fp32)"); neither precision's numbers
    leak into the other's verdict: the better variants named are those of the same precision."""
    cells = [
        cell("VMA3C", 0.01, 300.0),
        cell("VMA3C precision=fp32", 0.01, 460.0),
        cell("A3C precision=fp32", 0.01, 30.0, pickup=10.0),
        cell("VMA3C comm_map=separate", 0.01, 455.0),
        cell("VMA3C comm_map=separate precision=fp32", 0.01, 470.0),
    ]
    found = {(v["experiment"], v["claim"]): v for v in judge({"preset": "two-agent", "cells": cells})}
    assert set(found) == {("E1", E1_VMA3C), ("E1 (fp32)", E1_VMA3C), ("E1 (fp32)", E1_A3C)}
    default, fp32 = found[("E1", E1_VMA3C)], found[("E1 (fp32)", E1_VMA3C)]
    assert default["verdict"] == "partly"
    assert "`VMA3C comm_map=separate` reaches 455.0" in default["reason"]
    assert "precision=fp32" not in default["reason"] and "460.0 (" not in default["reason"]
    assert fp32["verdict"] == "reproduced"
    assert "`VMA3C comm_map=separate precision=fp32` reaches 470.0" in fp32["reason"]
    assert "`VMA3C comm_map=separate` " not in fp32["reason"]
    assert found[("E1 (fp32)", E1_A3C)]["verdict"] == "reproduced"
    e3 = judge({"preset": "two-agent", "cells": [cell("VMA3C precision=fp32", 0.05, 100.0)]})
    assert [(v["experiment"], v["verdict"]) for v in e3] == [("E3 (fp32)", "not reproduced")]


@pytest.mark.parametrize(
    ("method", "precision"),
    [
        ("VMA3C", ""),
        ("A3C precision=fp32", "fp32"),
        ("VMA3C precision=fp32 entropy_beta=0.03", None),
        ("VMA3C er_schedule=0:0.01,600000", None),
        ("PPO", None),
    ],
)
def test_precision_of_names_only_the_papers_methods(method: str, precision: str | None) -> None:
    assert precision_of(method) == precision


def test_other_layouts_are_not_judged():
    assert judge({"preset": "custom", "cells": [cell("VMA3C", 0.01, 460.0)]}) == []


E1_VMA3C, E1_A3C, E2_A3C, RATIO = (
    "VMA3C, ER 0.01: ~500, about the optimum",
    "A3C, ER 0.01: poor, stuck after picking",
    "A3C, ER 0.01: at most ~300",
    "VMA3C ~200 % higher than A3C",
)


@pytest.mark.parametrize(
    ("mean", "verdict"), [(450.0, "reproduced"), (449.0, "partly"), (101.0, "partly"), (100.0, "not reproduced")]
)
def test_vma3c_at_the_edges_of_high_and_poor(mean: float, verdict: str) -> None:
    """90 % of the scripted ceiling is high, 20 % is poor: the edges themselves (ceiling 500)."""
    assert verdicts("two-agent", cell("VMA3C", 0.01, mean))[E1_VMA3C] == verdict


@pytest.mark.parametrize(
    ("mean", "verdict"),
    [(360.0, "reproduced"), (361.0, "not reproduced"), (150.0, "reproduced"), (149.0, "not reproduced")],
)
def test_e2_a3c_within_half_and_six_fifths_of_the_papers_300(mean: float, verdict: str) -> None:
    assert verdicts("three-agent", cell("A3C", 0.01, mean, 770.0))[E2_A3C] == verdict


@pytest.mark.parametrize(("vma3c", "verdict"), [(600.0, "reproduced"), (599.0, "not reproduced")])
def test_vma3c_three_times_a3c_is_200_percent_higher(vma3c: float, verdict: str) -> None:
    found = verdicts("three-agent", cell("VMA3C", 0.01, vma3c, 770.0), cell("A3C", 0.01, 200.0, 770.0))
    assert found[RATIO] == verdict


@pytest.mark.parametrize("preset", ["two-agent", pytest.param("three-agent", marks=pytest.mark.slow)])
def test_the_quoted_optima_are_envs_optimums(preset: str) -> None:
    assert optimum(make_config(preset, error_rate=0.0), "removed").mean == pytest.approx(
        OPTIMUM_AT_ER_0[preset], abs=0.05
    )


def test_claims_are_judged_side_by_side_per_budget() -> None:
    from vmap_cli.analysis.verdicts import by_budget

    one_m = {"preset": "three-agent", "total_steps": 1_000_000}
    four_m = {"preset": "three-agent", "total_steps": 4_000_000}
    one_m["verdicts"] = judge({**one_m, "cells": [cell("VMA3C", 0.01, 700.0, 770.0), cell("A3C", 0.01, 70.0, 770.0)]})
    four_m["verdicts"] = judge(
        {**four_m, "cells": [cell("VMA3C", 0.01, 680.0, 770.0), cell("A3C", 0.01, 765.0, 770.0)]}
    )
    claims = {c["claim"]: c["budgets"] for c in by_budget([one_m, four_m])}
    ratio = claims["VMA3C ~200 % higher than A3C"]
    assert (ratio["1000000"]["verdict"], ratio["4000000"]["verdict"]) == ("reproduced", "not reproduced")


def test_a_share_just_below_the_bar_never_prints_as_the_bar() -> None:
    from vmap_cli.analysis.verdicts import percent

    assert percent(0.8999) == "89.9 %" and percent(0.9) == "90.0 %"
    (found,) = [v for v in judge({"preset": "three-agent", "cells": [cell("VMA3C", 0.01, 692.9, 770.0)]})]
    assert found["verdict"] == "partly" and "89.9 %" in found["reason"]


def test_a_variant_is_named_better_only_on_enough_seeds() -> None:
    paper, lucky = cell("VMA3C", 0.02, 380.0), cell("VMA3C comm_map=separate", 0.02, 470.0, seeds=1)
    reasons = " ".join(v["reason"] for v in judge({"preset": "two-agent", "cells": [paper, lucky]}))
    assert "comm_map=separate" not in reasons
    steady = cell("VMA3C comm_map=separate", 0.02, 470.0)
    reasons = " ".join(v["reason"] for v in judge({"preset": "two-agent", "cells": [paper, steady]}))
    assert "comm_map=separate" in reasons
