"""True A3C (Mnih et al. 2016): actor-learner processes updating a shared model without locks.

The model's parameters and the RMSProp statistics live in shared memory. Each worker
process copies the shared weights into its own model, plays T_max steps of its own games,
runs the same update step as the sync runner (``ActorLearner.update``), and applies its
gradients to the shared parameters with no lock (Hogwild). The order in
which workers interleave depends on the OS scheduler: async runs are NOT reproducible,
by nature, even with a fixed seed.

Workers are started once (``spawn``, one torch thread each) and wait for work: the
parent raises a shared target step, workers update until the shared step count reaches
it, and the parent then checkpoints the shared model while they wait.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import signal
import time
from typing import Any

import torch
import torch.multiprocessing as tmp

from agents.checkpoint import require_full
from agents.config import LearnerConfig
from agents.learner import ActorLearner, make_optimizer
from agents.network import make_model
from agents.optim import RMSpropTF
from agents.trainer import StopCheck, UpdateHook, trainer_state
from envs.config import GameConfig

_POLL_SECONDS = 0.005
_DRAIN_SECONDS = 10.0
"""The longest wait for finished updates' metrics (a worker that died after its update sends none)."""


def share_optimizer_state(optimizer: torch.optim.Optimizer) -> None:
    """Create RMSProp's per-parameter state now, in shared memory, so every worker updates it."""
    for group in optimizer.param_groups:
        for p in group["params"]:
            if isinstance(optimizer, RMSpropTF):
                state = optimizer.init_state(p)  # its mean square starts at 1
            else:
                state = optimizer.state[p]
                if not state:
                    state["step"] = torch.zeros(())
                    state["square_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            for value in state.values():
                value.share_memory_()


def worker_games(num_envs: int, workers: int) -> list[int]:
    """Games per worker: ``num_envs`` shared out, the first workers taking one more if it does not divide."""
    return [num_envs // workers + (1 if rank < num_envs % workers else 0) for rank in range(workers)]


def _worker(
    rank: int,
    game: GameConfig,
    cfg: LearnerConfig,
    model: torch.nn.Module,
    optimizer: torch.optim.RMSprop,
    step: Any,
    finished: Any,
    target: Any,
    stop: Any,
    busy: Any,
    metrics: Any,
) -> None:
    """One actor-learner: pull the weights, play, push the gradients, until told to stop."""
    # Ctrl-C and a SIGTERM to the process group are the parent's to handle: it checkpoints.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    torch.set_num_threads(1)
    local = make_model(game)
    games = worker_games(cfg.num_envs, cfg.workers)[rank]
    actor = ActorLearner(game, cfg, games, cfg.seed + 1000 * (rank + 1), torch.device("cpu"))
    while not stop.is_set():
        with busy.get_lock():  # claim work under the lock the parent checks "all idle" with
            idle = step.value >= target.value
            if not idle:
                busy.value += 1
        if idle:
            time.sleep(_POLL_SECONDS)
            continue
        try:
            local.load_state_dict(model.state_dict())
            record = actor.update(local, optimizer, step.value, shared=model)  # Hogwild: no lock
            with step.get_lock():
                step.value += cfg.t_max * games
                finished.value += 1  # under the same lock: the parent drains until it has this many
                now = step.value
            record["train/worker"] = rank
            metrics.put((now, record))
        finally:
            with busy.get_lock():
                busy.value -= 1


class AsyncTrainer:
    """Same interface as :class:`agents.sync.SyncTrainer`; workers start at the first ``train``."""

    def __init__(self, game: GameConfig, cfg: LearnerConfig) -> None:
        if cfg.device != "cpu":
            raise ValueError(f"invalid device={cfg.device!r} for async mode: Hogwild workers run on the cpu")
        self.game, self.cfg = game, cfg
        self.device = torch.device("cpu")
        torch.manual_seed(cfg.seed)
        self.model = make_model(game)
        self.model.share_memory()
        self.optimizer = make_optimizer(self.model.parameters(), cfg)
        share_optimizer_state(self.optimizer)
        ctx = tmp.get_context("spawn")
        self._step = ctx.Value("q", 0)
        self._finished = ctx.Value("q", 0, lock=False)  # updates done; written under _step's lock
        self._target = ctx.Value("q", 0)
        self._busy = ctx.Value("i", 0)
        self._stop = ctx.Event()
        self._metrics: mp.Queue = ctx.Queue()
        self._ctx = ctx
        self._procs: list[Any] = []
        self._resumed_updates = 0  # updates counted in a checkpoint this trainer resumed from
        self._on_update: UpdateHook | None = None
        self.updates = 0

    @property
    def step(self) -> int:
        return int(self._step.value)

    def _start(self) -> None:
        for rank in range(self.cfg.workers):
            args = (
                rank,
                self.game,
                self.cfg,
                self.model,
                self.optimizer,
                self._step,
                self._finished,
                self._target,
                self._stop,
                self._busy,
                self._metrics,
            )
            proc = self._ctx.Process(target=_worker, args=args, daemon=True)
            proc.start()
            self._procs.append(proc)

    def train(self, until_step: int, on_update: UpdateHook | None = None, should_stop: StopCheck | None = None) -> None:
        if not self._procs:
            self._start()
        self._on_update = on_update
        self._target.value = min(until_step, self.cfg.total_steps)
        try:
            while True:
                self._drain(on_update, timeout=0.05)
                if should_stop is not None and should_stop():
                    self._pause()  # let the updates in flight land, start none
                    return
                dead = [p for p in self._procs if not p.is_alive()]
                if dead:
                    raise RuntimeError(f"async worker exited with code {dead[0].exitcode}")
                with self._busy.get_lock():
                    done = self._step.value >= self._target.value and self._busy.value == 0
                if done:
                    break
            self._drain_all(on_update)
        except BaseException:
            self._pause()  # Ctrl-C or a failing hook: let the updates in flight land, start none
            raise

    def _pause(self) -> None:
        """Start no new update, wait for those in flight (not for a dead worker), keep their metrics."""
        self._target.value = 0
        while any(p.is_alive() for p in self._procs):
            with self._busy.get_lock():
                if self._busy.value == 0:
                    break
            time.sleep(_POLL_SECONDS)
        self._drain_all(self._on_update)

    def _drain_all(self, on_update: UpdateHook | None) -> None:
        """Every finished update's metrics: a queue's put reaches the pipe a moment after the worker goes idle."""
        deadline = time.monotonic() + _DRAIN_SECONDS
        while self.updates < self._finished.value + self._resumed_updates and time.monotonic() < deadline:
            self._drain(on_update, timeout=_POLL_SECONDS)

    def _drain(self, on_update: UpdateHook | None, timeout: float) -> None:
        try:
            while True:
                now, record = self._metrics.get(timeout=timeout) if timeout else self._metrics.get_nowait()
                self.updates += 1
                if on_update is not None:
                    on_update(now, record)
                timeout = 0.0
        except queue.Empty:
            return

    def state_dict(self) -> dict[str, Any]:
        """The shared model and RMSProp statistics; the workers' games are not kept (see the README)."""
        return trainer_state(self.model, self.optimizer, self.step, self.updates, self.game, self.cfg)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a checkpoint: weights and RMSProp statistics copied into shared memory."""
        require_full(state)
        with torch.no_grad():
            for name, tensor in self.model.state_dict().items():
                tensor.copy_(state["model"][name])
        saved = state["optimizer"]["state"]  # empty for a checkpoint taken before any update
        for index, p in enumerate(self.optimizer.param_groups[0]["params"]):
            for key, value in self.optimizer.state[p].items():
                if index in saved:
                    value.copy_(saved[index][key])
        self._step.value = int(state["step"])
        self.updates = int(state["updates"])
        self._resumed_updates = self.updates - self._finished.value  # all drained: updates == this + finished

    def close(self) -> None:
        self._stop.set()
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        self._procs = []
