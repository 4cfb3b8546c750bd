"""``vmap export --out DIR`` writes only its own files, removes nothing, and merges exports made at once."""

from __future__ import annotations

import dataclasses
import os
import threading
from pathlib import Path

import pytest
from conftest import run_cli

from vmap_cli.store.results import ExportRefused, read_results, write_results

COMMITTED = Path(__file__).resolve().parents[2] / "results" / "er-curriculum"
"""A committed results folder: real runs to export again, with no training."""


@pytest.fixture(scope="module")
def committed() -> list:
    return read_results(COMMITTED)


def test_a_folder_holding_other_things_is_refused_and_kept(committed: list, tmp_path: Path) -> None:
    out = tmp_path / "results"
    (out / "e1").mkdir(parents=True)
    (out / "e1" / "runs.csv").write_text("another experiment\n")
    (out / "README.md").write_text("notes\n")
    with pytest.raises(ExportRefused, match=r"README.md, e1.*--force"):
        write_results(out, committed[:1])
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "e1"]
    assert (out / "e1" / "runs.csv").read_text() == "another experiment\n"


def test_force_writes_beside_other_things_and_removes_nothing(committed: list, tmp_path: Path) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "README.md").write_text("notes\n")
    assert write_results(out, committed[:2], force=True) == (2, 0)
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "configs", "evaluations.csv", "runs.csv"]
    assert (out / "README.md").read_text() == "notes\n"
    assert sorted(r.id for r in read_results(out)) == sorted(r.id for r in committed[:2])


def test_merging_keeps_configs_it_did_not_write_and_replaces_its_own_rows(committed: list, tmp_path: Path) -> None:
    out = tmp_path / "results"
    assert write_results(out, committed[:2]) == (2, 0)
    assert write_results(out, committed[1:3]) == (1, 1)
    assert sorted(r.id for r in read_results(out)) == sorted(r.id for r in committed[:3])
    assert not [p for p in [*out.iterdir(), *(out / "configs").iterdir()] if p.name.startswith(".")]


def test_the_cli_refuses_in_one_line_and_leaves_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "results"
    (out / "keep").mkdir(parents=True)
    (out / "keep" / "data.txt").write_text("x")
    result = run_cli("export", "nothing", "--out", out, "--runs-dir", COMMITTED.parent / "no-runs-here")
    assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1
    assert (out / "keep" / "data.txt").read_text() == "x"


def test_out_dot_is_the_current_folder(committed: list, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("mine")
    with pytest.raises(ExportRefused, match="mine.txt"):
        write_results(Path("."), committed[:1])
    (tmp_path / "mine.txt").unlink()
    assert write_results(Path("."), committed[:1]) == (1, 0)
    assert [r.id for r in read_results(tmp_path)] == [committed[0].id]


def test_a_file_as_out_is_refused(committed: list, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportRefused, match="is a file"):
        write_results(tmp_path / "file", committed[:1])


def test_a_failed_export_leaves_no_new_folder(committed: list, tmp_path: Path) -> None:
    class FullDisk:
        def to_toml(self) -> str:
            raise OSError(28, "No space left on device")

    out = tmp_path / "new" / "results"
    with pytest.raises(OSError, match="No space left"):
        write_results(out, [dataclasses.replace(committed[0], config=FullDisk())])
    assert not (tmp_path / "new").exists()


def test_leftovers_of_a_killed_export_are_cleared(committed: list, tmp_path: Path) -> None:
    out = tmp_path / "results"
    write_results(out, committed[:1])
    (out / ".runs.csv.abc123.tmp").write_text("half")  # what a SIGKILL between write and rename leaves
    (out / "configs" / ".RUN.toml.def456.tmp").write_text("half")
    write_results(out, committed[1:2])
    assert not [p for p in [*out.iterdir(), *(out / "configs").iterdir()] if p.name.startswith(".")]


def test_exports_into_one_folder_at_once_lose_no_run(committed: list, tmp_path: Path) -> None:
    """Eight exports started together, each of other runs: every run is in the folder afterwards."""
    out = tmp_path / "results"
    batches = [[dataclasses.replace(r, row={**r.row, "id": f"{r.id}-{k}"}) for r in committed[:3]] for k in range(8)]
    start = threading.Barrier(len(batches))
    errors: list[BaseException] = []

    def export(batch: list) -> None:
        start.wait()
        try:
            write_results(out, batch)
        except BaseException as exc:  # reported below, not lost in the thread
            errors.append(exc)

    threads = [threading.Thread(target=export, args=(b,)) for b in batches]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert sorted(r.id for r in read_results(out)) == sorted(r.id for b in batches for r in b)
    assert len(os.listdir(out / "configs")) == 24
