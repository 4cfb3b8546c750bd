"""The run registry: folders, run.json, the SQLite index, concurrency, stale runs and checkpoints."""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from datetime import timedelta
from pathlib import Path

import pytest

from vmap_cli.store import heartbeat
from vmap_cli.store import registry as registry_module
from vmap_cli.store.config import Config, resolve
from vmap_cli.store.provenance import code_version, pid_alive, process_start
from vmap_cli.store.registry import Registry, RegistryError


def config_of(preset: str = "two-agent", algo: str = "vma3c", error_rate: float = 0.01, seed: int = 1) -> Config:
    return resolve(
        cli_values={
            "run": {"preset": preset, "algo": algo},
            "game": {"error_rate": error_rate},
            "learner": {"seed": seed},
        }
    )


CONFIG = config_of()


def make_run(reg: Registry, seed: int = 1, sweep: str | None = None, pid: int | None = None, **kwargs):
    return reg.create_run(config_of(seed=seed, **kwargs), sweep=sweep, pid=pid)


@pytest.fixture(autouse=True)
def frozen_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every run of a test is created in the same second, as on a fast machine: twins must get a suffix."""
    moment = registry_module.utc_now()
    monkeypatch.setattr(registry_module, "utc_now", lambda: moment)


def visible(root: Path) -> set[str]:
    """Entries of the registry root other than the index files."""
    return {p.name for p in root.iterdir() if not p.name.startswith("index.sqlite")}


def test_create_get_list_update_remove(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    reg = Registry(tmp_path)
    run = make_run(reg)
    assert run.id.endswith("-two-agent-vma3c-er0.01-s1") and run.path == tmp_path / run.id
    assert (run.path / "checkpoints").is_dir()
    stored = json.loads((run.path / "run.json").read_text())
    assert stored["config"] == CONFIG.to_dict() and stored["status"] == "running" and stored["pid"] == os.getpid()
    assert "seed" not in stored and "preset" not in stored  # the columns are read from the config, not stored twice
    assert set(stored["versions"]) == {"python", "torch", "numpy", "gymnasium"}
    assert set(stored["code"]) == {"commit", "dirty"}
    assert reg.get(run.id) == run

    other = make_run(reg, algo="a3c", error_rate=0.02, seed=2)
    twin = make_run(reg)
    assert twin.id != run.id and twin.id.startswith(run.id[:15])
    assert [r.id for r in reg.list()] == sorted([run.id, other.id, twin.id], key=lambda i: (reg.get(i).created, i))
    assert {r.id for r in reg.list(algo="vma3c")} == {run.id, twin.id}
    assert [r.id for r in reg.list(error_rate=0.02)] == [other.id]

    updated = reg.update(run.id, steps=5000, best_mean=321.5)
    assert (updated.steps, updated.best_mean, updated.status) == (5000, 321.5, "running")
    later = registry_module.utc_now() + timedelta(seconds=90)
    monkeypatch.setattr(registry_module, "utc_now", lambda: later)
    done = reg.update(run.id, status="finished")
    assert done.ended is not None and done.wall_time == 90.0  # ended - started
    row = reg.list(status="finished")[0]
    assert (row.id, row.steps, row.best_mean, row.path) == (run.id, 5000, 321.5, run.path)
    assert reg.get(run.id).status == "finished"
    with pytest.raises(RegistryError, match="unknown status"):
        reg.update(run.id, status="done")

    reg.remove(run.id)
    assert not run.path.exists()
    assert {r.id for r in reg.list()} == {other.id, twin.id}
    with pytest.raises(RegistryError, match=r"unknown run .*vmap runs list"):
        reg.get(run.id)
    with pytest.raises(RegistryError, match="unknown run"):
        reg.remove(run.id)
    with pytest.raises(RegistryError, match="invalid run id"):
        reg.get("../etc")
    shutil.rmtree(other.path)  # a folder deleted by hand: remove() still drops its row
    reg.remove(other.id)
    assert [r.id for r in reg.list()] == [twin.id]


def test_failed_creation_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    reg = Registry(tmp_path)

    def broken_rename(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(registry_module.os, "rename", broken_rename)
    with pytest.raises(OSError, match="disk full"):
        make_run(reg)
    assert visible(tmp_path) == set() and reg.list() == []


def _worker(root: str, worker: int, count: int) -> None:
    reg = Registry(root)
    for i in range(count):
        run = reg.create_run(config_of(seed=worker * 1000 + i))
        reg.update(run.id, steps=1000 * (i + 1))
        reg.update(run.id, status="finished", best_mean=float(worker * 100 + i))


@pytest.mark.slow  # starts processes
def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    workers, count = 4, 20
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_worker, args=(str(tmp_path), w, count)) for w in range(workers)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0] * workers
    reg = Registry(tmp_path)
    rows = reg.list()
    assert len(rows) == workers * count == len({r.id for r in rows})
    assert {r.status for r in rows} == {"finished"}
    assert sorted(r.best_mean for r in rows) == sorted(float(w * 100 + i) for w in range(workers) for i in range(count))
    for row in rows:
        record = reg.get(row.id)
        assert record.steps == row.steps == 1000 * (record.seed % 1000 + 1)
    assert reg.reindex() == workers * count


def test_stale_running_run_becomes_failed(tmp_path: Path) -> None:
    reg = Registry(tmp_path)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    killed = make_run(reg, pid=dead.pid)  # its process was SIGKILLed: it never marked the run
    alive = make_run(reg, seed=2)
    finished = make_run(reg, seed=3, pid=dead.pid)
    reg.update(finished.id, status="finished")
    assert reg.mark_stale() == [killed.id]
    assert reg.get(killed.id).status == "failed" and reg.get(killed.id).ended is not None
    assert reg.get(alive.id).status == "running" and reg.get(finished.id).status == "finished"
    assert reg.list(status="failed")[0].id == killed.id
    assert reg.mark_stale() == []
    assert reg.reopen(killed.id).status == "running"


def test_a_stale_run_is_tidied_before_anyone_can_resume_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Tidying rewrites a cut log and deletes temporary files: a resumption beside it would lose its writes."""
    reg = Registry(tmp_path)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    killed = make_run(reg, pid=dead.pid)
    seen = []

    def resume_attempt(record) -> None:  # another process's `vmap train --resume`, mid-tidy
        with sqlite3.connect(tmp_path / "index.sqlite", timeout=0) as other:
            with pytest.raises(sqlite3.OperationalError, match="locked"):
                other.execute("BEGIN IMMEDIATE")
        seen.append(record.id)

    monkeypatch.setattr(reg, "tidy", resume_attempt)
    assert reg.mark_stale() == [killed.id] and seen == [killed.id]


def on_another_host(reg: Registry, run_id: str, beat_age_s: float | None) -> None:
    """The run as a compute node left it: its hostname that node's, its last beat ``beat_age_s`` ago (None: none)."""
    path = reg.get(run_id).path
    record = json.loads((path / "run.json").read_text())
    record["hostname"] = "node17"
    (path / "run.json").write_text(json.dumps(record))
    if beat_age_s is not None:
        (path / heartbeat.FILE).write_text(f"{time.time() - beat_age_s}\n")


def test_a_run_of_another_host_is_failed_once_its_heartbeat_stops(tmp_path: Path) -> None:
    """Its pid means nothing here: a node that died (or a task Slurm SIGKILLed) is told by its silent heartbeat."""
    reg = Registry(tmp_path)
    lost, beating, older_vmap = (make_run(reg, seed=seed) for seed in (1, 2, 3))
    on_another_host(reg, lost.id, beat_age_s=heartbeat.LOST_AFTER_S + 60)
    on_another_host(reg, beating.id, beat_age_s=heartbeat.BEAT_EVERY_S)
    on_another_host(reg, older_vmap.id, beat_age_s=None)  # no heartbeat: nothing tells, so it is left running
    reg.reindex()
    assert reg.mark_stale() == [lost.id]
    assert [reg.get(r.id).status for r in (lost, beating, older_vmap)] == ["failed", "running", "running"]
    assert reg.reopen(lost.id).status == "running"  # resumable: a requeued array task continues it


def test_a_training_beats_from_its_start_to_its_end(tmp_path: Path) -> None:
    with heartbeat.Heartbeat(tmp_path, every_s=0.01):
        first = heartbeat.last_beat(tmp_path)
        time.sleep(0.2)
        later = heartbeat.last_beat(tmp_path)
    assert first is not None and later is not None and later > first
    assert not heartbeat.is_lost(tmp_path)
    assert heartbeat.is_lost(tmp_path, now=later + heartbeat.LOST_AFTER_S + 1)
    (tmp_path / heartbeat.FILE).write_text("half a numb")
    assert heartbeat.last_beat(tmp_path) is None and not heartbeat.is_lost(tmp_path)  # unreadable: not proof


def test_pid_reuse_is_detected() -> None:
    start = process_start(os.getpid())
    assert start is not None and pid_alive(os.getpid(), start)
    assert not pid_alive(os.getpid(), start + 1)  # the same pid, another process


def test_checkpoint_hash_catches_a_flipped_byte(tmp_path: Path) -> None:
    reg = Registry(tmp_path)
    run = make_run(reg)
    ckpt = run.path / "checkpoints" / "step-1000.pt"
    ckpt.write_bytes(bytes(range(256)) * 40)
    entry = reg.add_checkpoint(run.id, ckpt, step=1000)
    assert entry["path"] == "checkpoints/step-1000.pt" and len(entry["sha256"]) == 64
    assert reg.get(run.id).checkpoints == [entry]
    assert reg.checkpoint(run.id) == (ckpt, entry) == reg.checkpoint(run.id, step=1000)
    with pytest.raises(RegistryError, match="no checkpoint at step 5"):
        reg.checkpoint(run.id, step=5)

    data = bytearray(ckpt.read_bytes())
    data[5000] ^= 0x01
    ckpt.write_bytes(bytes(data))
    with pytest.raises(RegistryError, match="corrupt checkpoint"):
        reg.checkpoint(run.id)
    ckpt.unlink()
    with pytest.raises(RegistryError, match="missing checkpoint"):
        reg.checkpoint(run.id, step=1000)


def test_corrupt_run_json_is_reported(tmp_path: Path) -> None:
    reg = Registry(tmp_path)
    run = make_run(reg)
    (run.path / "run.json").write_text('{"id": "half a rec')
    with pytest.raises(RegistryError, match="corrupt run record"):
        reg.get(run.id)
    with pytest.raises(RegistryError, match="corrupt run record"):
        reg.update(run.id, steps=10)
    assert [r.id for r in reg.list()] == [run.id]  # the index still lists it
    (run.path / "run.json").write_text('["not", "a", "record"]')
    with pytest.raises(RegistryError, match="corrupt run record"):
        reg.get(run.id)


def test_sweeps_group_runs(tmp_path: Path) -> None:
    reg = Registry(tmp_path)
    spec = {"preset": ["two-agent"], "algo": ["a3c", "vma3c"], "error_rate": [0.01, 0.02]}
    sweep = reg.create_sweep(spec, name="e3")
    assert sweep == "e3" and reg.create_sweep(spec) != reg.create_sweep(spec)
    with pytest.raises(RegistryError, match="exists already"):
        reg.create_sweep(spec, name="e3")
    with pytest.raises(RegistryError, match="invalid --name"):
        reg.create_sweep(spec, name="../e3")
    assert reg.get_sweep(sweep)["spec"] == spec and reg.is_sweep(sweep) and not reg.is_sweep("sweep-nope")
    assert json.loads((tmp_path / "sweeps" / f"{sweep}.json").read_text())["spec"] == spec  # the file is the truth
    reg.update_sweep(sweep, {**spec, "seeds": 3})
    assert reg.get_sweep(sweep)["spec"]["seeds"] == 3 and reg.get_sweep(sweep)["name"] == "e3"
    in_sweep = make_run(reg, sweep=sweep)
    make_run(reg, seed=2)
    assert [r.id for r in reg.list(sweep=sweep)] == [in_sweep.id]
    assert reg.get(in_sweep.id).sweep == sweep
    with pytest.raises(RegistryError, match="unknown sweep"):
        make_run(reg, sweep="sweep-nope")


def test_a_sweep_remembers_each_exported_folder_once_as_an_absolute_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Given relative, again absolute, then another: two folders, in the order first given, kept when the grid grows."""
    monkeypatch.chdir(tmp_path)
    reg = Registry(tmp_path / "runs")
    sweep = reg.create_sweep({"seeds": 1}, name="e3")
    assert "exported" not in reg.get_sweep(sweep)
    reg.remember_exported(sweep, ["results/e3", "results/e3"])
    reg.remember_exported(sweep, [tmp_path / "results" / "e3", "other"])
    reg.update_sweep(sweep, {"seeds": 3})
    assert reg.get_sweep(sweep)["exported"] == [str(tmp_path / "results" / "e3"), str(tmp_path / "other")]
    path = tmp_path / "runs" / "sweeps" / "e3.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "exported": "results/e3"}))
    with pytest.raises(RegistryError, match="'exported' is not a list of folders"):
        reg.get_sweep(sweep)


def test_code_version(tmp_path: Path) -> None:
    assert code_version(tmp_path) == {"commit": None, "dirty": None}
    project = Path(__file__).resolve().parents[2]
    if not ((project / ".git").exists() and shutil.which("git")):
        pytest.skip("not a git checkout with git installed: the commit is None, as above")
    git = subprocess.run(["git", "rev-parse", "HEAD"], cwd=project, capture_output=True, text=True, check=True)
    status = subprocess.run(["git", "status", "--porcelain"], cwd=project, capture_output=True, text=True, check=True)
    assert code_version() == {"commit": git.stdout.strip(), "dirty": bool(status.stdout.strip())}


def test_a_run_json_changed_without_the_index_refreshes_its_row(tmp_path: Path) -> None:
    """A run resumed by an index-less worker (`sweep --index`, Ray) changes run.json only: the folder wins."""
    reg = Registry(tmp_path / "runs")
    run = make_run(reg, pid=0)
    reg.update(run.id, status="interrupted", steps=10_000)
    worker = Registry(tmp_path / "runs", index=False)  # a compute node: no SQLite index written
    worker.update(run.id, status="finished", steps=60_000)
    assert reg.list()[0].status == "interrupted"  # the index, not yet reconciled
    again = Registry(tmp_path / "runs")
    again.reconcile()
    (row,) = again.list()
    assert (row.status, row.steps) == ("finished", 60_000)


def test_two_index_less_creations_of_one_name_in_one_second_both_succeed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Array jobs write no index: another task can take a run's name between the check and the rename."""
    root = tmp_path / "runs"
    Registry(root)  # the folder, as the login node made it
    reg = Registry(root, index=False)
    real_rename, raced = os.rename, []

    def rename(src, dst):
        if not raced and Path(dst).parent == root:
            raced.append(dst)
            Path(dst).mkdir()  # the other task's run, renamed into place first
            (Path(dst) / "run.json").write_text("{}")
        return real_rename(src, dst)

    monkeypatch.setattr(registry_module.os, "rename", rename)
    run = make_run(reg, pid=0)
    assert raced and run.path != Path(raced[0]) and (run.path / "run.json").is_file()
    assert run.id.startswith(Path(raced[0]).name + "-")


def test_a_sweep_is_claimed_by_one_driver_at_a_time(tmp_path: Path) -> None:
    reg = Registry(tmp_path / "runs")
    sweep_id = reg.create_sweep({"grid": []}, name="e3")
    with reg.claim_sweep(sweep_id):
        with pytest.raises(RegistryError, match=rf"sweep e3 is being run by another vmap sweep \(pid {os.getpid()}\)"):
            with Registry(tmp_path / "runs").claim_sweep(sweep_id):
                pass
    with reg.claim_sweep(sweep_id):  # released when the first driver ended
        pass
