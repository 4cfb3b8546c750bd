"""A full disk is the machine's error, one line and exit 1: never taken for a damaged file, never a traceback."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
import torch
from conftest import assert_user_error, run_cli

from agents import checkpoint
from vmap_cli.store import index as index_module
from vmap_cli.store.index import RunIndex


def full(*args, **kwargs):
    exc = sqlite3.OperationalError("database or disk is full")
    exc.sqlite_errorcode = 13  # SQLITE_FULL
    raise exc


def test_a_full_disk_is_not_taken_for_a_corrupt_index(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "index.sqlite"
    RunIndex(path)  # a healthy index
    monkeypatch.setattr(index_module.RunIndex, "_open", full)
    with pytest.raises(sqlite3.OperationalError, match="full"):
        RunIndex(path)
    assert sorted(p.name for p in tmp_path.iterdir() if "corrupt" in p.name) == []
    assert path.stat().st_size > 0


def test_a_damaged_index_is_still_moved_aside_and_rebuilt(tmp_path: Path) -> None:
    path = tmp_path / "index.sqlite"
    path.write_bytes(b"not a database, " * 100)
    found = RunIndex(path)
    assert found.needs_rebuild and "unreadable" in found.needs_rebuild
    assert [p.name for p in tmp_path.iterdir() if ".corrupt-" in p.name]


def test_an_index_with_one_damaged_page_is_not_trusted(tmp_path: Path) -> None:
    """SQLite opens such a file and answers queries until one reads the page: opening must check it."""
    path = tmp_path / "index.sqlite"
    healthy = RunIndex(path)
    with healthy.write() as conn:
        for i in range(3000):
            row = {column: 0 for column in index_module.COLUMNS}
            row.update(id=f"run-{i:05d}-{'x' * 100}", created="2026", preset="p", algo="a", status="finished")
            healthy.upsert(conn, row)
    with healthy.connect() as conn:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    with path.open("r+b") as file:  # a page of the table, in the middle of the file
        file.seek(4096 * 20 + 8)
        file.write(b"\xff" * 64)
    found = RunIndex(path)
    assert found.needs_rebuild and "unreadable" in found.needs_rebuild and "malformed" in found.needs_rebuild
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("index.sqlite.corrupt-")]
    assert found.query({}) == []  # a fresh file, for the registry to refill from the run folders


def test_an_index_damaged_while_a_command_runs_is_one_line_and_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    RunIndex(tmp_path / "index.sqlite")

    def malformed(*args, **kwargs):
        exc = sqlite3.DatabaseError("database disk image is malformed")
        exc.sqlite_errorcode = 11  # SQLITE_CORRUPT
        raise exc

    monkeypatch.setattr(index_module.RunIndex, "query", malformed)
    result = run_cli("runs", "list", "--json", "--runs-dir", tmp_path)
    assert_user_error(result, "the run index is damaged", "malformed", "rebuilds it")
    assert json.loads(result.stdout)["exit_code"] == 2


def test_a_checkpoint_that_cannot_be_written_is_an_os_error_of_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_save = torch.save

    def failing_save(obj, f, *args, **kwargs):
        if not hasattr(f, "getvalue"):  # the file on disk, not the in-memory buffer
            raise RuntimeError("[enforce fail at inline_container.cc:595] . unexpected pos 512 vs 1024\nframe #0")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(checkpoint.torch, "save", failing_save)
    with pytest.raises(OSError) as caught:
        checkpoint.save_checkpoint(tmp_path / "step-1.pt", {"model": {}, "step": 1})
    assert "disk is full or failing" in caught.value.strerror and "\n" not in caught.value.strerror
    assert caught.value.filename == str(tmp_path / "step-1.pt") and not list(tmp_path.iterdir())
