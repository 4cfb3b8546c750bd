"""The beyond-the-paper questions: each a contrast of two methods at one ER, precision and experiment."""

from __future__ import annotations

from helpers import grid_result

from vmap_cli.analysis.questions import (
    ANY_SCHEDULE,
    QUESTIONS,
    figure_stem,
    parse_method,
    question_rows,
    questions_markdown,
    reach_of,
    reach_text,
    stuck_text,
)
from vmap_cli.analysis.stats import seed_interval


def cell(method: str, er: float, finals: list[float], machine: str = "amd-epyc-avx2") -> dict:
    return {
        "method": method,
        "error_rate": er,
        "finals": finals,
        "final": seed_interval(finals).to_json(),
        "machines": {machine: len(finals)},
    }


def experiment(*cells: dict, preset: str = "two-agent", steps: int = 1_000_000) -> dict:
    return {"preset": preset, "total_steps": steps, "cells": list(cells)}


def test_a_method_is_its_algorithm_and_the_settings_it_changes() -> None:
    assert parse_method("VMAPPO precision=fp32 comm_map=vector") == ("VMAPPO", {"precision=fp32", "comm_map=vector"})
    assert parse_method("A3C") == ("A3C", frozenset())


def test_a_question_is_answered_where_both_methods_have_seeds_at_one_er_with_the_same_other_settings() -> None:
    exp = experiment(
        cell("VMAPPO precision=fp32", 0.01, [450.0, 460.0, 455.0]),
        cell("PPO precision=fp32", 0.01, [100.0, 120.0, 110.0]),
        cell("VMAPPO precision=fp32", 0.05, [300.0, 100.0]),
        cell("PPO precision=fp32", 0.05, [200.0, 210.0]),
        cell("PPO", 0.05, [200.0, 210.0]),  # another precision: no twin of the fp32 VMAPPO
        cell("VMAPPO precision=fp32 memory=lstm", 0.05, [400.0, 420.0]),
        cell("PPO precision=fp32 memory=lstm", 0.05, [100.0, 110.0]),
        cell("A3C memory=lstm precision=fp32", 0.01, [90.0]),
        cell("A3C precision=fp32", 0.01, [95.0, 99.0]),
    )
    rows = question_rows([exp])
    found = {(r["question"], r["error_rate"], r["settings"]): r for r in rows}
    assert set(found) == {
        ("Does the map help PPO?", 0.01, "precision=fp32"),
        ("Does the map help PPO?", 0.05, "precision=fp32"),
        ("Does the map help PPO?", 0.05, "memory=lstm precision=fp32"),
        ("PPO against A3C, without the map", 0.01, "precision=fp32"),
        ("Memory against nothing", 0.01, "precision=fp32"),
        ("Under PPO, memory against the map", 0.05, "precision=fp32"),
        ("Under PPO, memory against nothing", 0.05, "precision=fp32"),
        ("Under PPO, memory on top of the map", 0.05, "precision=fp32"),
    }
    helps = found[("Does the map help PPO?", 0.01, "precision=fp32")]
    assert helps["difference"]["mean"] == 345.0 and (helps["difference"]["low"], helps["difference"]["high"]) == (
        330.0,
        360.0,
    )  # the seed pairings' range below 5 seeds
    assert helps["says"] == "a higher" and helps["seeds"] == {"a": 3, "b": 3}
    assert found[("Does the map help PPO?", 0.05, "precision=fp32")]["says"] == "no difference shown"  # [-110, +100]
    assert found[("PPO against A3C, without the map", 0.01, "precision=fp32")]["says"] == "a higher"
    assert found[("Memory against nothing", 0.01, "precision=fp32")]["says"] == "too few seeds to say"


def test_the_markdown_has_a_table_a_question_and_its_figure() -> None:
    exp = experiment(cell("VMA3C comm_map=vector", 0.05, [400.0, 410.0]), cell("VMA3C", 0.05, [100.0, 103.0]))
    rows = question_rows([exp])
    assert [r["question"] for r in rows] == ["The statuses as numbers against the picture"]
    stem = figure_stem(rows[0]["question"])
    text = "\n".join(questions_markdown(rows, [f"figures/{stem}.png", f"figures/{stem}.svg"]))
    assert "### The statuses as numbers against the picture: VMA3C comm_map=vector (a) against VMA3C (b)" in text
    assert "| two-agent | 1 M | 0.05 | defaults (bf16 where native) |" in text and "+303.5 [+297.0, +310.0]" in text
    asked = question_rows([experiment(cell("VMAPPO", 0.05, [400.0]), cell("PPO", 0.05, [100.0]))])
    assert "### Does the map help PPO? VMAPPO (a) against PPO (b)" in questions_markdown(asked, [])
    assert f"![{stem}](figures/{stem}.png)" in text and ".svg" not in text
    assert questions_markdown([], []) == []


def test_one_seed_a_side_is_a_point_in_the_table_and_the_figure(tmp_path) -> None:
    from vmap_cli.analysis.report_figures import draw_questions

    exp = experiment(cell("A3C memory=lstm", 0.01, [90.0]), cell("A3C", 0.01, [95.0]))
    (row,) = question_rows([exp])
    assert row["difference"]["low"] is None and row["says"] == "too few seeds to say"
    text = "\n".join(questions_markdown([row], []))
    assert "| 90.0 (1 seed) | 95.0 (1 seed) | -5.0 | 1 / 1 |" in text
    stem = figure_stem(row["question"])
    assert sorted(p.name for p in draw_questions([row], tmp_path)) == [f"{stem}.png", f"{stem}.svg"]


def test_every_question_names_two_different_methods_and_has_its_own_figure() -> None:
    assert all(q.a != q.b for q in QUESTIONS)
    assert len({figure_stem(q.text) for q in QUESTIONS}) == len(QUESTIONS)


def test_every_question_compares_methods_that_can_be_trained_and_are_named_as_the_report_names_them() -> None:
    """A question whose method no config can have (e.g. a blank band under VMA3C) never gets a row."""
    import dataclasses

    from agents.curriculum import close_schedule, parse_schedule
    from vmap_cli.analysis.report import method_of
    from vmap_cli.store.config import SECTIONS, resolve
    from vmap_cli.store.results import RunResult

    sections = {name: {f.name for f in dataclasses.fields(SECTIONS[name])} for name in ("game", "learner")}
    for method in {m for q in QUESTIONS for m in (q.a, q.b)}:
        concrete = method.replace(ANY_SCHEDULE, "er_schedule=0:0.01,400000:0.01,600000")  # any schedule: one
        algo, settings = parse_method(concrete)
        values: dict = {"run": {"preset": "two-agent", "algo": algo.lower()}, "game": {}, "learner": {}}
        for setting in settings:
            key, text = setting.split("=")
            section = next(name for name, keys in sections.items() if key in keys)
            value = {"True": True, "False": False}.get(text, int(text) if text.isdigit() else text)
            values[section][key] = close_schedule(parse_schedule(text), 0.01) if key == "er_schedule" else value
        config = resolve(cli_values=values)
        assert method_of(RunResult(row={"id": "x", "error_rate": "0.01"}, config=config)) == concrete


def test_a_side_reaches_95_percent_at_the_median_seed_in_steps_and_hours() -> None:
    """The median over all seeds, a seed that never reached counting as never; hours pro rata of each run's wall."""
    cell_a = {"steps_to": {"0.95": {1: 100_000, 2: 300_000, 3: None}}}
    cell_a["seconds_per_step"] = {1: 0.0036, 2: 0.0036, 3: 0.0072}
    assert reach_of(cell_a) == {"firsts": [100_000, 300_000, None], "median_steps": 300_000, "median_hours": 0.3}
    assert reach_text(reach_of(cell_a)) == "2/3, median 0.30 M, 0.30 h"
    lucky = {"steps_to": {"0.95": {1: 100_000, 2: None, 3: None}}, "seconds_per_step": {1: 0.1, 2: 0.1, 3: 0.1}}
    assert reach_text(reach_of(lucky)) == "1/3, median not reached"
    untimed_never = {
        "steps_to": {"0.95": {1: 100_000, 2: 200_000, 3: None}},
        "seconds_per_step": {1: 0.0036, 2: 0.0036},
    }
    assert (
        reach_text(reach_of(untimed_never)) == "2/3, median 0.20 M, 0.20 h"
    )  # a seed that never reached needs no clock
    assert reach_text(reach_of({"steps_to": {"0.95": {1: 100_000}}})) == "1/1, median 0.10 M"  # no clock: no hours
    assert reach_text(reach_of({})) == "-" and stuck_text({"seeds": 2, "of": 3}) == "2/3" and stuck_text(None) == "-"


def test_the_grid_question_takes_pairs_on_the_grid_alone_and_its_rows_say_reach_and_stuck() -> None:
    from vmap_cli.analysis.report import build_report
    from vmap_cli.store.config import resolve
    from vmap_cli.store.results import RunResult

    grid = []
    for seed in (1, 2):
        grid.append(grid_result("four-agent", "vma3c", seed, 0.97, 300_000))  # 1 h a run: 0.3 h to 300,000 steps
        grid.append(grid_result("four-agent", "a3c", seed, 0.2, None, stuck=True))
    pixels = []
    for r in grid:
        values = {"run": {"preset": "four-agent", "algo": r.row["algo"]}, "game": {"error_rate": 0.05}}
        config = resolve(cli_values={**values, "learner": {"precision": "fp32"}})
        pixels.append(RunResult({**r.row, "id": r.id + "-pixels"}, config, r.evaluations))
    rows = [r for r in build_report(grid + pixels)["questions"] if r["topic"] == "bigger factories, narrower views"]
    (row,) = rows  # the pixel pair is no row of the grid question
    assert row["settings"] == "observation=grid precision=fp32" and row["says"] == "a higher"
    text = "\n".join(questions_markdown(rows, []))
    assert "| 2 / 2 | 2/2, median 0.30 M, 0.30 h; 0/2 | 0/2; 2/2 |" in text


def test_two_sides_on_one_machine_name_it_once_whatever_their_seed_counts() -> None:
    from vmap_cli.analysis.markdown import sides_machines

    one = sides_machines({"amd-epyc-avx2": 3}, {"amd-epyc-avx2": 2}, "a", "b")
    assert one == "amd-epyc-avx2"
    two = sides_machines({"amd-epyc-avx2": 3}, {"intel-xeon-amx": 3}, "a", "b")
    assert two == "a amd-epyc-avx2; b intel-xeon-amx"
    mixed = sides_machines({"amd-epyc-avx2": 2, "intel-xeon-amx": 1}, {"amd-epyc-avx2": 3}, "a", "b")
    assert mixed == "a mixed: amd-epyc-avx2 x2, intel-xeon-amx x1; b amd-epyc-avx2"


def test_the_curriculum_question_pairs_only_methods_on_the_same_schedule() -> None:
    ramp, other = "er_schedule=0:0.01,400000:0.01,600000", "er_schedule=0:0.01,800000:0.01,1500000"
    exp = experiment(
        cell(f"VMA3C {ramp} precision=fp32", 0.05, [497.9, 508.2, 501.1]),
        cell(f"A3C {ramp} precision=fp32", 0.05, [99.6, 99.0, 99.4]),
        cell(f"A3C {other} precision=fp32", 0.05, [424.2, 418.5, 638.4]),
        cell("VMA3C precision=fp32", 0.05, [90.0, 95.0, 99.0]),
        cell("A3C precision=fp32", 0.05, [99.0, 98.0, 97.0]),
    )
    rows = [r for r in question_rows([exp]) if r["question"] == "Is the map needed under the same ER schedule?"]
    assert [r["settings"] for r in rows] == [f"{ramp} precision=fp32"]
    assert rows[0]["says"] == "a higher" and rows[0]["difference"]["low"] == 497.9 - 99.6


def test_the_curriculum_against_none_pairs_every_schedule_with_the_same_learner_trained_at_its_final_er() -> None:
    """``er_schedule=*`` meets any schedule, and the row names the one it met as the first side's alone."""
    ramp, other = "er_schedule=0:0.01,400000:0.01,600000", "er_schedule=0:0.01,800000:0.01,1500000"
    exp = experiment(
        cell(f"VMAPPO {ramp} precision=fp32", 0.05, [503.8, 505.0, 500.2]),
        cell(f"VMAPPO {other} precision=fp32", 0.05, [480.0]),
        cell("VMAPPO precision=fp32", 0.05, [105.3, 104.0, 106.0]),
        cell(f"PPO {ramp} precision=fp32", 0.05, [99.4, 99.0, 98.0]),
        cell("PPO", 0.05, [104.8, 103.8, 106.2]),  # another precision: no twin of the fp32 PPO
        cell(f"A3C {ramp}", 0.05, [99.0]),
    )
    rows = [r for r in question_rows([exp]) if "curriculum against none" in r["question"]]
    assert [(r["question"], r["settings"]) for r in rows] == [
        ("Under PPO, the ER curriculum against none, with the map", f"precision=fp32; a: {ramp}"),
        ("Under PPO, the ER curriculum against none, with the map", f"precision=fp32; a: {other}"),
    ]
    assert rows[0]["says"] == "a higher" and rows[0]["difference"]["low"] == 500.2 - 106.0
    assert rows[1]["says"] == "too few seeds to say"
    text = "\n".join(questions_markdown(rows, []))
    assert f"| two-agent | 1 M | 0.05 | precision=fp32; a: {ramp} |" in text


def test_the_side_that_wins_is_named_by_its_letter_when_one_method_is_the_other_with_a_setting_more() -> None:
    exp = experiment(
        cell("VMA3C map_all=True precision=fp32", 0.01, [300.0, 310.0, 305.0]),
        cell("VMA3C precision=fp32", 0.01, [400.0, 410.0, 405.0]),
    )
    (row,) = [r for r in question_rows([exp]) if r["question"] == "Every robot mapped against the condensed rule"]
    assert row["says"] == "b higher" and row["difference"]["high"] == 310.0 - 400.0


def test_the_window_questions_set_the_per_robot_policy_apart_from_the_narrower_view() -> None:
    whole = "observation=grid"
    r1, r2, r4 = (f"{whole} observation_radius={r}" for r in (1, 2, 4))
    exp = experiment(
        cell(f"VMA3C {whole} precision=fp32", 0.01, [300.0, 310.0, 305.0]),
        cell(f"VMA3C {r4} precision=fp32", 0.01, [420.0, 430.0, 425.0]),
        cell(f"VMA3C {r1} precision=fp32", 0.01, [440.0, 450.0, 445.0]),
        cell(f"VMA3C {r2} precision=fp32", 0.01, [200.0, 210.0, 205.0]),
    )
    rows = {r["question"]: r for r in question_rows([exp]) if r["topic"] == "bigger factories, narrower views"}
    own = rows["Each robot's own 9 x 9 window against one picture, with the map"]
    assert own["settings"] == "precision=fp32" and own["difference"]["low"] == 420.0 - 310.0
    narrower = rows["A 3 x 3 window against a 9 x 9 one, with the map"]
    assert narrower["difference"]["high"] == 450.0 - 420.0 and narrower["says"] == "a higher"
    wider = rows["A 5 x 5 window against a 9 x 9 one, with the map"]
    assert wider["difference"]["high"] == 210.0 - 420.0 and wider["says"] == "b higher"
    assert "Each robot's own 9 x 9 window against one picture, without it" not in rows  # no A3C cells
