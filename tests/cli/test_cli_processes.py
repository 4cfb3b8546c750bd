"""Real ``vmap train`` processes: stopped by SIGINT / SIGTERM, killed by SIGKILL, resumed; two at once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import (
    VMAP_BIN,
    after_every_update,
    read_record,
    run_cli,
    run_dirs,
    spawn_vmap,
    subprocess_env,
    vmap_process,
    wait_for,
)
from helpers import resume_steps

from vmap_cli.store.files import sha256_file
from vmap_cli.store.logread import read_log
from vmap_cli.store.registry import Registry

pytestmark = pytest.mark.slow  # trains, or starts processes

# Grid observations and 16 games: ~1 s per checkpoint here, long enough to be stopped in the middle.
BUDGET = ("--observation", "grid", "--steps", "3200", "--checkpoints", "4", "--eval-steps", "200")
SCHEDULE = [800, 1600, 2400, 3200]


def registered_checkpoints(runs_dir: Path) -> int:
    """Checkpoints in the run.json of the registry's one run (0 while there is none)."""
    dirs = run_dirs(runs_dir)
    if not dirs or not (dirs[0] / "run.json").is_file():
        return 0
    return len(read_record(dirs[0])["checkpoints"])


def start_and_wait_for_a_checkpoint(
    runs_dir: Path, log: Path, *extra: str, while_running: Callable[[Path], None] | None = None
) -> subprocess.Popen[bytes]:
    """Start a training process; return once its first checkpoint is registered (``while_running`` before)."""
    proc = spawn_vmap("train", *BUDGET, *extra, "--runs-dir", runs_dir, log=log)
    try:
        if while_running is not None:
            wait_for(lambda: bool(run_dirs(runs_dir)), 120, "the run folder", proc)
            while_running(run_dirs(runs_dir)[0])
        wait_for(lambda: registered_checkpoints(runs_dir) >= 1, 120, "the first checkpoint", proc)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return proc


def refuse_to_touch_a_running_run(run_dir: Path) -> None:
    runs_dir = run_dir.parent
    refused = run_cli("runs", "rm", run_dir.name, "--yes", "--runs-dir", runs_dir)
    assert refused.exit_code == 2 and "is running" in refused.stderr and run_dir.is_dir()
    refused = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir)
    assert refused.exit_code == 2 and "is running" in refused.stderr
    assert read_record(run_dir)["status"] == "running"  # the next command's stale check leaves a live run alone


def assert_resumes_to_the_end(runs_dir: Path, run_dir: Path) -> dict:
    resumed = vmap_process("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert "Traceback" not in resumed.stderr
    record = read_record(run_dir)
    assert record["status"] == "finished" and record["steps"] == SCHEDULE[-1]
    assert set(SCHEDULE) <= {c["step"] for c in record["checkpoints"]}
    for entry in record["checkpoints"]:
        assert sha256_file(run_dir / entry["path"]) == entry["sha256"]
    return record


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_training_with_a_checkpoint_and_resume_finishes(tmp_path: Path, signum: int) -> None:
    runs_dir, output = tmp_path / "runs", tmp_path / "train.out"
    check = refuse_to_touch_a_running_run if signum == signal.SIGINT else None
    proc = start_and_wait_for_a_checkpoint(runs_dir, output, while_running=check)
    proc.send_signal(signum)  # at once: it lands in the evaluation of checkpoint 800 or the update after it
    assert proc.wait(timeout=120) == 130
    text = output.read_text()
    assert "Traceback" not in text and "interrupted" in text and "vmap train --resume" in text

    (run_dir,) = run_dirs(runs_dir)
    record = read_record(run_dir)
    assert record["status"] == "interrupted" and record["pid"] == proc.pid
    steps = [c["step"] for c in record["checkpoints"]]
    assert steps[0] == SCHEDULE[0] and len(steps) >= 2  # the scheduled one and the one of the stop
    assert steps[-1] == record["steps"] and SCHEDULE[0] < record["steps"] < SCHEDULE[-1]
    assert (run_dir / record["checkpoints"][-1]["path"]).is_file()
    log = read_log(run_dir)
    assert log.incomplete == {} and [e["step"] for e in log.metrics["/eval"]][0] == SCHEDULE[0]
    listed = run_cli("runs", "list", "--json", "--runs-dir", runs_dir)
    assert [r["status"] for r in json.loads(listed.stdout)] == ["interrupted"]

    stopped_at = record["steps"]
    assert_resumes_to_the_end(runs_dir, run_dir)
    assert resume_steps(run_dir) == {"log.mcap": None, "log-1.mcap": str(stopped_at)}
    log = read_log(run_dir)
    assert log.incomplete == {} and [p.name for p in log.segments] == ["log.mcap", "log-1.mcap"]
    assert len(log.metrics["/ceiling"]) == 1
    assert [e["step"] for e in log.metrics["/eval"]] == SCHEDULE  # every checkpoint evaluated once
    train_steps = [m["step"] for m in log.metrics["/train"]]
    assert train_steps == sorted(train_steps) and train_steps[-1] == SCHEDULE[-1]


def test_sigkill_then_the_next_command_marks_it_failed_and_resume_finishes(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    proc = start_and_wait_for_a_checkpoint(runs_dir, tmp_path / "train.out", "--quiet")
    proc.kill()
    assert proc.wait(timeout=60) == -signal.SIGKILL
    (run_dir,) = run_dirs(runs_dir)
    record = read_record(run_dir)
    assert record["status"] == "running"  # nobody could mark it
    last_complete = record["checkpoints"][-1]["step"]

    listed = vmap_process("runs", "list", "--json", "--runs-dir", runs_dir)
    assert listed.returncode == 0, listed.stderr
    (row,) = json.loads(listed.stdout)
    assert (row["id"], row["status"]) == (run_dir.name, "failed")
    assert read_record(run_dir)["status"] == "failed"

    before = read_log(run_dir)  # the killed writer's file: no footer, what was flushed is there
    assert [p.name for p in before.segments] == ["log.mcap"]

    assert_resumes_to_the_end(runs_dir, run_dir)
    assert resume_steps(run_dir) == {"log.mcap": None, "log-1.mcap": str(last_complete)}
    log = read_log(run_dir)
    assert [p.name for p in log.segments] == ["log.mcap", "log-1.mcap"]
    assert set(log.incomplete) <= {"log.mcap"} and "log-1.mcap" not in log.incomplete
    evaluated = [e["step"] for e in log.metrics.get("/eval", [])]
    assert evaluated == sorted(set(evaluated)) and evaluated[-1] == SCHEDULE[-1]
    # Last, what the kill may not take away. It most likely landed while checkpoint 800 was being
    # evaluated, before anything but the log's header had been flushed.
    lost = []
    if len(log.metrics.get("/ceiling", [])) != 1:
        lost.append(f"/ceiling messages: {len(log.metrics.get('/ceiling', []))} (the scripted ceiling is gone)")
    if evaluated != SCHEDULE:
        lost.append(f"checkpoints never evaluated: {sorted(set(SCHEDULE) - set(evaluated))}")
    assert not lost, "; ".join(lost)


def test_the_ceiling_is_on_disk_before_training_starts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What a SIGKILL during the first stretch of training finds in the log: the /ceiling, computed once."""
    runs_dir, seen = tmp_path / "runs", []

    def after_update(step: int) -> None:
        if not seen:
            (run_dir,) = run_dirs(runs_dir)
            seen.append(read_log(run_dir).metrics.get("/ceiling", []))

    after_every_update(monkeypatch, after_update)
    budget = ("--observation", "grid", "--num-envs", "4", "--steps", "40", "--checkpoints", "1", "--eval-steps", "200")
    result = run_cli("train", *budget, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    assert len(seen) == 1 and len(seen[0]) == 1, "the /ceiling message is not flushed: a kill now would lose it"


def test_a_stop_right_at_a_checkpoint_step_still_gets_that_checkpoint_evaluated(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Deterministic twin of the race above: SIGINT arrives in the update that reaches checkpoint 400."""
    runs_dir, sent = tmp_path / "runs", []

    def after_update(step: int) -> None:
        if step == 400 and not sent:
            sent.append(step)
            os.kill(os.getpid(), signal.SIGINT)

    after_every_update(monkeypatch, after_update)
    budget = ("--observation", "grid", "--num-envs", "4", "--steps", "800", "--checkpoints", "2", "--eval-steps", "200")
    stopped = run_cli("train", *budget, "--runs-dir", runs_dir)
    assert stopped.exit_code == 130 and sent == [400], stopped.output
    (run_dir,) = run_dirs(runs_dir)
    record = read_record(run_dir)
    assert (record["status"], record["steps"], [c["step"] for c in record["checkpoints"]]) == (
        "interrupted",
        400,
        [400],
    )

    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output
    assert read_record(run_dir)["status"] == "finished"
    evaluated = [e["step"] for e in read_log(run_dir).metrics["/eval"]]
    assert evaluated == [400, 800], f"checkpoint 400 was saved but never evaluated: /eval steps {evaluated}"


def test_two_processes_writing_one_registry_lose_nothing(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    args = ("train", "--observation", "grid", "--steps", "800", "--checkpoints", "2", "--eval-steps", "200")
    args += ("--num-envs", "4", "--quiet", "--runs-dir", str(runs_dir))
    Registry(runs_dir)  # the index exists before they race (both would create it otherwise; also fine)
    procs = [spawn_vmap(*args, log=tmp_path / f"train-{i}.out") for i in range(2)]
    codes = [p.wait(timeout=180) for p in procs]
    assert codes == [0, 0], [(tmp_path / f"train-{i}.out").read_text()[-500:] for i in range(2)]

    dirs = run_dirs(runs_dir)
    assert len(dirs) == 2 and not [p for p in runs_dir.iterdir() if p.name.startswith(".")]
    records = {d.name: read_record(d) for d in dirs}
    assert {r["pid"] for r in records.values()} == {p.pid for p in procs}
    for run_id, record in records.items():
        assert record["id"] == run_id and record["status"] == "finished" and record["steps"] == 800
        assert [c["step"] for c in record["checkpoints"]] == [400, 800]
        for entry in record["checkpoints"]:
            assert sha256_file(runs_dir / run_id / entry["path"]) == entry["sha256"]
        assert [e["step"] for e in read_log(runs_dir / run_id).metrics["/eval"]] == [400, 800]

    listed = run_cli("runs", "list", "--json", "--runs-dir", runs_dir)
    rows = {r["id"]: r for r in json.loads(listed.stdout)}
    assert rows.keys() == records.keys()
    for run_id, row in rows.items():
        assert (row["status"], row["steps"], row["best_mean"]) == ("finished", 800, records[run_id]["best_mean"])
    assert Registry(runs_dir).reindex() == 2  # rebuilt from the folders (the truth), the index says the same
    relisted = json.loads(run_cli("runs", "list", "--json", "--runs-dir", runs_dir).stdout)
    assert {r["id"]: (r["status"], r["steps"], r["best_mean"]) for r in relisted} == {
        i: (r["status"], r["steps"], r["best_mean"]) for i, r in rows.items()
    }


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_stopping_a_sweep_stops_its_runs_and_the_same_command_finishes_it(tmp_path: Path, signum: int) -> None:
    """Ctrl-C (to the whole process group, as a terminal sends it) or SIGTERM (to the sweep alone);
    then the same command again: every cell once, the interrupted run resumed, not restarted."""
    runs_dir = tmp_path / "runs"
    args = [
        "sweep",
        "--name",
        "e3",
        "--er",
        "0.01,0.02",
        "--algo",
        "vma3c",
        "--workers",
        "1",
        "--steps",
        "3200",
        "--checkpoints",
        "4",
        "--eval-steps",
        "200",
        "--runs-dir",
        str(runs_dir),
    ]
    # A new session with the default SIGINT action: a background process of a shell ignores it.
    with open(tmp_path / "sweep.log", "wb") as stream:
        proc = subprocess.Popen(
            [str(VMAP_BIN), *args],
            env=subprocess_env(),
            stdout=stream,
            stderr=stream,
            start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    try:
        wait_for(lambda: registered_checkpoints(runs_dir) >= 1, 120, "the first run's first checkpoint", proc)
        if signum == signal.SIGINT:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=120) == 130, (tmp_path / "sweep.log").read_text()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    rows = json.loads(vmap_process("runs", "list", "--json", "--runs-dir", runs_dir).stdout)
    assert [r["status"] for r in rows] == ["interrupted"]  # the queued one never started
    assert "vmap sweep --name e3" in (tmp_path / "sweep.log").read_text()
    interrupted = rows[0]

    status = json.loads(vmap_process("sweep", "--name", "e3", "--status", "--json", "--runs-dir", runs_dir).stdout)
    assert [c["state"] for c in status] == ["interrupted", "missing"]
    again = vmap_process(*args, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "2 cells, 0 done or running, 2 to run" in again.stdout
    rows = json.loads(vmap_process("runs", "list", "--json", "--runs-dir", runs_dir).stdout)
    assert sorted(r["error_rate"] for r in rows) == [0.01, 0.02] and {r["status"] for r in rows} == {"finished"}
    assert interrupted["id"] in {r["id"] for r in rows}  # resumed in place
    resumed = next(r for r in rows if r["id"] == interrupted["id"])
    assert resumed["steps"] == 3200
    segments = resume_steps(runs_dir / interrupted["id"])  # from the stop's checkpoint, not from step 0
    assert segments == {"log.mcap": None, "log-1.mcap": str(interrupted["steps"])}
    third = vmap_process(*args)
    assert "2 done or running, 0 to run" in third.stdout and len(run_dirs(runs_dir)) == 2


WAIT_POLICY_AT_TORCH_IMPORT = """
import builtins, os, sys
real_import = builtins.__import__
def watching(name, *args, **kwargs):
    if name == "torch" and "torch" not in sys.modules:
        print("at torch import:", os.environ.get("OMP_WAIT_POLICY"), file=sys.stderr)
    return real_import(name, *args, **kwargs)
builtins.__import__ = watching
sys.argv = ["vmap", "train", "--help"]
from vmap_cli.cli.entry import main
main()
"""


@pytest.mark.parametrize(("given", "seen"), [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_the_vmap_command_sets_openmps_passive_wait_unless_the_user_chose(given: str | None, seen: str) -> None:
    """Beside another CPU-bound process, OpenMP's default spinning cost a run 3/4 of its speed (bench --busy).
    OpenMP reads the variable once, when torch loads: the command must set it before."""
    env = {k: v for k, v in subprocess_env().items() if k != "OMP_WAIT_POLICY"}
    if given is not None:
        env["OMP_WAIT_POLICY"] = given
    done = subprocess.run(
        [sys.executable, "-c", WAIT_POLICY_AT_TORCH_IMPORT], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert f"at torch import: {seen}" in done.stderr
