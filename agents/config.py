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
OPTIMIZERS = ("rmsprop", "rmsprop-tf", "adam")
LEARNERS = ("a2c", "ppo")
MEMORIES = ("none", "lstm")
"""What the network remembers between steps: nothing (the paper: the 4-frame stack alone) or an LSTM state."""
POLICIES = ("model", "scripted", "random")
"""What an evaluation plays: a checkpoint's network, the scripted ceiling or uniform random actions."""
SEED_LIMIT = 2**32
"""Seeds are below this: numpy's and torch's generators both take them."""
REDUCTIONS = ("sum", "mean")


@dataclass(frozen=True)
class LearnerConfig:
    """How VMA3C / A3C (or PPO / VMAPPO) learns. A3C and VMA3C differ only in the game's ``comm_map``."""

    learner: str = dataclasses.field(default="a2c", metadata={"choices": LEARNERS})
    """The update rule, set by --algo (giving another is refused): a2c (a3c, vma3c: the paper's n-step actor-critic,
    one step a rollout) or ppo (ppo, vmappo: GAE, the clipped surrogate, minibatch epochs over a rollout)."""
    memory: str = dataclasses.field(default="none", metadata={"choices": MEMORIES})
    """none (the paper: what the 4-frame stack shows) or lstm (an LSTM cell after the fc layer, its state carried
    across steps and rollouts, reset at episode ends, kept in checkpoints; sync mode, played then learned)."""
    lr: float = 1e-3
    """Learning rate (RMSProp's or Adam's) at the start of training, in (0, 1]."""
    lr_anneal: bool = True
    """Anneal the learning rate linearly to 0 over the training budget (the paper)."""
    gamma: float = 0.99
    """Discount factor."""
    t_max: int = 5
    """Rollout length: steps per game between updates (n of the n-step returns)."""
    entropy_beta: float = 0.01
    """Weight of the summed policy entropy (maximised)."""
    value_alpha: float = 1.0
    """Weight of the critic loss 1/2 (R - V)^2, at least 0 (the paper's A3C: 1; CleanRL's PPO: 0.5)."""
    max_grad_norm: float = 40.0
    """Clip gradients to this global norm."""
    rms_decay: float = 0.99
    """RMSProp decay (PyTorch's ``alpha``)."""
    rms_eps: float = 0.1
    """RMSProp epsilon (large, as in the paper and GA3C)."""
    optimizer: str = dataclasses.field(default="rmsprop", metadata={"choices": OPTIMIZERS})
    """rmsprop (PyTorch's: eps outside the square root), rmsprop-tf (TF1's, as GA3C ran: eps inside, ms from 1) or
    adam (PPO's, with --adam-eps)."""
    adam_eps: float = 1e-5
    """Adam's epsilon (CleanRL's PPO: 1e-5), with --optimizer adam."""
    reward_scale: float = 1.0
    """Multiply the team reward of a step by this before clipping (e.g. 0.1 with --reward-clip none)."""
    reward_clip: float | None = 1.0
    """Clip the team reward of a step to [-c, c] (the authors' release: 1); None: no clipping."""
    er_schedule: Schedule = ()
    """Error-rate curriculum: STEP:ER points, linear between, ending at --error-rate (evaluations always use it),
    e.g. 0:0.01,250000:0.01,500000:0.05, or with a last STEP alone (...,500000) the run's own ER, for sweeps; empty:
    train at --error-rate throughout (the paper)."""
    loss_reduction: str = dataclasses.field(default="sum", metadata={"choices": REDUCTIONS})
    """'sum' the loss over the batch (GA3C, what the paper's lr and eps were tuned for) or 'mean' (PPO's only one)."""
    num_envs: int = 16
    """Games stepped together (sync), or shared out between the workers (async; the first take one more)."""
    total_steps: int = 4_000_000
    """Training budget in environment steps (summed over games)."""
    checkpoints: int = 40
    """Checkpoints evenly spread over the budget (the paper's 40)."""
    mode: str = dataclasses.field(default="sync", metadata={"choices": MODES})
    """'sync': one process, batched, bit-reproducible on the CPU; 'async': Hogwild A3C processes (A2C with RMSProp,
    no --memory lstm, no --pipeline on: those need the batched loop)."""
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
    policy is one update old (GA3C's lag); 'off' plays, then learns; auto: on for an A2C run without --memory on the
    CPU with 2+ threads (PPO and an LSTM learn from the policy that played, so 'on' is refused for them)."""

    gae_lambda: float = 0.95
    """PPO: the lambda of generalised advantage estimation (1: Monte-Carlo returns to the rollout's end)."""
    ppo_epochs: int = 4
    """PPO: passes over each rollout."""
    ppo_minibatches: int = 4
    """PPO: minibatches each pass is cut into (the rollout's t_max x num_envs samples, shuffled)."""
    ppo_clip: float = 0.1
    """PPO: the clip range of the probability ratio (and of the value's change, with --ppo-clip-value)."""
    ppo_clip_value: bool = True
    """PPO: clip the value's change as the ratio's (CleanRL's clip_vloss)."""
    normalize_advantages: bool = True
    """PPO: advantages normalised to mean 0 and std 1 in each minibatch."""

    def __post_init__(self) -> None:
        _validate(self)

    def replace(self, **changes: Any) -> LearnerConfig:
        return dataclasses.replace(self, **changes)

    @property
    def steps_per_update(self) -> int:
        return self.t_max * self.num_envs


PPO_DEFAULTS: dict[str, Any] = {
    "learner": "ppo",
    "lr": 2.5e-4,
    "t_max": 128,
    "num_envs": 8,
    "optimizer": "adam",
    "max_grad_norm": 0.5,
    "value_alpha": 0.5,
    "entropy_beta": 0.01,
    "loss_reduction": "mean",
}
"""What --algo ppo / vmappo change from the paper's A3C settings: CleanRL's ppo_atari (lr 2.5e-4 annealed, 8 games
x 128 steps, Adam eps 1e-5, grad norm 0.5, value coefficient 0.5, entropy 0.01, per-sample mean). Its other
settings are the fields' own defaults (4 epochs x 4 minibatches, clip 0.1, GAE lambda 0.95)."""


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
    check_number("adam_eps", c.adam_eps, low=0, low_open=True)
    check_number("gae_lambda", c.gae_lambda, low=0, high=1)
    check_number("ppo_clip", c.ppo_clip, low=0, high=1, low_open=True)
    if c.reward_clip is not None:
        check_number("reward_clip", c.reward_clip, low=0, low_open=True)
    if c.threads < 0:
        fail("threads", c.threads, "must be >= 0 (0: one per core)")
    for name in ("t_max", "num_envs", "checkpoints", "workers", "total_steps", "ppo_epochs", "ppo_minibatches"):
        if getattr(c, name) < 1:
            fail(name, getattr(c, name), "must be an integer >= 1")
    if c.mode == "async" and c.pipeline == "on":
        fail("pipeline", c.pipeline, "is for sync mode (async workers already act and learn side by side)")
    if c.learner == "ppo":
        _validate_ppo(c)
    if c.memory != "none":
        _validate_memory(c)
    if c.mode == "async" and c.optimizer == "adam":
        fail("optimizer", c.optimizer, "async mode shares RMSProp's state between its workers: rmsprop or rmsprop-tf")
    if c.mode == "async" and c.num_envs < c.workers:
        fail("num_envs", c.num_envs, f"must be >= workers ({c.workers}) in async mode")
    if not 0 <= c.seed < SEED_LIMIT:
        fail("seed", c.seed, f"must be in 0..{SEED_LIMIT - 1}")
    check_device_name("device", c.device)


def _validate_ppo(c: LearnerConfig) -> None:
    """PPO runs in one process and plays, then learns: its ratio is to the very policy that played the rollout."""
    if c.mode == "async":
        fail("mode", c.mode, "ppo learns in sync mode (Hogwild workers would learn from another policy's rollouts)")
    if c.pipeline == "on":
        fail("pipeline", c.pipeline, "ppo plays, then learns (a pipelined rollout is one update old): use off or auto")
    if c.loss_reduction != "mean":
        fail("loss_reduction", c.loss_reduction, "ppo's loss is a mean over the minibatch (CleanRL's): mean")
    if c.ppo_minibatches > c.steps_per_update:
        fail(
            "ppo_minibatches",
            c.ppo_minibatches,
            f"at most the rollout's {c.steps_per_update} samples (t_max x num_envs)",
        )


def _validate_memory(c: LearnerConfig) -> None:
    """A recurrent network learns from a rollout unrolled from the state it was played with: one process, in order."""
    if c.mode == "async":
        fail("mode", c.mode, f"memory {c.memory} learns in sync mode (its state is carried by the one batch of games)")
    if c.pipeline == "on":
        fail("pipeline", c.pipeline, f"memory {c.memory} plays, then learns: use off or auto")
    if c.learner == "ppo" and c.ppo_minibatches > c.num_envs:
        fail(
            "ppo_minibatches",
            c.ppo_minibatches,
            f"with memory a minibatch is whole games' rollouts: at most num_envs ({c.num_envs})",
        )


def check_device_name(name: str, device: str) -> None:
    """The form of a torch device name; whether this machine has it is :func:`agents.devices.resolve_device`."""
    if not re.fullmatch(r"cpu|mps|cuda(:\d+)?", device):
        fail(name, device, "allowed: cpu, cuda, cuda:N, mps")
