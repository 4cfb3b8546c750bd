"""The sweep service: a named sweep continued or made, its cells read, the ones left run here or on Ray.

What ``vmap sweep`` does, with no click: a notebook or a scheduler script can drive a sweep
with :func:`drive` and an array task run its cell with :func:`run_cell_alone`. Every
interruption (Ctrl-C, or SIGTERM, which the command line turns into one) reaches the backend
as a KeyboardInterrupt: it stops every run with a checkpoint, then lets it propagate.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from envs.validation import fail
from vmap_cli.store.config import resolve
from vmap_cli.store.config_args import to_args
from vmap_cli.store.record import RegistryError
from vmap_cli.store.registry import Registry
from vmap_cli.store.results import RunResult
from vmap_cli.store.sweep_files import recorded_folder
from vmap_cli.sweep.grid import Job, SweepCell, SweepConfig, read_exported, with_sweep_defaults
from vmap_cli.sweep.local_backend import Backend, LocalBackend
from vmap_cli.sweep.progress import SweepProgress
from vmap_cli.sweep.ray_backend import RayBackend


def continued(
    cfg: SweepConfig, recorded: dict[str, Any], given: dict[str, dict[str, Any]], typed: frozenset[str]
) -> tuple[SweepConfig, dict[str, dict[str, Any]], list[str]]:
    """A continued sweep's grid (the recorded one grown by what is given), its settings, and what the command left out.

    A continued sweep only adds cells: axes the command does not name keep their recorded
    values, and the training settings must be the recorded ones (:func:`same_settings`).
    ``typed`` names the grid options given on the command line (``seeds``, ``first_seed``), which
    a default of the same value is not.
    """
    train_values = same_settings(cfg.name, recorded, given)
    return cfg.grown(recorded, "first_seed" in typed), train_values, cfg.kept_beyond(recorded, "seeds" in typed)


def same_settings(name: str, recorded: dict[str, Any], given: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The training settings of a continued sweep: the recorded ones; other ones given are refused.

    Given options that only repeat what the sweep's runs do anyway (``--pipeline off``, a sweep default)
    are the same settings.
    """
    mine = json.loads(json.dumps({s: v for s, v in given.items() if v}))  # as the sweep file holds them: lists
    if mine and with_sweep_defaults(mine) != with_sweep_defaults(recorded.get("train", {})):
        was = " ".join(to_args(recorded.get("train", {}))) or "no option"
        fail("--name", name, f"this sweep was made with {was}: continue it with those, or name a new sweep")
    return recorded.get("train", {})


def remembered_exported(recorded: dict[str, Any], given: Sequence[str]) -> tuple[list[RunResult], list[str]]:
    """The runs of the exported folders a continued sweep was given before and ``given`` does not name, and
    the remembered folders that are gone (their runs are nowhere this machine can see: their cells are missing).

    A damaged folder is a ResultsError, as a given one is.
    """
    named = set(map(recorded_folder, given))
    remembered = [folder for folder in recorded.get("exported", []) if folder not in named]
    present = [folder for folder in remembered if Path(folder).is_dir()]
    return read_exported(present), [folder for folder in remembered if folder not in present]


def create_or_join(registry: Registry, spec: dict[str, Any], name: str | None) -> str:
    """A new sweep, or (array tasks starting together) the one another task made a moment ago."""
    try:
        return registry.create_sweep(spec, name=name)
    except RegistryError:
        if name is not None and registry.is_sweep(name) and registry.get_sweep(name)["spec"] == spec:
            return name
        raise


def jobs_left(cells: Sequence[SweepCell]) -> list[Job]:
    """The jobs that complete the sweep: missing cells started, stopped ones resumed, finished ones kept."""
    return [job for job in (cell.to_run() for cell in cells) if job is not None]


def make_backend(cfg: SweepConfig, registry: Registry, runs_dir: str, sweep_id: str) -> Backend:
    if cfg.backend == "ray":
        ship = cfg.storage == "ship"
        return RayBackend(cfg.address, cfg.cpus_per_run, runs_dir, registry.get_sweep(sweep_id), ship)
    return LocalBackend(cfg.workers, runs_dir, sweep_id)


def drive(
    cfg: SweepConfig,
    registry: Registry,
    runs_dir: str,
    sweep_id: str,
    cells: Sequence[SweepCell],
    train_values: dict[str, dict[str, Any]],
    on_done: Callable[[Job, int], None],
    live: bool,
) -> tuple[list[int], Backend]:
    """Run the cells left, ``cfg.workers`` at a time (the live table on stderr where ``live``); their exit codes.

    The caller holds the sweep's claim. Runs made by workers that write no index are indexed
    before this returns.
    """
    total_steps = resolve(cli_values=train_values).learner.total_steps
    backend = make_backend(cfg, registry, runs_dir, sweep_id)
    exported = {cell.job.key: cell.exported for cell in cells if cell.exported is not None}
    with SweepProgress(runs_dir, sweep_id, [c.job for c in cells], total_steps, enabled=live, exported=exported):
        codes = backend.run(jobs_left(cells), on_done)
    registry.reconcile()
    return codes, backend


def run_cell_alone(job: Job, runs_dir: str, sweep_id: str) -> int:
    """An array task: ``job`` started or resumed on this node, writing no SQLite index; its exit code."""
    (code,) = LocalBackend(1, runs_dir, sweep_id, extra=("--no-index",)).run([job], lambda job, code: None)
    return code
