"""The Ray backend of ``vmap sweep``: each cell a Ray task, on a Ray cluster or a local Ray instance.

A task runs the cell's ``vmap train`` as a subprocess of its worker, ``--cpus-per-run`` threads,
and never touches the SQLite index (WAL needs every process on one host): only the driver
indexes, when the sweep ends. Storage, both ways:

* ``shared`` (a runs dir every node sees: NFS, a mounted bucket): the task trains into it.
* ``ship``: the task trains into its node's local disk and ships the run folder to the driver
  through Ray's object store (a :class:`RunCollector` actor pinned to the driver's node) each
  time the run writes a checkpoint, and once more when it ends. A lost node costs at most one
  checkpoint interval.

Faults: a task whose worker or node dies is retried by Ray (``max_retries``); every attempt
first looks for the cell's run (in the shared dir, or the driver's copy fetched from the
collector) and resumes it from its last checkpoint instead of starting over. A cell whose
``vmap train`` exits non-zero (its own fault: a bad config, a diverged run) returns that code:
Ray does not retry it, and the sweep reports it.

Stopping (Ctrl-C or SIGTERM on the driver): no cell starts any more, every run is stopped with a
checkpoint of that moment and marked ``interrupted`` (shipped back when shipping), and the driver
waits for them before Ray shuts down; ``vmap sweep --name`` resumes them.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from envs.validation import ConfigError
from vmap_cli.store.files import atomic_write_json
from vmap_cli.store.registry import Registry
from vmap_cli.sweep.grid import Job, SweepCell, cells_of

RAY_MISSING = "the ray backend needs Ray: pip install -e '.[ray]' (or pip install 'ray>=2.9')"
MAX_RETRIES = 3
"""Attempts Ray makes after a worker or node dies; a cell's own failure is never retried."""
SHIP_EVERY_S = 2.0
STOP_POLL_S = 0.5
"""How often a task asks whether the sweep is stopping: the most a stop waits before a run is told."""
STOP_TIMEOUT_S = 180.0
"""How long a stopped sweep waits for its runs' checkpoints before Ray's shutdown kills what is left."""


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError(f"invalid --backend ray: {RAY_MISSING}") from None
    return ray


def cell_in(root: str | Path, sweep_id: str, job: Job) -> SweepCell:
    """The cell of ``job`` with its run as the folders under ``root`` hold it (no index read)."""
    (cell,) = cells_of([job], Registry(root, create=True, index=False).list(sweep=sweep_id))
    return cell


def prepare_run_process() -> None:
    """In the run's process, between fork and exec: what the Ray worker's state must not pass on.

    A fork keeps the worker's signal mask, and a Ray worker blocks SIGINT: the run would never
    see the SIGINT or SIGTERM that asks it to checkpoint and stop, train on, and be SIGKILLed by
    Ray's shutdown with nothing saved. So the run starts with no signal blocked, as from a shell.
    It is also SIGKILLed when the worker that started it dies (Linux's PR_SET_PDEATHSIG), so that a
    retried cell never meets its previous attempt still writing.
    """
    import ctypes

    signal.pthread_sigmask(signal.SIG_SETMASK, set())
    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def run_files(folder: Path, latest_only: bool = False) -> dict[str, bytes]:
    """A run folder's files by relative path; ``latest_only``: of the checkpoints, the latest full one."""
    files = {}
    checkpoints = sorted(folder.glob("checkpoints/step-*.pt"))
    full = [p for p in checkpoints if not p.name.endswith("-model.pt")]
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.name.startswith("."):
            continue
        if latest_only and path in checkpoints and (not full or path != full[-1]):
            continue
        files[path.relative_to(folder).as_posix()] = path.read_bytes()
    return files


def write_files(folder: Path, files: dict[str, bytes]) -> None:
    """Files into a run folder, each atomically, run.json last (so the record never names a missing file)."""
    for name in sorted(files, key=lambda n: n == "run.json"):
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.ship")
        tmp.write_bytes(files[name])
        os.replace(tmp, path)


class RunCollector:
    """On the driver's node: the run folders that tasks ship back, and the copy a retried task fetches."""

    def __init__(self, runs_dir: str, sweep_file: dict[str, Any]) -> None:
        self.root, self.sweep_file = Path(runs_dir), sweep_file
        self.starts: dict[str, int] = {}
        self.stopping = False

    def start(self, label: str) -> int | None:
        """Count an attempt at a cell; returns its number (1 for the first), or None once the sweep is stopping."""
        if self.stopping:
            return None
        self.starts[label] = self.starts.get(label, 0) + 1
        return self.starts[label]

    def stop(self) -> list[str]:
        """The sweep is stopping: no cell starts from now on; returns the labels of the cells that did start.

        Every task asks :meth:`is_stopping` while its run trains, and stops the run with a checkpoint
        when told. A flag the tasks ask for, not ``ray.cancel``: a cancel is a KeyboardInterrupt
        raised through the worker's SIGINT handler, which is not there when the driver was started
        with SIGINT ignored (``nohup``, or ``&`` in a script), so it would never reach the task.
        """
        self.stopping = True
        return list(self.starts)

    def is_stopping(self) -> bool:
        return self.stopping

    def store(self, run_id: str, files: dict[str, bytes]) -> None:
        write_files(self.root / run_id, files)

    def fetch(self, job: Job) -> tuple[dict[str, Any], str | None, dict[str, bytes]]:
        """The sweep's file, and the cell's run as the driver holds it (id and files; none yet: None, {})."""
        cell = cell_in(self.root, self.sweep_file["id"], job)
        if cell.run is None:
            return self.sweep_file, None, {}
        return self.sweep_file, cell.run.id, run_files(cell.run.path, latest_only=True)


def cell_task(job: Job, runs_dir: str, sweep_id: str, threads: int, collector: Any, ship: bool) -> dict[str, Any]:
    """One cell on a Ray worker: find its run (resume it) or start it; ship it back if ``ship``."""
    import ray

    node = socket.gethostname()
    attempt = ray.get(collector.start.remote(job.label))
    if attempt is None:  # the sweep was stopped before this cell started
        return {"node": node, "attempt": 0, "resumed": False, "code": 130, "run": None, "error": None}
    local = Path(tempfile.mkdtemp(prefix="vmap-cell-")) if ship else None
    try:
        root = local if local is not None else Path(runs_dir)
        if local is not None:
            sweep_file, run_id, files = ray.get(collector.fetch.remote(job))
            (local / "sweeps").mkdir()
            atomic_write_json(local / "sweeps" / f"{sweep_id}.json", sweep_file)
            if run_id is not None:
                write_files(local / run_id, files)
        cell = cell_in(root, sweep_id, job)
        if attempt > 1 and cell.run is not None and cell.run.status == "running":
            # Ray retries a task only when its worker died, and the run died with it (PDEATHSIG)
            Registry(root, create=True, index=False).update(cell.run.id, status="failed")
            cell = cell_in(root, sweep_id, job)
        todo = cell.to_run()
        base = {"node": node, "attempt": attempt, "resumed": cell.run is not None and todo is not None}
        if todo is None:
            return {**base, "code": 0, "run": cell.run.id if cell.run else None, "error": None}
        command = [sys.executable, "-m", "vmap_cli", "train", *todo.args]
        command += ["--runs-dir", str(root), "--sweep", sweep_id, "--quiet", "--no-index"]
        env = {**os.environ, "VMAP_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
        err_file = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: a chatty run never blocks on it
        proc = subprocess.Popen(
            command, env=env, stdout=subprocess.DEVNULL, stderr=err_file, preexec_fn=prepare_run_process
        )
        shipper = Shipper(root, sweep_id, job, collector) if ship else None
        try:
            watch(proc, collector, shipper)
        finally:
            if proc.poll() is None:  # the watch failed (the driver is gone): the run still stops with a checkpoint
                proc.send_signal(signal.SIGINT)
                proc.wait()
        err_file.seek(0)
        err = err_file.read()
        err_file.close()
        after = cell_in(root, sweep_id, job)
        run = after.run.id if after.run else None
        if shipper:
            shipper.ship(final=True)
        last = err.strip().splitlines()[-1] if proc.returncode and err.strip() else None
        return {**base, "code": proc.returncode, "run": run, "error": last}
    finally:
        if local is not None:
            shutil.rmtree(local, ignore_errors=True)


def watch(proc: subprocess.Popen, collector: Any, shipper: Shipper | None) -> None:
    """Until the cell's run ends: ship it whenever it saved a checkpoint, and stop it when the sweep stops.

    Stopped, the run gets SIGINT (a checkpoint of this moment, the record ``interrupted``, as
    Ctrl-C in its own terminal would) and is waited for, so the task ends only once the run has.
    """
    import ray

    shipped_at = time.monotonic()
    while proc.poll() is None:
        time.sleep(STOP_POLL_S)
        if ray.get(collector.is_stopping.remote()):
            proc.send_signal(signal.SIGINT)
            proc.wait()
            return
        if shipper is not None and time.monotonic() - shipped_at >= SHIP_EVERY_S:
            shipper.ship_if_checkpointed()
            shipped_at = time.monotonic()


class Shipper:
    """Sends a cell's run folder to the driver whenever its run.json registers a new checkpoint."""

    def __init__(self, root: Path, sweep_id: str, job: Job, collector: Any) -> None:
        self.root, self.sweep_id, self.job, self.collector = root, sweep_id, job, collector
        self.shipped: tuple[str, ...] = ()

    def _run(self) -> Path | None:
        cell = cell_in(self.root, self.sweep_id, self.job)
        return cell.run.path if cell.run else None

    def ship_if_checkpointed(self) -> None:
        folder = self._run()
        if folder is None:
            return
        names = tuple(sorted(p.name for p in (folder / "checkpoints").glob("step-*.pt")))
        if names != self.shipped:
            self.ship()

    def ship(self, final: bool = False) -> None:
        import ray

        folder = self._run()
        if folder is None:
            return
        self.shipped = tuple(sorted(p.name for p in (folder / "checkpoints").glob("step-*.pt")))
        ray.get(self.collector.store.remote(folder.name, run_files(folder, latest_only=not final)))


class RayBackend:
    """Cells as Ray tasks, ``cpus_per_run`` CPUs each, on the cluster at ``address`` (None: a local instance)."""

    def __init__(
        self, address: str | None, cpus_per_run: int, runs_dir: str, sweep_file: dict[str, Any], ship: bool
    ) -> None:
        self.address, self.cpus, self.ship = address, cpus_per_run, ship
        self.runs_dir, self.sweep_file = str(Path(runs_dir).absolute()), sweep_file
        self.outcomes: dict[str, dict[str, Any]] = {}
        """Each cell's last result: node, attempt, resumed, code, run, error."""

    def _stop(self, ray: Any, collector: Any, pending: dict[Any, Job], timeout: float = STOP_TIMEOUT_S) -> None:
        """Stop the cells still pending, each run with a checkpoint of this moment, before Ray shuts down.

        Ray's shutdown SIGKILLs whatever still runs, so every run must have stopped first. The
        collector is told (:meth:`RunCollector.stop`): each task, on any node, stops its run and,
        shipping, sends the stopped run back; a cell queued in Ray is cancelled and never starts.
        Then the tasks are waited for, until all have ended or ``timeout`` s have passed (a run
        stops at its next update).
        """
        started = set(ray.get(collector.stop.remote()))
        for ref, job in pending.items():
            if job.label not in started:
                ray.cancel(ref)
        left = list(pending)
        deadline = time.monotonic() + timeout
        while left and time.monotonic() < deadline:
            _, left = ray.wait(left, num_returns=len(left), timeout=STOP_POLL_S)

    def run(self, jobs: Sequence[Job], on_done: Callable[[Job, int], None]) -> list[int]:
        ray = import_ray()
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        started_here = not ray.is_initialized()
        if started_here:
            previous = signal.getsignal(signal.SIGTERM)
            ray.init(address=self.address, include_dashboard=False, log_to_driver=False, configure_logging=False)
            signal.signal(signal.SIGTERM, previous)  # Ray's own handler aborts: a scheduler's SIGTERM must checkpoint
        try:
            here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
            collector = (
                ray.remote(RunCollector)
                .options(num_cpus=0, scheduling_strategy=here)
                .remote(self.runs_dir, self.sweep_file)
            )
            task = ray.remote(cell_task).options(num_cpus=self.cpus, max_retries=MAX_RETRIES, retry_exceptions=False)
            sweep_id = self.sweep_file["id"]
            refs = {task.remote(job, self.runs_dir, sweep_id, self.cpus, collector, self.ship): job for job in jobs}
            codes = {}
            pending = list(refs)
            try:
                while pending:
                    # a timeout, so that Python runs the SIGINT/SIGTERM handler (a blocking wait never returns to it)
                    done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                    if not done:
                        continue
                    job = refs[done[0]]
                    try:
                        outcome = ray.get(done[0])
                    except ray.exceptions.RayError as exc:  # retries spent: the node kept dying
                        outcome = {"code": 1, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0]}"}
                    self.outcomes[job.label] = outcome
                    codes[job.label] = outcome["code"]
                    on_done(job, outcome["code"])
            except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (vmap sweep makes it one)
                self._stop(ray, collector, {ref: refs[ref] for ref in pending})
                raise
            return [codes[job.label] for job in jobs]
        finally:
            if started_here:
                ray.shutdown()
