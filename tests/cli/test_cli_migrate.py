"""``vmap runs migrate``: a run folder as vmap 0.1 left it, refused by every reader until migrated, then used.

The 0.1 folder is built by hand from a run of this vmap, as vmap 0.1 (commit 6faedc6:
``vmap_cli/registry.py``, ``agents/checkpoint.py``, ``vmap_cli/train.py``) wrote one: run.json of
``record_version`` 1 (the index's columns and the device beside the config, the process start in
clock ticks, no machines, evaluations or ceiling), a config without the settings added since,
checkpoints of format 1 (the payload unsealed, the whole config in it and ``game_config`` beside),
config.toml of that config, and an index of layout 0 with a ``sweeps`` table. The log is this
vmap's, whose ``/eval`` and ``/ceiling`` records 0.1's reader read the same way.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import sqlite3
import tomllib
from pathlib import Path

import pytest
import tomli_w
import torch
from conftest import assert_user_error, read_record, run_cli, run_dirs

from agents.checkpoint import load_checkpoint, stored_format
from vmap_cli.store import migrate
from vmap_cli.store.index import LAYOUT_VERSION, stored_layout
from vmap_cli.store.logread import read_log

pytestmark = pytest.mark.slow  # trains

MIGRATE = "written by vmap 0.1: run `vmap runs migrate`"
ADDED_LEARNER = ("optimizer", "reward_scale", "er_schedule", "precision", "threads", "pipeline")
"""Learner settings vmap 0.1 did not have (its run section had no keep_checkpoints either)."""
V01_FIELDS = ("id", "preset", "algo", "error_rate", "seed", "config", "created", "status", "steps", "best_mean")
V01_FIELDS += ("started", "ended", "wall_time", "sweep", "pid", "hostname", "pid_start", "device", "code", "versions")
V01_INDEX = """
CREATE TABLE runs (id TEXT PRIMARY KEY, created TEXT NOT NULL, preset TEXT NOT NULL, algo TEXT NOT NULL,
    error_rate REAL NOT NULL, seed INTEGER NOT NULL, status TEXT NOT NULL, steps INTEGER NOT NULL DEFAULT 0,
    best_mean REAL, wall_time REAL, sweep TEXT, pid INTEGER, hostname TEXT);
CREATE INDEX runs_sweep ON runs (sweep);
CREATE TABLE sweeps (id TEXT PRIMARY KEY, created TEXT NOT NULL, name TEXT, spec TEXT NOT NULL);
"""


class Killed(BaseException):
    """Stands for SIGKILL: nothing after it runs in the process but its ``finally`` blocks."""


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run of this vmap: 800 steps, checkpoints at 400 and 800 (both full), fp32 as 0.1 trained."""
    runs_dir = tmp_path_factory.mktemp("trained") / "runs"
    budget = ("--steps", "800", "--checkpoints", "2", "--eval-steps", "200", "--num-envs", "4")
    settings = ("--observation", "grid", "--keep-checkpoints", "all", "--precision", "fp32", "--quiet")
    result = run_cli("train", *budget, *settings, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    return runs_dir


def as_v01(run_dir: Path, total_steps: int = 1200, checkpoints: int = 3, status: str = "interrupted") -> None:
    """Rewrite ``run_dir`` as vmap 0.1 left it; by default stopped at 800 of a 1,200-step budget, so it resumes."""
    record = read_record(run_dir)
    (run_dir / ".heartbeat").unlink()  # vmap 0.1's runs had none
    config = record["config"]
    del config["run"]["keep_checkpoints"]
    for key in ADDED_LEARNER:
        del config["learner"][key]
    config["learner"].update(total_steps=total_steps, checkpoints=checkpoints)
    for entry in record["checkpoints"]:
        file = run_dir / entry["path"]
        sealed = torch.load(file, weights_only=True)
        payload = torch.load(io.BytesIO(sealed["content"].numpy().tobytes()), weights_only=True)
        payload.update(format=1, config=config, game_config=config["game"])
        torch.save(payload, file)
        entry.update(sha256=hashlib.sha256(file.read_bytes()).hexdigest(), size=file.stat().st_size)
        del entry["kind"]
    v01 = {key: record.get(key) for key in V01_FIELDS if key in record}
    v01.update(preset=config["run"]["preset"], algo=config["run"]["algo"], device=config["learner"]["device"])
    v01.update(error_rate=config["game"]["error_rate"], seed=config["learner"]["seed"], status=status)
    v01.update(pid_start=123456, checkpoints=record["checkpoints"], record_version=1)
    (run_dir / "run.json").write_text(json.dumps(v01, indent=2))
    (run_dir / "config.toml").write_text(tomli_w.dumps(config))
    runs_dir = run_dir.parent
    for name in ("index.sqlite", "index.sqlite-wal", "index.sqlite-shm"):
        (runs_dir / name).unlink(missing_ok=True)
    with sqlite3.connect(runs_dir / "index.sqlite") as conn:
        conn.executescript(V01_INDEX)
        row = [v01[c] for c in ("id", "created", "preset", "algo", "error_rate", "seed", "status", "steps")]
        row += [v01[c] for c in ("best_mean", "wall_time", "sweep", "pid", "hostname")]
        conn.execute(f"INSERT INTO runs VALUES ({', '.join('?' * len(row))})", row)
    conn.close()


@pytest.fixture
def v01(trained: Path, tmp_path: Path) -> Path:
    """A registry holding one run folder of vmap 0.1 (a private copy): its folder."""
    runs_dir = tmp_path / "runs"
    shutil.copytree(trained, runs_dir)
    (run_dir,) = run_dirs(runs_dir)
    as_v01(run_dir)
    return run_dir


def files_of(runs_dir: Path) -> dict[str, bytes]:
    """Every file under ``runs_dir`` with its content (the index's WAL files aside)."""
    return {
        p.relative_to(runs_dir).as_posix(): p.read_bytes()
        for p in sorted(runs_dir.rglob("*"))
        if p.is_file() and not p.name.endswith(("-wal", "-shm"))
    }


def migrate_cli(runs_dir: Path, *args: str):
    return run_cli("runs", "migrate", *args, "--runs-dir", runs_dir)


def test_every_reader_refuses_a_v01_folder_in_one_line_naming_the_migration(v01: Path) -> None:
    runs = ("--runs-dir", v01.parent)
    before = {name: data for name, data in files_of(v01.parent).items() if not name.startswith("index")}
    assert_user_error(run_cli("runs", "show", v01.name, *runs), MIGRATE, "record_version 1")
    assert_user_error(run_cli("eval", "--checkpoint", v01.name, "--steps", "200", *runs), MIGRATE)
    assert_user_error(run_cli("train", "--resume", v01.name, "--quiet", *runs), MIGRATE)
    checkpoint = v01 / "checkpoints" / "step-000000400.pt"
    line = assert_user_error(run_cli("eval", "--checkpoint", checkpoint, "--steps", "200"), MIGRATE)
    assert str(checkpoint) in line and "format 1" in line
    assert_user_error(run_cli("runs", "list", *runs), MIGRATE)  # the index of layout 0 is rebuilt: run.json read
    after = {name: data for name, data in files_of(v01.parent).items() if not name.startswith("index")}
    assert after == before  # nothing converted on the way


def test_migrate_rewrites_a_v01_folder_once_and_says_what_changed(v01: Path) -> None:
    runs_dir = v01.parent
    before = files_of(runs_dir)
    dry = migrate_cli(runs_dir, "--dry-run")
    assert dry.exit_code == 0, dry.output
    assert f"would migrate {v01.name}: run.json in layout 2" in dry.stdout
    assert "index: layout 0, would be rebuilt" in dry.stdout and "nothing written" in dry.stdout
    assert files_of(runs_dir) == before

    done = migrate_cli(runs_dir)
    assert done.exit_code == 0, done.output
    (line,) = [line for line in done.stdout.splitlines() if line.startswith("migrated")]
    for said in ("precision=fp32", "keep_checkpoints=all", "2 checkpoint(s) sealed", "config.toml rewritten"):
        assert said in line, line
    assert "2 evaluation(s) and the scripted ceiling copied from the log" in line
    assert "index: layout 0, rebuilt from the run folders" in done.stdout
    assert stored_layout(runs_dir / "index.sqlite") == LAYOUT_VERSION

    record = read_record(v01)
    assert record["record_version"] == 2 and record["pid_start"] is None
    assert not {"preset", "algo", "error_rate", "seed", "device"} & record.keys()
    learner = record["config"]["learner"]
    added = {k: learner[k] for k in ("precision", "threads", "optimizer", "reward_scale")}
    assert added == {"precision": "fp32", "threads": 0, "optimizer": "rmsprop", "reward_scale": 1.0}
    assert (learner["er_schedule"], learner["pipeline"]) == ([], "off")
    assert record["config"]["run"]["keep_checkpoints"] == "all"
    logged = read_log(v01).metrics
    assert [(e["step"], e["mean"]) for e in record["evaluations"]] == [(m["step"], m["mean"]) for m in logged["/eval"]]
    assert record["ceiling"]["mean"] == logged["/ceiling"][0]["mean"]
    for entry in record["checkpoints"]:
        file = v01 / entry["path"]
        assert set(torch.load(file, weights_only=True)) == {"format", "sha256", "content"}
        assert entry["sha256"] == hashlib.sha256(file.read_bytes()).hexdigest() and entry["kind"] == "full"
        state = load_checkpoint(file)
        assert "game_config" not in state and set(state["config"]) == {"game", "learner"}
        assert state["config"]["learner"]["precision"] == "fp32" and state["config"]["learner"]["total_steps"] == 1200
    with open(v01 / "config.toml", "rb") as stream:
        assert tomllib.load(stream)["learner"]["pipeline"] == "off"
    assert not list(v01.rglob(".*"))  # no journal, no sealed file left beside

    migrated = files_of(runs_dir)
    again = migrate_cli(runs_dir)
    assert again.exit_code == 0 and again.stdout.strip() == (
        f"nothing to migrate in {runs_dir}: 1 run folder(s), all in today's formats"
    )
    assert files_of(runs_dir) == migrated


def test_after_migrate_list_show_eval_and_resume_work(v01: Path) -> None:
    runs = ("--runs-dir", v01.parent)
    assert migrate_cli(v01.parent).exit_code == 0
    listed = run_cli("runs", "list", "--json", *runs)
    assert listed.exit_code == 0 and listed.stderr == "", listed.output
    assert [(r["id"], r["status"], r["steps"]) for r in json.loads(listed.stdout)] == [(v01.name, "interrupted", 800)]
    shown = run_cli("runs", "show", v01.name, "--json", *runs)
    assert shown.exit_code == 0 and shown.stderr == "", shown.output
    data = json.loads(shown.stdout)
    assert [e["step"] for e in data["evaluations"]] == [400, 800] and data["unevaluated_checkpoints"] == []
    assert data["ceiling"] is not None
    for spec in (v01.name, f"{v01.name}:400", str(v01 / "checkpoints" / "step-000000400.pt")):
        evaluated = run_cli("eval", "--checkpoint", spec, "--steps", "200", "--json", *runs)
        assert evaluated.exit_code == 0, evaluated.output

    resumed = run_cli("train", "--resume", v01.name, "--quiet", *runs)
    assert resumed.exit_code == 0, resumed.output
    record = read_record(v01)
    assert (record["status"], record["steps"]) == ("finished", 1200)
    assert [e["step"] for e in record["evaluations"]] == [400, 800, 1200]
    assert [c["step"] for c in record["checkpoints"]] == [400, 800, 1200]
    assert all(load_checkpoint(v01 / c["path"])["step"] == c["step"] for c in record["checkpoints"])


def second_run(v01: Path, name: str) -> Path:
    """Another 0.1 run folder beside ``v01``: a copy under its own id."""
    other = v01.parent / name
    shutil.copytree(v01, other)
    record = json.loads((other / "run.json").read_text())
    (other / "run.json").write_text(json.dumps({**record, "id": name}, indent=2))
    return other


def damage(run_dir: Path) -> None:
    path = run_dir / "checkpoints" / "step-000000400.pt"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def lose(run_dir: Path) -> None:
    (run_dir / "checkpoints" / "step-000000400.pt").unlink()


def running(run_dir: Path) -> None:
    """Marked running by this very process, its start as 0.1 recorded it (clock ticks since boot)."""
    record = json.loads((run_dir / "run.json").read_text())
    ticks = int(Path(f"/proc/{os.getpid()}/stat").read_text().rsplit(")", 1)[1].split()[19])
    record.update(status="running", pid=os.getpid(), pid_start=ticks)
    (run_dir / "run.json").write_text(json.dumps(record))


@pytest.mark.parametrize(
    ("spoil", "reason"),
    [
        (damage, "its checkpoint checkpoints/step-000000400.pt does not match its SHA-256 (damaged)"),
        (lose, "its checkpoint checkpoints/step-000000400.pt is missing"),
        (running, f"it is running (pid {os.getpid()})"),
    ],
    ids=["damaged-checkpoint", "missing-checkpoint", "running"],
)
def test_a_folder_that_cannot_be_migrated_is_refused_and_nothing_is_written(v01: Path, spoil, reason: str) -> None:
    spoil(second_run(v01, "z-spoiled-run"))
    before = files_of(v01.parent)
    for args in ((), ("--dry-run",)):
        line = assert_user_error(migrate_cli(v01.parent, *args), "cannot migrate run z-spoiled-run", reason)
        assert line.endswith("nothing was written")
        assert files_of(v01.parent) == before  # the good run beside it is not migrated either


def test_a_dead_v01_run_marked_running_is_marked_failed(v01: Path) -> None:
    record = json.loads((v01 / "run.json").read_text())
    record.update(status="running", pid=2**22 + 7)  # above any pid_max: no such process
    (v01 / "run.json").write_text(json.dumps(record))
    done = migrate_cli(v01.parent)
    assert done.exit_code == 0 and "marked failed: its process is gone" in done.stdout, done.output
    assert read_record(v01)["status"] == "failed"


def test_a_migration_killed_while_replacing_checkpoints_is_finished_by_the_next(
    v01: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_replace, replaced = os.replace, []

    def die_at_the_second_checkpoint(source, target) -> None:
        if str(source).endswith(".sealed"):  # a sealed checkpoint put in place of its 0.1 file
            replaced.append(target)
            if len(replaced) == 2:
                raise Killed
        real_replace(source, target)

    monkeypatch.setattr(os, "replace", die_at_the_second_checkpoint)
    with pytest.raises(Killed):
        migrate_cli(v01.parent)
    monkeypatch.undo()
    formats = sorted(stored_format(p) for p in (v01 / "checkpoints").glob("step-*.pt"))
    assert formats == [1, 2] and (v01 / migrate.JOURNAL).is_file()  # one replaced, one not: the journal says which
    assert_user_error(run_cli("runs", "show", v01.name, "--runs-dir", v01.parent), MIGRATE)  # still 0.1's

    done = migrate_cli(v01.parent)
    assert done.exit_code == 0, done.output
    assert "1 checkpoint(s) sealed with their SHA-256" in done.stdout
    assert "1 checkpoint(s) sealed by a migration cut short" in done.stdout
    record = read_record(v01)
    assert all(load_checkpoint(v01 / c["path"])["step"] == c["step"] for c in record["checkpoints"])
    assert not (v01 / migrate.JOURNAL).exists()
    evaluated = run_cli("eval", "--checkpoint", f"{v01.name}:400", "--steps", "200", "--runs-dir", v01.parent)
    assert evaluated.exit_code == 0, evaluated.output


def test_a_migration_killed_after_its_run_json_is_finished_by_the_next(
    v01: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_write = migrate.atomic_write_json

    def write_then_die(path: Path, data) -> None:
        real_write(path, data)
        if path.name == "run.json":
            raise Killed

    monkeypatch.setattr(migrate, "atomic_write_json", write_then_die)
    with pytest.raises(Killed):
        migrate_cli(v01.parent)
    monkeypatch.undo()
    assert (v01 / migrate.JOURNAL).is_file() and read_record(v01)["record_version"] == 2
    shown = run_cli("runs", "show", v01.name, "--runs-dir", v01.parent)
    assert shown.exit_code == 0, shown.output  # the run reads already: run.json is the truth
    done = migrate_cli(v01.parent)
    assert done.exit_code == 0 and "the journal of a migration cut short" in done.stdout, done.output
    assert not (v01 / migrate.JOURNAL).exists()
    assert "nothing to migrate" in migrate_cli(v01.parent).stdout
