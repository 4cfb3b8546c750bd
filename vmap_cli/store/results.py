"""Results that outlive the machine: a run's numbers, config and evaluations, as committed CSV files.

An exported results folder holds what a result needs and nothing more::

    DIR/runs.csv            one row a run (RUN_COLUMNS)
    DIR/evaluations.csv     one row a run's checkpoint: mean, stderr, each robot's mean, the episode totals
    DIR/configs/RUN.toml    the run's config: `vmap train --config` reproduces the run

A few hundred KB for a sweep, small enough to commit. Reports (:mod:`vmap_cli.analysis.report`) read
the same :class:`RunResult` from such a folder or from the registry (:func:`vmap_cli.analysis.export.result_of`),
so a report made from committed results alone equals the one made from the runs.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.atomic import atomic_write
from envs.validation import ConfigError
from vmap_cli.store.config import Config, read_toml, resolve
from vmap_cli.store.paths import check_out_folder, entry_kind
from vmap_cli.store.record import RegistryError, with_added_settings

RUN_COLUMNS = (
    "id",
    "preset",
    "algo",
    "comm_map",
    "error_rate",
    "seed",
    "status",
    "total_steps",
    "steps",
    "best_mean",
    "final_mean",
    "last_mean",
    "ceiling_mean",
    "random_mean",
    "agents",
    "wall_s",
    "commit",
    "dirty",
    "precision",
    "threads",
    "device",
    "mode",
    "sweep",
    "machine",
    "machine_source",
    "replay_of",
)
"""``machine``: the short ids of the machines that trained the run (:func:`vmap_cli.store.provenance.machine_id`);
``machine_source``: ``recorded`` (by the run itself) or ``inferred: WHY`` (a run older than the record of it);
``replay_of``: for a replay (``vmap eval --run``: a run's checkpoints evaluated again), the run it replays,
empty for a trained run."""
RUN_LAYOUTS = (RUN_COLUMNS[:-3], RUN_COLUMNS[:-1], RUN_COLUMNS)
"""The layouts runs.csv has had, each adding columns at the end (the machine's two, then ``replay_of``); a
folder exported before a column reads it empty."""
EVAL_COLUMNS = ("run_id", "step", "mean", "stderr", "episodes", "agent_means", "episode_rewards")
"""``agent_means`` and ``episode_rewards`` are space-separated numbers (robots in ``agents`` order). A replay
made before these were kept holds its mean and stderr alone: ``episodes`` and the two lists are empty."""


class ResultsError(RegistryError):
    """An exported results folder that is missing, damaged or inconsistent."""


@dataclass
class RunResult:
    """One run's result: what the exported row holds, its evaluations and its config."""

    row: dict[str, Any]
    config: Config
    evaluations: list[dict[str, Any]] = field(default_factory=list)

    @property
    def id(self) -> str:
        return str(self.row["id"])

    @property
    def steps(self) -> list[int]:
        return [int(e["step"]) for e in self.evaluations if e["mean"] is not None]

    @property
    def means(self) -> list[float]:
        return [float(e["mean"]) for e in self.evaluations if e["mean"] is not None]


# Writing --------------------------------------------------------------------------------------
def _csv_text(columns: tuple[str, ...], rows: list[dict[str, Any]]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})
    return out.getvalue()


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, list):
        return " ".join(repr(float(v)) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


OWN_ENTRIES = ("runs.csv", "evaluations.csv", "configs")
"""What ``vmap export`` writes in a results folder; it never touches anything else there."""
OWN_KINDS = {"runs.csv": "a file", "evaluations.csv": "a file", "configs": "a folder"}
"""What each of export's own entries is where export wrote it (anything else there, export did not write)."""
TEMP_PREFIX = "."
"""A file being written is ``.NAME.XXXX.tmp`` beside it (:func:`agents.checkpoint.atomic_write`); one a killed
export left behind is cleared by the next."""
TEMP_SUFFIX = ".tmp"


class ExportRefused(ResultsError):
    """A results folder export may not write into (it holds other things, or is not a folder)."""


def _is_temporary(path: Path) -> bool:
    """By name alone: another export's file may be renamed into place while the folder is looked at."""
    return path.name.startswith(TEMP_PREFIX) and path.name.endswith(TEMP_SUFFIX)


def misplaced_entries(out: Path) -> list[str]:
    """Export's own names in ``out`` that hold something export does not write there (runs.csv a folder,
    configs a symbolic link, configs/RUN.toml a FIFO): export would replace, or fail on, what it did not write."""
    found = []
    for name, kind in OWN_KINDS.items():
        if (there := entry_kind(out / name)) not in (None, kind):
            found.append(f"{name} is {there}, not {kind}")
    if entry_kind(out / "configs") == "a folder":
        for entry in (out / "configs").iterdir():
            if entry.suffix == ".toml" and not _is_temporary(entry) and (there := entry_kind(entry)) != "a file":
                found.append(f"configs/{entry.name} is {there}, not a file")
    return sorted(found)


def foreign_entries(out: Path) -> list[str]:
    """What ``out`` holds that export did not write (a folder of other results, a README, ...).

    Safe to call while another export writes there: its temporary files are told by name, and a
    folder that appears between two looks is seen once (one ``stat``)."""
    if not out.is_dir():
        return []
    found = [p.name for p in out.iterdir() if p.name not in OWN_ENTRIES and not _is_temporary(p)]
    configs = out / "configs"
    if entry_kind(configs) != "a folder":  # none yet, or misplaced (see misplaced_entries)
        return sorted(found)
    for entry in configs.iterdir():
        if entry.suffix != ".toml" and not _is_temporary(entry):
            found.append(f"configs/{entry.name}")
    return sorted(found)


@contextmanager
def folder_lock(folder: Path, exclusive: bool) -> Iterator[None]:
    """An advisory lock on the folder itself (``flock`` on its descriptor; no lock file is left in it).

    Exports take it exclusive, so two exports into one folder run one after the other and the
    second merges the first's runs; readers take it shared, so they never see runs.csv of one
    export beside evaluations.csv of another. Where ``flock`` does not exist, nothing is locked.
    """
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # releases the lock


def _replace(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all (:func:`agents.checkpoint.atomic_write`: a temporary file, then a rename)."""
    atomic_write(path, lambda stream: stream.write(text.encode()))


def _clear_leftovers(out: Path) -> None:
    """Temporary files a killed export left (only export's own: their prefix is its own)."""
    for folder in (out, out / "configs"):
        if folder.is_dir():
            for leftover in folder.glob(f"{TEMP_PREFIX}*{TEMP_SUFFIX}"):
                if leftover.is_file():
                    leftover.unlink(missing_ok=True)


def check_export_folder(out: Path, force: bool) -> None:
    """Refuse ``out`` where export may not write: no folder can be there (a file, a link to nothing, a path
    under a file), export's own names hold something else (runs.csv a folder), or, unless ``force``, the
    folder holds what export did not write."""
    try:
        check_out_folder("--out", out)
    except ConfigError as exc:  # a file, a link to nothing, a path under a file: a folder export may not write
        raise ExportRefused(str(exc)) from None
    if misplaced := misplaced_entries(out) if out.is_dir() else []:
        raise ExportRefused(
            f"invalid --out {str(out)!r}: its {'; '.join(misplaced[:3])}, which export did not write "
            "(move it away, or give another folder)"
        )
    foreign = foreign_entries(out)
    if foreign and not force:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ExportRefused(
            f"invalid --out {str(out)!r}: it holds {shown}, which export did not write "
            "(give a new or empty folder, or --force to add runs.csv, evaluations.csv and configs/ beside them)"
        )


def write_results(out: Path, results: list[RunResult], force: bool = False) -> tuple[int, int]:
    """Add these runs to the results folder ``out`` (made if missing); returns (runs added, runs replaced).

    Export adds or replaces its own files only (:data:`OWN_ENTRIES`), each written whole and
    renamed into place, configs first and runs.csv last; it never removes anything. A folder
    that holds anything else is refused unless ``force`` (then the rest is left as it is).
    Exports into one folder take its lock in turn, so each merges what the others wrote.
    """
    check_export_folder(out, force)
    made = next((p for p in [*reversed(out.absolute().parents), out.absolute()] if not p.exists()), None)
    out.mkdir(parents=True, exist_ok=True)
    try:
        with folder_lock(out, exclusive=True):
            check_export_folder(out, force)  # again under the lock: what another process wrote meanwhile
            _clear_leftovers(out)
            earlier = _read_unlocked(out) if (out / "runs.csv").exists() else []
            new_ids = {r.id for r in results}
            replaced = sum(r.id in new_ids for r in earlier)
            every = sorted([r for r in earlier if r.id not in new_ids] + results, key=lambda r: r.id)
            (out / "configs").mkdir(exist_ok=True)
            for r in results:
                _replace(out / "configs" / f"{r.id}.toml", r.config.to_toml())
            rows = [{"run_id": r.id, **e} for r in every for e in r.evaluations]
            _replace(out / "evaluations.csv", _csv_text(EVAL_COLUMNS, rows))
            _replace(out / "runs.csv", _csv_text(RUN_COLUMNS, [r.row for r in every]))
    except BaseException:
        if made is not None:
            _remove_empty_folders(made)  # nothing written: no empty folder left either
        raise
    return len(results) - replaced, replaced


def _remove_empty_folders(top: Path) -> None:
    """Remove ``top`` and its subfolders, bottom up, as long as they hold no file."""
    for folder in sorted((p for p in top.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()
    if top.is_dir() and not any(top.iterdir()):
        top.rmdir()


# Reading --------------------------------------------------------------------------------------
INT_COLUMNS = {"seed", "total_steps", "steps", "threads"}
FLOAT_COLUMNS = {"error_rate", "best_mean", "final_mean", "last_mean", "ceiling_mean", "random_mean", "wall_s"}


def _value(column: str, text: str) -> Any:
    if text == "":
        return None
    if column in INT_COLUMNS:
        return int(text)
    if column in FLOAT_COLUMNS:
        return float(text)
    if column == "dirty":
        return text == "True"
    return text


def _numbers(text: str) -> list[float]:
    return [float(v) for v in text.split()] if text else []


def read_results(folder: Path) -> list[RunResult]:
    """The runs of an exported results folder; a damaged file is a :class:`ResultsError` naming it.

    Read under the folder's shared lock: an export writing into it meanwhile is seen whole or not at all.
    """
    if not folder.is_dir():
        raise ResultsError(f"not a results folder: {folder} is missing (vmap export writes it)")
    with folder_lock(folder, exclusive=False):
        return _read_unlocked(folder)


MAX_SHOWN = 200
"""Characters of a damaged file's content that an error line quotes at most."""
MEAN_TOLERANCE = 1e-6
"""How far an evaluation's mean may be from its episodes' mean (the CSV holds both, printed to 17 digits)."""


def _evaluation_problem(entry: dict[str, Any], run: dict[str, Any] | None, earlier: list[dict[str, Any]]) -> str | None:
    """What is wrong with one row of evaluations.csv (None: nothing), given its run's row and its earlier rows.

    A damaged file must not move a result silently: a duplicate step, a step the run never
    reached, a non-finite mean, or a mean or episode count its own episodes contradict.
    """
    if run is None:
        return "not in runs.csv"
    step, rewards = entry["step"], entry["episode_rewards"]
    if step < 0 or (run.get("steps") is not None and step > run["steps"]):
        return f"step {step:,} is outside the run's 0-{run['steps']:,} steps"
    if any(e["step"] == step for e in earlier):
        return f"step {step:,} appears twice"
    values = [v for v in (entry["mean"], entry["stderr"], *rewards, *entry["agent_means"]) if v is not None]
    if not all(math.isfinite(v) for v in values):
        return f"step {step:,} holds a number that is not finite"
    if entry["episodes"] is None and rewards:
        return f"step {step:,}: no episode count beside {len(rewards)} episode totals"
    if entry["episodes"] is not None and entry["episodes"] != len(rewards):
        return f"step {step:,}: episodes {entry['episodes']} but {len(rewards)} episode totals"
    if rewards and entry["mean"] is not None:
        if abs(entry["mean"] - sum(rewards) / len(rewards)) > MEAN_TOLERANCE * max(1.0, abs(entry["mean"])):
            return f"step {step:,}: mean {entry['mean']!r} is not the mean of its episode totals"
    return None


def shown_columns(names: list[str] | None) -> str:
    """A CSV header as an error shows it: the header of a file of zeros or of one huge line is cut short."""
    text = repr(names)
    return text if len(text) <= MAX_SHOWN else f"{text[:MAX_SHOWN]}... ({len(names or ())} columns)"


def _read_unlocked(folder: Path) -> list[RunResult]:
    runs_csv, evals_csv = folder / "runs.csv", folder / "evaluations.csv"
    for path in (runs_csv, evals_csv):
        if not path.is_file():
            kind = entry_kind(path)
            if kind is None:
                raise ResultsError(f"not a results folder: {path} is missing (vmap export writes it)")
            what = "a symbolic link to no file" if kind == "a symbolic link" else f"{kind}, not a file"
            raise ResultsError(f"damaged results folder {folder}: {path.name} is {what}")
    try:
        with open(runs_csv, newline="") as stream:
            reader = csv.DictReader(stream)
            columns = tuple(reader.fieldnames or ())
            if columns not in RUN_LAYOUTS:
                raise ResultsError(f"{runs_csv}: unexpected columns {shown_columns(reader.fieldnames)}")
            rows = [{**dict.fromkeys(RUN_COLUMNS), **{k: _value(k, v) for k, v in row.items()}} for row in reader]
        runs_by_id = {row["id"]: row for row in rows}
        if len(runs_by_id) < len(rows):
            twice = sorted({r["id"] for r in rows if sum(o["id"] == r["id"] for o in rows) > 1})
            raise ResultsError(f"{runs_csv}: run {twice[0]} has more than one row")
        with open(evals_csv, newline="") as stream:
            reader = csv.DictReader(stream)
            if tuple(reader.fieldnames or ()) != EVAL_COLUMNS:
                raise ResultsError(f"{evals_csv}: unexpected columns {shown_columns(reader.fieldnames)}")
            evaluations: dict[str, list[dict[str, Any]]] = {}
            for e in reader:
                entry = {
                    "step": int(e["step"]),
                    "mean": float(e["mean"]) if e["mean"] else None,
                    "stderr": float(e["stderr"]) if e["stderr"] else None,
                    "episodes": int(e["episodes"]) if e["episodes"] else None,
                    "agent_means": _numbers(e["agent_means"]),
                    "episode_rewards": _numbers(e["episode_rewards"]),
                }
                evaluations.setdefault(e["run_id"], []).append(entry)
                problem = _evaluation_problem(entry, runs_by_id.get(e["run_id"]), evaluations[e["run_id"]][:-1])
                if problem:
                    raise ResultsError(f"{evals_csv}, line {reader.line_num}: run {e['run_id']}: {problem}")
    except (ValueError, KeyError, TypeError, csv.Error) as exc:  # csv.Error: a field over the csv module's limit
        raise ResultsError(f"damaged results folder {folder}: {str(exc)[:MAX_SHOWN]}") from None
    results = []
    for row in rows:
        config_path = folder / "configs" / f"{row['id']}.toml"
        if not config_path.is_file():
            raise ResultsError(f"damaged results folder {folder}: no {config_path.name} in configs/")
        config = resolve(with_added_settings(read_toml(config_path)))  # a recorded config: old ones lack new keys
        results.append(RunResult(row, config, sorted(evaluations.get(row["id"], []), key=lambda e: e["step"])))
    return results
