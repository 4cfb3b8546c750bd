"""The report's two tables (vmap_cli/report.py): the paper's methods, in any precision, then the variants."""

from __future__ import annotations

from vmap_cli.report import experiment_markdown


def summary(method: str, mean: float) -> dict:
    interval = {"mean": mean, "low": mean - 5, "high": mean + 5, "iqm": None}
    return {
        "method": method,
        "algo": method.split()[0].lower(),
        "error_rate": 0.01,
        "seeds": [1, 2, 3],
        "final": interval,
        "last": interval,
        "robots": {"pickup_0": 300.0, "mechanic_0": 20.0},
        "ceiling": 500.0,
        "random": 25.0,
        "fraction_of_ceiling": mean / 500.0,
        "steps_to": {"0.9": {1: None, 2: None, 3: None}},
        "paper": "-",
    }


def test_the_papers_methods_in_fp32_sit_in_the_first_table_and_variants_in_the_second() -> None:
    methods = ["VMA3C", "VMA3C precision=fp32", "A3C precision=fp32", "VMA3C comm_map=separate precision=fp32"]
    exp = {
        "preset": "two-agent",
        "total_steps": 1_000_000,
        "checkpoints": 40,
        "eval_steps": 10_000,
        "cells": [summary(m, 400.0 + i) for i, m in enumerate(methods)],
        "improvement": [],
        "verdicts": [],
    }
    text = "\n".join(experiment_markdown(exp))
    paper, variants = text.split("Variants and ablations")
    for method in methods[:3]:
        assert f"| {method} | 0.01 |" in paper
    assert "comm_map=separate" not in paper
    assert f"| {methods[3]} | 0.01 |" in variants and "| VMA3C | 0.01 |" not in variants
