"""`vmap sweep --backend ray`: a local Ray instance runs cells as the local backend does (sync
mode: the same numbers), ships runs back without shared storage, survives a lost node, and
without Ray installed says how to install it."""

from __future__ import annotations

import builtins
import json
import signal
import time
from pathlib import Path

import psutil
import pytest
from conftest import TINY, run_cli, spawn_vmap, wait_for
from helpers import resume_steps

from vmap_cli.store.registry import Registry

pytestmark = pytest.mark.slow  # starts Ray and training processes

ray = pytest.importorskip("ray")  # installed by `make test` ('.[dev,ray]')

GRID = ("--er", "0.01,0.02", "--algo", "vma3c", *TINY)


def evaluations(runs_dir: Path) -> dict[float, list]:
    registry = Registry(runs_dir)
    found = {}
    for row in registry.list():
        record = registry.get(row.id)
        assert record.status == "finished" and record.checkpoints
        found[record.error_rate] = [(e["step"], e["episode_rewards"]) for e in record.evaluations]
    return found


@pytest.fixture(scope="module")
def local_ray():
    # "local": a new instance even where a stale one is registered (/tmp/ray/ray_current_cluster)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_backend_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[float, list]:
    runs_dir = tmp_path_factory.mktemp("local") / "runs"
    assert run_cli("sweep", *GRID, "--runs-dir", runs_dir).exit_code == 0
    return evaluations(runs_dir)


@pytest.mark.parametrize("storage", ["shared", "ship"])
def test_a_ray_sweep_equals_the_local_one(local_ray, local_backend_runs, tmp_path: Path, storage: str) -> None:
    runs_dir = tmp_path / "runs"
    result = run_cli("sweep", *GRID, "--backend", "ray", "--storage", storage, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output + result.stderr
    assert evaluations(runs_dir) == local_backend_runs  # every run back in the driver's registry
    assert result.output.count("finished on ") == 2
    if storage == "ship":  # the run folder came whole: the log too, and the checkpoints resume
        (row,) = [r for r in Registry(runs_dir).list() if r.error_rate == 0.01]
        assert (row.path / "log.mcap").is_file() and (row.path / "config.toml").is_file()


def test_a_cell_that_fails_for_its_own_reason_is_reported_not_retried(local_ray, tmp_path: Path) -> None:
    diverging = ("--reward-scale", "1e300", "--reward-clip", "none")  # a NaN gradient: the run's own fault
    args = ("sweep", "--er", "0.01", "--algo", "vma3c", *TINY, *diverging, "--backend", "ray")
    result = run_cli(*args, "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 1
    assert "failed (exit 2): Error: training diverged" in result.output and "retr" not in result.output
    (row,) = Registry(tmp_path / "runs").list()
    assert row.status == "failed"


def test_a_lost_node_costs_one_checkpoint_interval(tmp_path: Path) -> None:
    """Two 1-CPU worker nodes; the node training a cell is removed mid-run: Ray retries the
    task on the other node, which resumes the run from its last checkpoint."""
    from ray.cluster_utils import Cluster

    if ray.is_initialized():
        ray.shutdown()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    nodes = [cluster.add_node(num_cpus=1) for _ in range(2)]
    cluster.wait_for_nodes()
    runs_dir = tmp_path / "runs"
    args = ("sweep", "--name", "lost", "--er", "0.01", "--algo", "vma3c", "--steps", "3200", "--checkpoints", "8")
    args += ("--eval-steps", "200", "--num-envs", "4", "--backend", "ray", "--address", cluster.address)
    sweep = spawn_vmap(*args, "--runs-dir", runs_dir, log=tmp_path / "sweep.log")
    try:
        deadline = time.time() + 240
        while time.time() < deadline:
            records = [json.loads(p.read_text()) for p in runs_dir.glob("2*/run.json")] if runs_dir.exists() else []
            if records and len(records[0]["checkpoints"]) >= 2:
                break
            time.sleep(0.5)
        else:
            pytest.fail("no checkpoint within 240 s")
        host_pid, reached = records[0]["pid"], records[0]["checkpoints"][-1]["step"]
        (busy,) = [node for node in nodes if _runs_on(node, host_pid)]
        cluster.remove_node(busy)
        assert sweep.wait(timeout=300) == 0, (tmp_path / "sweep.log").read_text()
        output = (tmp_path / "sweep.log").read_text()
        assert "retry after a lost worker" in output and "resumed from its checkpoint" in output
        (row,) = Registry(runs_dir).list()
        record = Registry(runs_dir).get(row.id)
        assert record.status == "finished" and record.steps == 3200
        segments = resume_steps(row.path)  # one segment per attempt: resumed, not restarted
        assert len(segments) >= 2 and int(segments["log-1.mcap"]) >= reached  # lost at most what followed it
    finally:
        if sweep.poll() is None:
            sweep.kill()
        cluster.shutdown()


def cell_processes(sweep: str) -> list[psutil.Process]:
    """The live ``vmap train`` processes of sweep ``sweep`` (on any storage: their --runs-dir may be a node's)."""
    found = []
    for process in psutil.process_iter(["cmdline", "status"]):
        cmdline = process.info["cmdline"] or []
        if process.info["status"] != psutil.STATUS_ZOMBIE and "train" in cmdline and sweep in cmdline:
            found.append(process)
    return found


def checkpointed(process: psutil.Process) -> bool:
    """Whether the run of ``vmap train`` process ``process`` has registered a checkpoint (in its own --runs-dir)."""
    try:
        cmdline = process.cmdline()
    except psutil.NoSuchProcess:
        return False
    root = Path(cmdline[cmdline.index("--runs-dir") + 1])
    records = [json.loads(p.read_text()) for p in root.glob("2*/run.json")]
    return any(r["pid"] == process.pid and r["checkpoints"] for r in records)


def test_sigterm_on_the_driver_stops_every_run_with_a_checkpoint(tmp_path: Path) -> None:
    """The runs of a stopped Ray sweep checkpoint and end within seconds, marked interrupted, and resume.

    They used to train on (a Ray worker blocks SIGINT, and its children inherited the mask) until
    Ray's shutdown SIGKILLed them, leaving their records running, then failed. On ``ship`` storage:
    what ``shared`` does (the stop reaches the runs through the same Ray worker), and the interrupted
    runs shipped back from the nodes' folders besides."""
    storage = "ship"
    name = f"stopped-{storage}-{tmp_path.name}"
    runs_dir = tmp_path / "runs"
    budget = ("--steps", "8000", "--checkpoints", "8", "--eval-steps", "200", "--num-envs", "4")
    grid = ("--name", name, "--er", "0.01,0.02", "--algo", "vma3c", *budget, "--runs-dir", runs_dir)
    log = tmp_path / "sweep.log"
    driver = spawn_vmap("sweep", *grid, "--backend", "ray", "--address", "local", "--storage", storage, log=log)
    try:
        wait_for(lambda: len(cell_processes(name)) == 2, 240, "both cells' runs", driver)
        runs = cell_processes(name)
        wait_for(lambda: all(checkpointed(p) for p in runs), 240, "a checkpoint of each run", driver)
        driver.send_signal(signal.SIGTERM)
        stopped_at = time.monotonic()
        assert driver.wait(timeout=90) == 130, log.read_text()
        assert time.monotonic() - stopped_at < 90
    finally:
        if driver.poll() is None:
            driver.kill()
    assert cell_processes(name) == [], "a run outlived its sweep"
    assert "interrupted: continue it with" in log.read_text()
    registry = Registry(runs_dir)
    registry.reconcile()  # the Ray tasks write no index
    stopped = {}
    for row in registry.list(sweep=name):
        record = registry.get(row.id)
        assert record.status == "interrupted", (record.status, log.read_text())
        assert record.checkpoints[-1]["step"] == record.steps < 8000  # a checkpoint of the moment it stopped
        stopped[record.id] = record.steps
    assert len(stopped) == 2
    continued = run_cli("sweep", "--name", name, "--workers", "2", "--runs-dir", runs_dir)  # the local backend
    assert continued.exit_code == 0, continued.output + continued.stderr
    for run_id, steps in stopped.items():
        record = registry.get(run_id)
        assert record.status == "finished" and record.steps == 8000
        assert int(resume_steps(record.path)["log-1.mcap"]) == steps  # resumed where it stopped, not restarted


def _runs_on(node, pid: int) -> bool:
    """Whether process ``pid`` descends from ``node``'s raylet."""
    import psutil

    try:
        process = psutil.Process(pid)
    except psutil.NoSuchProcess:
        return False
    raylet = node.all_processes["raylet"][0].process.pid
    return any(parent.pid == raylet for parent in process.parents())


def test_without_ray_installed_the_backend_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    result = run_cli("sweep", *GRID, "--backend", "ray", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2 and "pip install -e '.[ray]'" in result.stderr
    assert result.stderr.count("\n") == 1 and not (tmp_path / "runs" / "sweeps").exists()


def test_ray_options_need_the_ray_backend(tmp_path: Path) -> None:
    result = run_cli("sweep", *GRID, "--address", "auto", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2 and "--backend ray" in result.stderr
