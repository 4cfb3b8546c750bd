"""Committed results: vmap export -> delete runs/ -> vmap report equals the report from the registry,
and an exported config retrains its run to the same evaluations (sync mode, the same machine)."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import shutil
from pathlib import Path

import pytest
from conftest import TINY, run_cli

from vmap_cli.store import provenance
from vmap_cli.store.registry import Registry
from vmap_cli.store.results import EVAL_COLUMNS, RUN_COLUMNS, read_results

pytestmark = pytest.mark.slow  # trains, or starts processes

SWEPT = (*TINY, "--precision", "bf16")
"""The fixture's settings, in bf16 whatever the machine: a report names the settings a method
changes, fp32 among them (auto is bf16 where the CPU has it), so the names below hold everywhere."""


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 x 2 sweep (A3C, VMA3C; seeds 1, 2) on the tiny budget."""
    runs_dir = tmp_path_factory.mktemp("swept") / "runs"
    result = run_cli("sweep", "--name", "fix", "--er", "0.01", "--seeds", "2", *SWEPT, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    return runs_dir


def report_of(*args: object) -> dict:
    result = run_cli("report", *args, "--json")
    assert result.exit_code == 0, result.output + result.stderr
    return json.loads(result.stdout)


def test_the_docs_list_the_exported_columns() -> None:
    """The columns of runs.csv and evaluations.csv as docs/cli.md's `vmap export` paragraph names them, in order."""
    readme = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()
    paragraph = readme.split("**`vmap export", 1)[1].split("\n\n", 1)[0]
    runs_part, rest = paragraph.split("`DIR/runs.csv`", 1)[1].split("`DIR/evaluations.csv`", 1)
    evals_part = rest.split("`DIR/configs/", 1)[0]
    assert tuple(re.findall(r"`([a-z_]+)`", runs_part)) == RUN_COLUMNS
    assert tuple(re.findall(r"`([a-z_]+)`", evals_part)) == EVAL_COLUMNS


def test_export_writes_the_documented_files(swept: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    result = run_cli("export", "fix", "--out", out, "--runs-dir", swept)
    assert result.exit_code == 0 and "4 runs exported" in result.output
    with open(out / "runs.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert tuple(rows[0]) == RUN_COLUMNS and len(rows) == 4
    assert {(r["algo"], r["seed"]) for r in rows} == {("a3c", "1"), ("a3c", "2"), ("vma3c", "1"), ("vma3c", "2")}
    assert {r["threads"] for r in rows} == {"1"} and {r["sweep"] for r in rows} == {"fix"}
    assert {(r["machine"], r["machine_source"]) for r in rows} == {(provenance.machine()["id"], "recorded")}
    with open(out / "evaluations.csv", newline="") as stream:
        evals = list(csv.DictReader(stream))
    assert tuple(evals[0]) == EVAL_COLUMNS and len(evals) == 8  # 2 checkpoints a run
    assert all(len(e["episode_rewards"].split()) == int(e["episodes"]) == 1 for e in evals)
    assert all(len(e["agent_means"].split()) == 2 for e in evals)  # pickup_0, mechanic_0
    assert sorted(p.stem for p in (out / "configs").iterdir()) == sorted(r["id"] for r in rows)
    registry = Registry(swept)
    for r in read_results(out):  # what was read back is what the registry holds
        record = registry.get(r.id)
        assert r.config == record.config
        assert [e["mean"] for e in r.evaluations] == [e["mean"] for e in record.evaluations]


def test_a_report_from_committed_results_alone_equals_the_registrys(swept: Path, tmp_path: Path) -> None:
    runs_copy = tmp_path / "runs"
    shutil.copytree(swept, runs_copy)
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--runs-dir", runs_copy).exit_code == 0
    from_registry = report_of("fix", "--out", tmp_path / "a", "--runs-dir", runs_copy)
    shutil.rmtree(runs_copy)  # the machine is gone; the committed folder is not
    from_results = report_of(out, "--out", tmp_path / "b")
    assert from_results == from_registry
    figures_a = sorted((tmp_path / "a" / "figures").iterdir())
    assert [p.name for p in figures_a] == [p.name for p in sorted((tmp_path / "b" / "figures").iterdir())]
    assert all(p.read_bytes() == (tmp_path / "b" / "figures" / p.name).read_bytes() for p in figures_a)
    (exp,) = from_results["experiments"]
    cells = {c["method"]: c for c in exp["cells"]}
    assert set(cells) == {"A3C num_envs=4", "VMA3C num_envs=4"} and all(c["seeds"] == [1, 2] for c in cells.values())
    for cell in cells.values():  # two seeds: a mean with an interval over them
        final = cell["final"]
        assert final["seeds"] == 2 and final["low"] <= final["mean"] <= final["high"]
        assert cell["ceiling"] > cell["random"] and set(cell["robots"]) == {"pickup_0", "mechanic_0"}
    assert [i["error_rate"] for i in exp["improvement"]] == [0.01]
    report = (tmp_path / "b" / "report.md").read_text()
    assert (
        "| A3C num_envs=4 | 0.01 | 2 |" in report
        and "P(VMA3C num_envs=4 > A3C num_envs=4)" in report
        and "figures/" in report
    )


def test_one_seed_is_reported_as_a_point(swept: Path, tmp_path: Path) -> None:
    run_id = Registry(swept).list(sweep="fix")[0].id
    found = report_of(run_id, "--out", tmp_path / "one", "--runs-dir", swept)
    (cell,) = found["experiments"][0]["cells"]
    assert cell["final"]["low"] is None and "one seed" in cell["final"]["note"]
    assert "(1 seed)" in (tmp_path / "one" / "report.md").read_text()


def test_a_seed_run_twice_counts_once(swept: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--runs-dir", swept).exit_code == 0
    results = read_results(out)
    twin = dataclasses.replace(results[0], row={**results[0].row, "id": "zzz-rerun"})
    from vmap_cli.analysis.report import build_report

    cells = build_report([*results, twin])["experiments"][0]["cells"]
    assert [c["seeds"] for c in cells] == [[1, 2], [1, 2]]
    assert "zzz-rerun" in {run for c in cells for run in c["runs"]}  # the later of the two


def test_export_merges_into_an_existing_folder(swept: Path, tmp_path: Path) -> None:
    ids = [r.id for r in Registry(swept).list(sweep="fix")]
    out = tmp_path / "results"
    assert run_cli("export", ids[0], "--out", out, "--runs-dir", swept).exit_code == 0
    assert run_cli("export", ids[1], "--out", out, "--runs-dir", swept).exit_code == 0  # added to the first
    assert sorted(r.id for r in read_results(out)) == sorted(ids[:2])
    with open(out / "runs.csv", newline="") as stream:  # a row exported before, changed since
        rows = list(csv.DictReader(stream))
    changed = next(r for r in rows if r["id"] == ids[0])
    exported_best, changed["best_mean"] = changed["best_mean"], "-999.0"
    with open(out / "runs.csv", "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=RUN_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    assert run_cli("export", ids[0], "--out", out, "--runs-dir", swept).exit_code == 0  # replaces that row
    merged = {r.id: r.row for r in read_results(out)}
    assert sorted(merged) == sorted(ids[:2]) and str(merged[ids[0]]["best_mean"]) == exported_best
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # nothing half-written left


def test_finished_only_leaves_out_unfinished_runs(swept: Path, tmp_path: Path) -> None:
    runs_copy = tmp_path / "runs"
    shutil.copytree(swept, runs_copy)
    registry = Registry(runs_copy)
    ids = [r.id for r in registry.list(sweep="fix")]
    registry.update(ids[0], status="interrupted")
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--finished-only", "--runs-dir", runs_copy).exit_code == 0
    assert sorted(r.id for r in read_results(out)) == sorted(ids[1:])
    nothing = run_cli("export", ids[0], "--out", tmp_path / "none", "--finished-only", "--runs-dir", runs_copy)
    assert nothing.exit_code == 2 and "no finished run" in nothing.stderr and not (tmp_path / "none").exists()


def test_an_exported_config_retrains_its_run_exactly(swept: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--runs-dir", swept).exit_code == 0
    original = sorted(read_results(out), key=lambda r: r.id)[0]
    again_dir = tmp_path / "again"
    result = run_cli("train", "--config", out / "configs" / f"{original.id}.toml", "--runs-dir", again_dir, "--quiet")
    assert result.exit_code == 0, result.output
    (retrained,) = Registry(again_dir).list()
    record = Registry(again_dir).get(retrained.id)
    assert record.config == original.config
    assert [(e["step"], e["episode_rewards"]) for e in record.evaluations] == [
        (e["step"], e["episode_rewards"]) for e in original.evaluations
    ]


@pytest.mark.parametrize("damage", ["no-config", "bad-number", "columns"])
def test_a_damaged_results_folder_is_reported_not_trusted(swept: Path, tmp_path: Path, damage: str) -> None:
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--runs-dir", swept).exit_code == 0
    if damage == "no-config":
        next((out / "configs").iterdir()).unlink()
    elif damage == "bad-number":
        text = (out / "evaluations.csv").read_text().splitlines()
        fields = text[1].split(",")
        fields[2] = "four hundred"
        (out / "evaluations.csv").write_text("\n".join([text[0], ",".join(fields), *text[2:]]) + "\n")
    else:
        (out / "runs.csv").write_text("id,preset\nx,two-agent\n")
    result = run_cli("report", out, "--out", tmp_path / "rep")
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.stderr.count("\n") == 1 and str(out) in result.stderr


def test_report_of_nothing_is_an_error(tmp_path: Path) -> None:
    result = run_cli("report", tmp_path / "nowhere", "--out", tmp_path / "rep", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2 and result.stderr.startswith("Error:")


def test_a_sweep_on_a_new_machine_runs_only_what_is_not_exported(swept: Path, tmp_path: Path) -> None:
    """runs/ gone, results/ committed: the same grid with a third seed runs the third seed only."""
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--runs-dir", swept).exit_code == 0
    fresh = tmp_path / "new-machine"
    grid = ["sweep", "--name", "fix", "--er", "0.01", "--seeds", "3", *SWEPT]
    listed = run_cli(*grid, "--exported", out, "--runs-dir", fresh, "--list", "--json")
    assert listed.exit_code == 0, listed.output
    states = {(c["algo"], c["seed"]): c["state"] for c in json.loads(listed.stdout)}
    assert states == {(a, s): "exported" if s < 3 else "missing" for a in ("a3c", "vma3c") for s in (1, 2, 3)}
    ran = run_cli(*grid, "--exported", out, "--runs-dir", fresh)
    assert ran.exit_code == 0, ran.output
    assert sorted(r.seed for r in Registry(fresh).list(sweep="fix")) == [3, 3]
    status = run_cli("sweep", "--name", "fix", "--runs-dir", fresh, "--status", "--json")  # the folder remembered
    assert sorted(c["state"] for c in json.loads(status.stdout)) == ["exported"] * 4 + ["finished"] * 2
    assert Registry(fresh).get_sweep("fix")["exported"] == [str(out.absolute())]
    other = run_cli(*grid, "--lr", "0.0005", "--exported", out, "--runs-dir", tmp_path / "other", "--list", "--json")
    assert {c["state"] for c in json.loads(other.stdout)} == {"missing"}  # other settings: not this grid's results


def test_a_remembered_exported_folder_that_is_gone_is_said_and_its_cells_are_missing(
    swept: Path, tmp_path: Path
) -> None:
    """The sweep counted a folder once; moved away, its cells are missing again, and stderr says why."""
    out = tmp_path / "results"
    assert run_cli("export", "fix", "--out", out, "--runs-dir", swept).exit_code == 0
    fresh = tmp_path / "new-machine"
    grid = ["sweep", "--name", "fix", "--er", "0.01", *SWEPT]
    assert run_cli(*grid, "--exported", out, "--runs-dir", fresh, "--list").exit_code == 0
    out.rename(tmp_path / "moved")
    status = run_cli("sweep", "--name", "fix", "--runs-dir", fresh, "--status", "--json")
    assert status.exit_code == 0, status.output
    assert {c["state"] for c in json.loads(status.stdout)} == {"missing"}
    assert f"runs exported to {out.absolute()}, which is not there" in status.stderr
    assert status.stderr.count("\n") == 1


def test_a_damaged_exported_folder_is_one_line_and_makes_nothing(tmp_path: Path) -> None:
    (tmp_path / "broken").mkdir()
    runs = tmp_path / "runs"
    result = run_cli(
        "sweep", "--name", "x", "--er", "0.01", *TINY, "--exported", tmp_path / "broken", "--runs-dir", runs
    )
    assert result.exit_code == 2 and "not a results folder" in result.stderr and "Traceback" not in result.output
    assert not runs.exists()
