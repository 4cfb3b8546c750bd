"""The learner's settings: one dataclass, the paper's values (its section IV-A) as defaults."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any

from agents.curriculum import Schedule, check_schedule
from envs.validation import check_number, check_types, fail

MODES = ("sync", "async")
PRECISIONS = ("auto", "fp32", "bf16")
PIPELINES = ("auto", "on", "off")
OPTIMIZERS = ("rmsprop", "rmsprop-tf")
SEED_LIMIT = 2**32
"""Seeds are below this: numpy's and torch's generators both take them."""
REDUCTIONS = ("sum", "mean")


@dataclass(frozen=True)
class LearnerConfig:
    """How VMA3C / A3C learns. A3C and VMA3C differ only in the game's ``comm_map``."""

    lr: float = 1e-3
    """RMSProp learning rate at the start of training, in (0, 1]."""
    lr_anneal: bool = True
    """Anneal the learning rate linearly to 0 over the training budget (the paper)."""
    gamma: float = 0.99
    """Discount factor."""
    t_max: int = 5
    """Rollout length: steps per game between updates (n of the n-step returns)."""
    entropy_beta: float = 0.01
    """Weight of the summed policy entropy (maximised)."""
    value_alpha: float = 1.0
    """Weight of the critic loss 1/2 (R - V)^2 (SPEC: alpha >= 1; 1 is the natural choice)."""
    max_grad_norm: float = 40.0
    """Clip gradients to this global norm."""
    rms_decay: float = 0.99
    """RMSProp decay (PyTorch's ``alpha``)."""
    rms_eps: float = 0.1
    """RMSProp epsilon (large, as in the paper and GA3C)."""
    optimizer: str = dataclasses.field(default="rmsprop", metadata={"choices": OPTIMIZERS})
    """rmsprop (PyTorch's: eps outside the square root) or rmsprop-tf (TF1's, as GA3C ran: eps inside, ms from 1)."""
    reward_scale: float = 1.0
    """Multiply the team reward of a step by this before clipping (e.g. 0.1 with --reward-clip none)."""
    reward_clip: float | None = 1.0
    """Clip the team reward of a step to [-c, c] (the authors' release: 1); None: no clipping."""
    er_schedule: Schedule = ()
    """Error-rate curriculum: STEP:ER points, linear between, ending at --error-rate (evaluations always use it),
    e.g. 0:0.01,250000:0.01,500000:0.05, or with a last STEP alone (...,500000) the run's own ER, for sweeps; empty:
    train at --error-rate throughout (the paper)."""
    loss_reduction: str = dataclasses.field(default="sum", metadata={"choices": REDUCTIONS})
    """'sum' the loss over the batch (GA3C, what the paper's lr and eps were tuned for) or 'mean'."""
    num_envs: int = 16
    """Games stepped together (sync), or shared out between the workers (async; the first take one more)."""
    total_steps: int = 4_000_000
    """Training budget in environment steps (summed over games)."""
    checkpoints: int = 40
    """Checkpoints evenly spread over the budget (the paper's 40)."""
    mode: str = dataclasses.field(default="sync", metadata={"choices": MODES})
    """'sync': one process, batched, bit-reproducible on the CPU; 'async': Hogwild A3C processes."""
    workers: int = 2
    """Actor-learner processes in async mode."""
    seed: int = 1
    """Seed of the games, the action sampling and the network's initial weights."""
    device: str = "cpu"
    """Torch device: 'cpu', 'cuda', 'cuda:1', ... (async mode runs on the CPU)."""
    stagger: bool = True
    """Start the games at staggered steps so that a batch is not one episode copied."""
    precision: str = dataclasses.field(default="auto", metadata={"choices": PRECISIONS})
    """Network precision: bf16 (autocast training, bf16 acting copy), fp32, or auto (bf16 where the hardware has it)."""
    threads: int = 0
    """Torch threads (0: $VMAP_THREADS, else one per core); a run records the number, which its results depend on
    (pipelined, the training runs one thread a side whatever the number)."""
    pipeline: str = dataclasses.field(default="auto", metadata={"choices": PIPELINES})
    """Sync mode: 'on' plays the next rollout (one thread) while learning from the last (one thread), so the acting
    policy is one update old (GA3C's lag); 'off' plays, then learns; auto: on where a CPU run has 2+ threads."""

    def __post_init__(self) -> None:
        _validate(self)

    def replace(self, **changes: Any) -> LearnerConfig:
        return dataclasses.replace(self, **changes)

    @property
    def steps_per_update(self) -> int:
        return self.t_max * self.num_envs


def _validate(c: LearnerConfig) -> None:
    check_types(c)
    object.__setattr__(c, "er_schedule", check_schedule("er_schedule", c.er_schedule))
    check_number("reward_scale", c.reward_scale, low=0, low_open=True)
    for name in ("rms_eps", "max_grad_norm"):
        check_number(name, getattr(c, name), low=0, low_open=True)
    check_number("lr", c.lr, low=0, high=1, low_open=True)  # RMSProp moves a weight by about lr a step
    check_number("gamma", c.gamma, low=0, high=1, low_open=True)
    check_number("rms_decay", c.rms_decay, low=0, high=1)
    if c.rms_decay == 1:
        fail("rms_decay", c.rms_decay, "must be below 1 (1 never updates the mean square)")
    for name in ("entropy_beta", "value_alpha"):
        check_number(name, getattr(c, name), low=0)
    if c.reward_clip is not None:
        check_number("reward_clip", c.reward_clip, low=0, low_open=True)
    if c.threads < 0:
        fail("threads", c.threads, "must be >= 0 (0: one per core)")
    for name in ("t_max", "num_envs", "checkpoints", "workers", "total_steps"):
        if getattr(c, name) < 1:
            fail(name, getattr(c, name), "must be an integer >= 1")
    if c.mode == "async" and c.pipeline == "on":
        fail("pipeline", c.pipeline, "is for sync mode (async workers already act and learn side by side)")
    if c.mode == "async" and c.num_envs < c.workers:
        fail("num_envs", c.num_envs, f"must be >= workers ({c.workers}) in async mode")
    if not 0 <= c.seed < SEED_LIMIT:
        fail("seed", c.seed, f"must be in 0..{SEED_LIMIT - 1}")
    check_device_name("device", c.device)


def check_device_name(name: str, device: str) -> None:
    """The form of a torch device name; whether this machine has it is :func:`agents.devices.resolve_device`."""
    if not re.fullmatch(r"cpu|mps|cuda(:\d+)?", device):
        fail(name, device, "allowed: cpu, cuda, cuda:N, mps")
