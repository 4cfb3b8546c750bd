"""A sweep's grid: ``--er 0.02..0.05 --algo a3c,vma3c ...`` as jobs, and each job's cell and state.

A sweep is a list of :class:`Job` (one ``vmap train`` command line each, every other training
setting passed through); a :class:`SweepCell` is a job with the run that does it (or the
exported run that did it). The backends that run jobs are :mod:`vmap_cli.sweep.local_backend`
and :mod:`vmap_cli.sweep.ray_backend`.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal, DecimalException
from pathlib import Path
from typing import Any

from agents.config import SEED_LIMIT
from envs.config import PRESETS, check_error_rate
from envs.validation import check_number, check_types, fail
from vmap_cli.experiment.budget import check_run
from vmap_cli.store.config import ALGOS, Config, resolve
from vmap_cli.store.config_args import to_args
from vmap_cli.store.record import RunRow
from vmap_cli.store.results import RunResult, read_results
from vmap_cli.store.sweep_files import check_sweep_name

BACKENDS = ("local", "ray")
STORAGES = ("shared", "ship")
MAX_RUNS = 1_000
"""The largest grid a sweep starts: above it, a typo (``--step 1e-5``) rather than a plan."""


def parse_float_list(text: str, step: float | None, name: str = "--er") -> list[float]:
    """``a..b`` (with ``step``, default 0.01), ``a,b,c`` or a single value, as floats (at most MAX_RUNS).

    Sorted and each once, as a continued sweep's grid is (:meth:`SweepConfig.grown`): the cells,
    and so an array task's ``--index``, are the same for the command that made the sweep and
    every later one.
    """
    if step is not None:
        check_number("--step", step, low=0, low_open=True)
        if ".." not in text:
            fail("--step", step, f"goes with a range (--er A..B), not with --er {text}")
    try:
        if ".." in text:
            start_text, end_text = text.split("..", 1)
            start, end = finite(Decimal(start_text), name, text), finite(Decimal(end_text), name, text)
            inc = Decimal(str(step if step is not None else 0.01))
            if start > end:
                fail(name, text, "a range must go up (start <= end), e.g. 0.02..0.05")
            count = int((end - start) / inc + Decimal("1e-9")) + 1
            if count > MAX_RUNS:
                fail(name, text, f"{count:,} values with --step {inc}: a sweep holds at most {MAX_RUNS:,} runs")
            return [float(start + i * inc) for i in range(count)]
        values = [float(finite(Decimal(v), name, text)) for v in text.split(",") if v.strip()]
    except DecimalException:  # not a number, or one too large to step through
        fail(name, text, "expected a number, a list (0.01,0.03) or a range (0.02..0.05)")
    if not values:
        fail(name, text, "give at least one value, e.g. 0.01 or 0.01,0.03")
    return sorted(set(values))


def finite(value: Decimal, name: str, text: str) -> Decimal:
    """``value``, unless it is infinite or NaN (which Decimal parses, and no grid can step through)."""
    if not value.is_finite():
        fail(name, text, "expected finite numbers, e.g. 0.01,0.03 or 0.02..0.05")
    return value


def parse_choice_list(text: str, allowed: Sequence[str], name: str) -> list[str]:
    """The names of ``text`` in its order, each once (``a3c,a3c`` is one algo, not two cells a seed)."""
    values = list(dict.fromkeys(v.strip() for v in text.split(",") if v.strip()))
    for v in values:
        if v not in allowed:
            fail(name, v, f"allowed: {', '.join(allowed)}")
    if not values:
        fail(name, text, f"give at least one of {', '.join(allowed)}")
    return values


@dataclass(frozen=True)
class SweepConfig:
    """The grid of a sweep and how it runs; every other training setting is passed to each run."""

    er: str | None = None
    """Error rates: a range 0.02..0.05, a list 0.01,0.03 or one value (a named sweep's, when not given)."""
    step: float | None = None
    """Step of an --er range [0.01 when not given]."""
    algo: str | None = None
    """Algorithms, comma-separated [a3c,vma3c, or a named sweep's, when not given]."""
    preset: str | None = None
    """Presets, comma-separated [two-agent, or a named sweep's, when not given]."""
    seeds: int = 1
    """Seeds per combination: 1..N, or from --first-seed on."""
    first_seed: int = 1
    """The first of the seeds (--first-seed 101 --seeds 3: 101..103), e.g. to tune apart from the reported seeds."""
    workers: int = 1
    """Runs in parallel."""
    backend: str = dataclasses.field(default="local", metadata={"choices": BACKENDS})
    """Where runs execute: local subprocesses, or Ray tasks (pip install -e '.[ray]')."""
    address: str | None = None
    """Ray: the cluster (auto, HOST:PORT or ray://HOST:PORT); not given: a local Ray instance."""
    cpus_per_run: int = 1
    """Ray: CPUs (and torch threads) each run takes."""
    storage: str = dataclasses.field(default="shared", metadata={"choices": STORAGES})
    """Ray: 'shared' (every node sees --runs-dir) or 'ship' (runs train on the node's disk and are sent back)."""
    name: str | None = None
    """Name of the sweep: the same command again continues it (finished cells kept, stopped ones resumed)."""

    def __post_init__(self) -> None:
        check_types(self)
        if self.backend != "ray":
            for flag, value, default in (
                ("--address", self.address, None),
                ("--cpus-per-run", self.cpus_per_run, 1),
                ("--storage", self.storage, "shared"),
            ):
                if value != default:
                    fail(flag, value, "goes with --backend ray")
        if self.name is not None:
            check_sweep_name(self.name)  # before the runs dir is made
        if self.er is None and self.name is None:
            fail("--er", None, "give the error rates (e.g. --er 0.01..0.05), or --name of a sweep to continue")
        for name in ("seeds", "workers", "cpus_per_run"):
            if getattr(self, name) < 1:
                fail(f"--{name}", getattr(self, name), "must be >= 1")
        if not 0 <= self.first_seed <= SEED_LIMIT - self.seeds:
            fail("--first-seed", self.first_seed, f"with --seeds {self.seeds}, must be in 0..{SEED_LIMIT - self.seeds}")
        for er in self.error_rates:
            check_error_rate("--er value", er)
        if self.size > MAX_RUNS:
            fail("--seeds", self.seeds, f"the grid has {self.size:,} runs: a sweep holds at most {MAX_RUNS:,}")

    @property
    def error_rates(self) -> list[float]:
        return parse_float_list(self.er, self.step) if self.er is not None else []

    @property
    def algos(self) -> list[str]:
        return parse_choice_list(self.algo or "a3c,vma3c", tuple(ALGOS), "--algo")

    @property
    def presets(self) -> list[str]:
        return parse_choice_list(self.preset or "two-agent", tuple(PRESETS), "--preset")

    @property
    def seed_list(self) -> list[int]:
        """The seeds of every combination, in the order they run."""
        return list(range(self.first_seed, self.first_seed + self.seeds))

    @property
    def size(self) -> int:
        return len(self.presets) * len(self.algos) * len(self.error_rates) * self.seeds

    def spec(self, train_values: dict[str, dict[str, Any]]) -> dict[str, Any]:
        """What the sweep file records: the grid and the settings passed to every run."""
        grid: dict[str, Any] = {"er": self.error_rates, "algo": self.algos, "preset": self.presets, "seeds": self.seeds}
        if self.first_seed != 1:  # a sweep from seed 1 records what it did before --first-seed existed
            grid["first_seed"] = self.first_seed
        return {**grid, "train": {s: v for s, v in train_values.items() if v}}

    def kept_beyond(self, recorded: dict[str, Any], seeds_given: bool) -> list[str]:
        """The recorded cells this grid leaves out: a continued sweep keeps them, so the user is told.

        ``--seeds 2`` on a sweep of 3 seeds, or ``--er 0.02`` on one of 0.01..0.05, would otherwise
        silently show and run the whole recorded grid.
        """
        kept = []
        if self.er is not None and (ers := sorted(set(recorded["er"]) - set(self.error_rates))):
            kept.append("ER " + ", ".join(f"{er:g}" for er in ers))
        for axis, given, listed in (("algo", self.algo, self.algos), ("preset", self.preset, self.presets)):
            if given and (names := [n for n in recorded[axis] if n not in listed]):
                kept.append(f"{axis} " + ",".join(names))
        if seeds_given and self.seeds < (count := int(recorded["seeds"])):
            first = recorded_first_seed(recorded)
            start, last = first + self.seeds, first + count - 1
            kept.append(f"seed {last}" if start == last else f"seeds {start}..{last}")
        return kept

    def grown(self, recorded: dict[str, Any], first_seed_given: bool) -> SweepConfig:
        """This grid joined with a recorded sweep's: a continued sweep only ever adds cells.

        ``first_seed_given`` tells ``--first-seed 1`` typed from the default: both read 1, and only
        the typed one, on a sweep recorded at another first seed, is refused.
        """
        ers = sorted({*recorded["er"], *self.error_rates})
        given_algos = self.algos if self.algo else []  # not given: the recorded ones, not the defaults
        given_presets = self.presets if self.preset else []
        algos = [*recorded["algo"], *(a for a in given_algos if a not in recorded["algo"])]
        presets = [*recorded["preset"], *(p for p in given_presets if p not in recorded["preset"])]
        seeds = max(int(recorded["seeds"]), self.seeds)
        first = recorded_first_seed(recorded)
        if first_seed_given and self.first_seed != first:
            why = f"sweep {self.name} starts at seed {first}: a new --name makes another"
            fail("--first-seed", self.first_seed, why)
        er = ",".join(repr(e) for e in ers)
        return dataclasses.replace(
            self, er=er, step=None, algo=",".join(algos), preset=",".join(presets), seeds=seeds, first_seed=first
        )


def recorded_first_seed(recorded: dict[str, Any]) -> int:
    """A sweep file's first seed (1 where it names none: every sweep made before --first-seed)."""
    return int(recorded.get("first_seed", 1))


@dataclass(frozen=True)
class Job:
    """One run of a sweep: its settings and the ``vmap train`` arguments that make it."""

    preset: str
    algo: str
    error_rate: float
    seed: int
    args: tuple[str, ...]
    config: Config | None = dataclasses.field(default=None, compare=False)
    """The run's whole config (what an exported run must equal to count for this cell)."""

    @property
    def label(self) -> str:
        return f"{self.preset} {self.algo} er={self.error_rate:g} seed={self.seed}"

    @property
    def key(self) -> tuple[str, str, float, int]:
        return cell_key(self.preset, self.algo, self.error_rate, self.seed)


def cell_key(preset: str, algo: str, error_rate: float, seed: int) -> tuple[str, str, float, int]:
    """What names a cell of a grid; the error rate rounded, since 0.01 * 3 is not 0.03."""
    return preset, algo, round(float(error_rate), 9), int(seed)


CELL_STATES = ("finished", "exported", "running", "interrupted", "failed", "missing")


@dataclass(frozen=True)
class SweepCell:
    """A cell of a sweep and its state: its best run (finished first, then the latest), or none yet.

    ``exported``: the id of a finished run with this cell's settings in an exported results
    folder (``vmap sweep --exported DIR``): the cell is done though its run folder is gone.
    """

    job: Job
    run: RunRow | None
    exported: str | None = None

    @property
    def state(self) -> str:
        if self.run is not None and self.run.status in ("finished", "running"):
            return self.run.status
        if self.exported is not None:
            return "exported"
        return self.run.status if self.run is not None else "missing"

    def to_run(self) -> Job | None:
        """The job that completes this cell: none when finished, exported or running elsewhere; a resume when
        stopped."""
        if self.state in ("finished", "exported", "running"):
            return None
        if self.run is not None:  # interrupted, or failed (killed): continue from its last checkpoint
            return dataclasses.replace(self.job, args=("--resume", self.run.id))
        return self.job


def cells_of(jobs: Sequence[Job], rows: Sequence[RunRow]) -> list[SweepCell]:
    """Each job with the sweep's run for it: a finished one if any, else the most recent."""
    runs: dict[tuple[str, str, float, int], list[RunRow]] = {}
    for row in rows:
        runs.setdefault(cell_key(row.preset, row.algo, row.error_rate, row.seed), []).append(row)
    cells = []
    for job in jobs:
        mine = sorted(runs.get(job.key, []), key=lambda r: (r.status == "finished", r.created))
        cells.append(SweepCell(job, mine[-1] if mine else None))
    return cells


NOT_PART_OF_A_RESULT = (("run", "keep_checkpoints"), ("run", "frames_every"), ("learner", "threads"))
"""Settings an exported run may differ in and still be a cell's result: what is kept on disk, the machine's share."""


def _comparable(config: Config) -> str:
    data = config.for_this_machine().to_dict()
    for section, key in NOT_PART_OF_A_RESULT:
        data[section].pop(key)
    return json.dumps(data, sort_keys=True)


def read_exported(folders: Sequence[str]) -> list[RunResult]:
    """The runs of exported results folders (``vmap sweep --exported``); a damaged one is a ResultsError."""
    return [result for folder in folders for result in read_results(Path(folder))]


def with_exported(cells: Sequence[SweepCell], exported: Sequence[RunResult]) -> list[SweepCell]:
    """The cells with, where an exported finished run has exactly a cell's settings, that run as its result.

    For a sweep continued where its run folders are gone (a new machine, a cluster's scratch):
    what was exported counts, and only the rest runs again. A replay (``vmap eval --run``) never
    counts: it holds its run's last checkpoints alone.
    """
    finished: dict[str, str] = {}
    for result in exported:
        if result.row["status"] == "finished" and result.row.get("replay_of") is None:
            finished.setdefault(_comparable(result.config), result.id)
    out = []
    for cell in cells:
        # nothing exported: no config resolved for this machine (which loads torch: a --status stays light)
        found = finished.get(_comparable(cell.job.config)) if finished and cell.job.config is not None else None
        out.append(dataclasses.replace(cell, exported=found))
    return out


GRID_AXES = (("run", "preset"), ("run", "algo"), ("game", "error_rate"), ("learner", "seed"))
"""The training settings a sweep's grid sets; the sweep takes every other one as an option."""


SWEEP_TRAIN_DEFAULTS = {"learner": {"pipeline": "off"}}
"""What a sweep's runs do unless the sweep is given the option: they play then learn. ``auto`` would
pipeline a run with two threads and not one with one, so the seeds of one cell could run two
algorithms when a sweep continues on another machine or with other --workers; and a sweep's runs
mostly get one core each, where pipelining gains nothing."""


def with_sweep_defaults(train_values: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """A sweep's training options with :data:`SWEEP_TRAIN_DEFAULTS` filled in where not given."""
    return {
        section: {**SWEEP_TRAIN_DEFAULTS.get(section, {}), **train_values.get(section, {})}
        for section in dict.fromkeys([*train_values, *SWEEP_TRAIN_DEFAULTS])  # in order: commands stay the same
    }


def expand(cfg: SweepConfig, train_values: dict[str, dict[str, Any]], memory: bool = True) -> list[Job]:
    """Every cell of the grid as ``vmap train`` arguments, each cell's config validated now, before any run.

    ``memory``: check each cell against this machine's memory too (which loads torch to count the network);
    a sweep's ``--status`` shows cells without running any, so it leaves that out."""
    train_values = with_sweep_defaults(train_values)
    extra = tuple(to_args(train_values))
    jobs = []
    # Seed-major: a sweep stopped half-way has the first seeds of every cell, not every seed of a few.
    for seed, preset, algo, er in itertools.product(cfg.seed_list, cfg.presets, cfg.algos, cfg.error_rates):
        cell = {"run": {"preset": preset, "algo": algo}, "game": {"error_rate": er}, "learner": {"seed": seed}}
        config = resolve(
            cli_values={s: {**train_values.get(s, {}), **cell.get(s, {})} for s in ("run", "game", "learner")}
        )
        if memory:
            check_run(config, copies=min(cfg.workers, cfg.size))
        args = ("--preset", preset, "--algo", algo, "--error-rate", repr(er), "--seed", str(seed), *extra)
        jobs.append(Job(preset, algo, er, seed, args, config))
    return jobs
