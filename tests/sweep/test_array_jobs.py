"""Array jobs (sbatch --array): `vmap sweep --name N --list` and `--index I` round trip, and a
compute node writes run folders only, never the SQLite index."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
from conftest import TINY, run_cli, run_dirs

pytestmark = pytest.mark.slow  # trains, or starts processes

GRID = ("--name", "arr", "--er", "0.01,0.02", "--algo", "vma3c", *TINY)


def listed(runs_dir: Path) -> list[dict]:
    result = run_cli("sweep", *GRID, "--list", "--json", "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_list_then_index_runs_each_cell_once_without_the_index(tmp_path: Path) -> None:
    runs_dir = tmp_path / "shared"
    for i in (1, 0):  # tasks in any order, the sweep made by the first
        result = run_cli("sweep", *GRID, "--index", str(i), "--runs-dir", runs_dir)
        assert result.exit_code == 0, result.output
    assert not (runs_dir / "index.sqlite").exists()  # the compute nodes wrote run folders alone
    assert len(run_dirs(runs_dir)) == 2
    again = run_cli("sweep", *GRID, "--index", "0", "--runs-dir", runs_dir)  # a resubmitted task
    assert again.exit_code == 0 and "finished" in again.output and len(run_dirs(runs_dir)) == 2
    # the login node: its next command indexes what the tasks made
    rows = json.loads(run_cli("runs", "list", "--sweep", "arr", "--json", "--runs-dir", runs_dir).stdout)
    assert sorted(r["error_rate"] for r in rows) == [0.01, 0.02] and {r["status"] for r in rows} == {"finished"}
    cells = listed(runs_dir)
    assert [(c["index"], c["error_rate"], c["state"]) for c in cells] == [(0, 0.01, "finished"), (1, 0.02, "finished")]


def test_the_listed_command_is_the_cell(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    cells = listed(runs_dir)
    assert [c["state"] for c in cells] == ["missing", "missing"]
    argv = shlex.split(cells[1]["command"])
    assert argv[:2] == ["vmap", "train"] and "--sweep" in argv and argv[argv.index("--error-rate") + 1] == "0.02"
    result = run_cli(*argv[1:], "--quiet")
    assert result.exit_code == 0, result.output
    assert [c["state"] for c in listed(runs_dir)] == ["missing", "finished"]
    text = run_cli("sweep", *GRID, "--list", "--runs-dir", runs_dir).stdout.splitlines()
    assert text[0].startswith("0\tmissing\tvmap train ") and text[1].startswith("1\tfinished\t")


def test_array_jobs_need_a_name_and_a_cell_of_the_grid(tmp_path: Path) -> None:
    unnamed = run_cli("sweep", "--er", "0.01", "--index", "0", "--runs-dir", tmp_path / "runs")
    assert unnamed.exit_code == 2 and "--name" in unnamed.stderr
    outside = run_cli("sweep", *GRID, "--index", "2", "--runs-dir", tmp_path / "runs")
    assert outside.exit_code == 2 and "0..1" in outside.stderr
    assert not (tmp_path / "runs").exists()  # refused before anything was made


def test_the_live_table_shows_each_cell_from_the_run_folders(tmp_path: Path) -> None:
    from rich.console import Console

    from vmap_cli.sweep.progress import SweepProgress

    runs_dir = tmp_path / "shared"
    assert run_cli("sweep", *GRID, "--index", "0", "--runs-dir", runs_dir).exit_code == 0
    cells = listed(runs_dir)
    from vmap_cli.sweep.grid import Job

    jobs = [Job(c["preset"], c["algo"], c["error_rate"], c["seed"], ()) for c in cells]
    progress = SweepProgress(str(runs_dir), "arr", jobs, 800, enabled=False)
    rows = progress.rows()
    assert [(r["state"], r["steps"]) for r in rows] == [("finished", 800), ("missing", 0)]
    assert rows[0]["node"] and rows[0]["latest"] is not None
    console = Console(record=True, width=200)
    console.print(progress.table())
    text = console.export_text()
    assert "1/2 finished" in text and "800 / 800" in text and "0 / 800" in text
    # a cell whose run was exported (vmap sweep --exported) and whose folder is gone is done, not missing
    exported = SweepProgress(str(runs_dir), "arr", jobs, 800, enabled=False, exported={jobs[1].key: "gone-run"})
    assert [(r["state"], r["steps"]) for r in exported.rows()] == [("finished", 800), ("exported", 800)]
    console.print(exported.table())
    assert "2/2 finished" in console.export_text()


def test_a_grid_grown_by_list_is_the_grid_that_later_array_tasks_see(tmp_path):
    base = ["sweep", "--name", "grow", "--runs-dir", str(tmp_path / "runs"), "--list"]
    settings = ["--algo", "vma3c", "--steps", "800", "--checkpoints", "1"]  # growing by --er keeps the algo
    assert run_cli(*base, "--er", "0.02", *settings).exit_code == 0
    grown = run_cli(*base, "--er", "0.02,0.04")
    later = run_cli(*base)  # an array task's view: the name alone
    assert grown.exit_code == later.exit_code == 0
    assert len(later.output.strip().splitlines()) == 2 and later.output == grown.output


def test_the_command_that_makes_a_sweep_numbers_its_cells_as_every_later_one(tmp_path):
    base = ["sweep", "--name", "order", "--runs-dir", str(tmp_path / "runs"), "--list"]
    first = run_cli(*base, "--er", "0.05,0.01,0.05", "--algo", "vma3c,a3c,vma3c", *TINY)  # the first array task
    later = run_cli(*base)  # every other task
    assert first.exit_code == later.exit_code == 0
    assert first.output == later.output and len(first.output.strip().splitlines()) == 4  # 2 ERs x 2 algos
    assert "--algo vma3c --error-rate 0.01 " in first.output.splitlines()[0]


def test_a_narrower_grid_on_a_named_sweep_says_which_cells_it_keeps(tmp_path):
    base = ["sweep", "--name", "keep", "--runs-dir", str(tmp_path / "runs"), "--list"]
    settings = ["--algo", "vma3c", "--steps", "800", "--checkpoints", "1"]
    made = run_cli(*base, "--er", "0.01,0.02", "--seeds", "3", *settings)
    narrower = run_cli(*base, "--er", "0.02", "--seeds", "2")
    assert made.exit_code == narrower.exit_code == 0
    assert narrower.stdout == made.stdout  # still the whole recorded grid: 2 ERs x 3 seeds
    assert "sweep keep keeps ER 0.01; seed 3, which this command leaves out" in narrower.stderr
    assert "keeps" not in made.stderr + run_cli(*base).stderr + run_cli(*base, "--seeds", "3").stderr


def test_continuing_a_sweep_where_no_registry_is_makes_nothing(tmp_path):
    runs_dir = tmp_path / "runs"
    for extra in ((), ("--list",), ("--status",)):
        result = run_cli("sweep", "--name", "e3", *extra, "--runs-dir", runs_dir)
        assert result.exit_code == 2 and "no sweep of that name" in result.stderr, result.output
    assert not runs_dir.exists()


def test_a_sweep_from_a_first_seed_runs_those_seeds_and_keeps_its_start_when_continued(tmp_path):
    base = ["sweep", "--name", "tune", "--runs-dir", str(tmp_path / "runs"), "--list", "--json"]
    settings = ["--er", "0.05", "--algo", "vma3c", "--steps", "800", "--checkpoints", "1"]
    made = run_cli(*base, *settings, "--seeds", "2", "--first-seed", "101")
    assert made.exit_code == 0, made.output
    assert [c["seed"] for c in json.loads(made.stdout)] == [101, 102]
    grown = run_cli(*base, "--seeds", "3")  # more seeds continue from the recorded first one
    assert [c["seed"] for c in json.loads(grown.stdout)] == [101, 102, 103]
    narrower = run_cli(*base, "--seeds", "1")
    assert "keeps seeds 102..103, which this command leaves out" in narrower.stderr
    moved = run_cli(*base, "--first-seed", "5")
    assert moved.exit_code == 2 and "invalid --first-seed 5: sweep tune starts at seed 101" in moved.stderr
    typed = run_cli(*base, "--first-seed", "1")  # typed, the default's value is refused as well
    assert typed.exit_code == 2 and "invalid --first-seed 1: sweep tune starts at seed 101" in typed.stderr
    beyond = run_cli("sweep", "--er", "0.01", "--seeds", "2", "--first-seed", str(2**32 - 1), "--list")
    assert beyond.exit_code == 2 and "must be in 0..4294967294" in beyond.stderr
