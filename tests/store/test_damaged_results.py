"""A damaged evaluations.csv is refused in one line naming the file, the line and the fault; never read silently."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from conftest import run_cli

from vmap_cli.store.results import RUN_LAYOUTS, ResultsError, read_results

COMMITTED = Path(__file__).resolve().parents[2] / "results" / "er-curriculum-3"
"""One committed run (three-agent VMA3C with the ER curriculum): a small real folder to damage."""


def damaged(tmp_path: Path, change) -> Path:
    folder = tmp_path / "results"
    shutil.copytree(COMMITTED, folder)
    path = folder / "evaluations.csv"
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    rows = change(rows)
    with open(path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return folder


def set_field(name: str, value: str, row: int = -1):
    def change(rows: list[dict]) -> list[dict]:
        rows[row][name] = value
        return rows

    return change


CASES = {
    "a duplicate row": (lambda rows: [*rows, rows[-1]], "appears twice"),
    "a conflicting duplicate step": (
        lambda rows: [*rows, {**rows[-1], "mean": "500.0", "episode_rewards": "500.0", "episodes": "1"}],
        "appears twice",
    ),
    "a step past the run": (set_field("step", "99999999"), "outside the run"),
    "a negative step": (set_field("step", "-40", row=0), "outside the run"),
    "an infinite mean": (set_field("mean", "inf"), "not finite"),
    "episodes against the totals": (set_field("episodes", "7"), "episodes 7"),
    "no episode count beside the totals": (set_field("episodes", ""), "no episode count beside"),
    "a mean against the totals": (set_field("mean", "123.25"), "not the mean of its episode totals"),
    "a run not in runs.csv": (set_field("run_id", "somebody-else"), "not in runs.csv"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_damaged_evaluations_csv_is_refused_naming_the_line(tmp_path: Path, case: str) -> None:
    change, words = CASES[case]
    folder = damaged(tmp_path, change)
    with pytest.raises(ResultsError, match=words) as caught:
        read_results(folder)
    assert "evaluations.csv, line " in str(caught.value)
    result = run_cli("report", folder, "--out", tmp_path / "report")
    assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "report").exists()


def test_the_committed_folder_itself_reads(tmp_path: Path) -> None:
    assert len(read_results(COMMITTED)) == 1


def without_episodes(rows: list[dict]) -> list[dict]:
    return [{**row, "episodes": "", "agent_means": "", "episode_rewards": ""} for row in rows]


def test_evaluations_of_a_mean_and_stderr_alone_read_with_no_episodes(tmp_path: Path) -> None:
    """A replay made before the episodes were kept: its numbers read as they are, nothing made up for the rest."""
    (before,) = read_results(COMMITTED)
    (run,) = read_results(damaged(tmp_path, without_episodes))
    assert [(e["step"], e["mean"], e["stderr"]) for e in run.evaluations] == [
        (e["step"], e["mean"], e["stderr"]) for e in before.evaluations
    ]
    assert all(e["episodes"] is None and e["agent_means"] == e["episode_rewards"] == [] for e in run.evaluations)


def test_a_runs_csv_of_every_earlier_layout_reads(tmp_path: Path) -> None:
    """Columns were added at the end (the machine's, then replay_of); a folder exported before reads them empty."""
    (current,) = read_results(COMMITTED)
    for layout in RUN_LAYOUTS:
        folder = tmp_path / str(len(layout))
        shutil.copytree(COMMITTED, folder)
        with open(folder / "runs.csv", newline="") as stream:
            rows = list(csv.DictReader(stream))
        with open(folder / "runs.csv", "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=layout, extrasaction="ignore", lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        (run,) = read_results(folder)
        assert run.row == {k: v if k in layout else None for k, v in current.row.items()}


@pytest.mark.slow  # a whole report with figures
def test_two_runs_of_one_seed_are_reported_as_such(tmp_path: Path) -> None:
    """The report uses one run a seed and says which it left out, in report.md, its JSON and a note."""
    folder = tmp_path / "results"
    shutil.copytree(COMMITTED, folder)
    (run,) = read_results(folder)
    twin_id = run.id[:-2] + "s1-beef"
    for name in ("runs.csv", "evaluations.csv"):
        text = (folder / name).read_text()
        lines = text.splitlines()
        (folder / name).write_text("\n".join([*lines, *(line.replace(run.id, twin_id) for line in lines[1:])]) + "\n")
    shutil.copy(folder / "configs" / f"{run.id}.toml", folder / "configs" / f"{twin_id}.toml")
    result = run_cli("report", folder, "--out", tmp_path / "report", "--json")
    assert result.exit_code == 0, result.stderr
    assert "1 seed(s) claimed by more than one run" in result.stderr
    (twice,) = json.loads(result.stdout)["seeds_run_twice"]
    assert twice["seed"] == 1 and {twice["used"], *twice["not_used"]} == {run.id, twin_id}
    assert "## Seeds run more than once" in (tmp_path / "report" / "report.md").read_text()


@pytest.mark.slow  # a whole report with figures
def test_a_run_without_evaluations_gives_strict_json(tmp_path: Path) -> None:
    folder = damaged(tmp_path, lambda rows: rows)
    (folder / "evaluations.csv").write_text((folder / "evaluations.csv").read_text().splitlines()[0] + "\n")
    result = run_cli("report", folder, "--out", tmp_path / "report", "--json")
    assert result.exit_code == 0, result.stderr
    json.loads(result.stdout, parse_constant=lambda name: pytest.fail(f"bare {name} in the JSON"))
    json.loads((tmp_path / "report" / "report.json").read_text(), parse_constant=lambda n: pytest.fail(n))
    assert "RuntimeWarning" not in result.stderr
