"""One A3C update, read top to bottom: play T_max steps, n-step returns, the loss, one RMSProp step.

An :class:`ActorLearner` owns a batch of games, their rollout buffer and the action
generator. :meth:`ActorLearner.update` is the whole algorithm's step: the sync runner calls
it on its one model, each async worker on a local copy whose gradients drive the shared
model (``shared=``); pipelined, :mod:`agents.pipeline` calls its halves, ``collect`` and
``learn``, on two threads. Departures from the paper are said where they happen.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import torch

from agents.config import LearnerConfig
from agents.curriculum import error_rate_at
from agents.errors import TrainingDiverged
from agents.loss import a3c_loss, n_step_returns
from agents.network import ActorCritic, forget, input_shape, make_acting_model
from agents.optim import RMSpropTF
from agents.precision import autocast, compute_dtype, resolve_precision
from agents.rollout import Rollout
from envs.config import GameConfig
from envs.engine import N_ACTIONS
from envs.observe import observation_shape
from envs.vector import MilkFactoryVectorEnv


def make_optimizer(params: Any, cfg: LearnerConfig) -> torch.optim.Optimizer:
    """RMSProp with the paper's settings, PyTorch's or TF1's (``cfg.optimizer``, see :mod:`agents.optim`), or Adam."""
    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=cfg.lr, eps=cfg.adam_eps)
    if cfg.optimizer == "rmsprop-tf":
        return RMSpropTF(params, lr=cfg.lr, alpha=cfg.rms_decay, eps=cfg.rms_eps)
    return torch.optim.RMSprop(params, lr=cfg.lr, alpha=cfg.rms_decay, eps=cfg.rms_eps)


def annealed_lr(cfg: LearnerConfig, step: int) -> float:
    """The paper's linear annealing of the learning rate to 0 over the budget."""
    if not cfg.lr_anneal:
        return cfg.lr
    return cfg.lr * max(0.0, 1.0 - step / cfg.total_steps)


@torch.no_grad()
def state_value(model: ActorCritic, obs: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
    """V(``obs``) in fp32, computed in the precision of the caller's autocast context (none: fp32).

    ``memory``: a recurrent network's state before ``obs`` (:meth:`ActorCritic.step`)."""
    return model.step(obs, memory)[1].float()


def sample_actions(logits: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """One action per robot per game from the softmax heads, with our own generator (on the CPU)."""
    probs = torch.softmax(logits.float(), dim=-1).cpu().view(-1, N_ACTIONS)
    return torch.multinomial(probs, 1, generator=generator).view(logits.shape[:-1])


def apply_gradients(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    loss: torch.Tensor,
    cfg: LearnerConfig,
    lr: float | None = None,
    shared: torch.nn.Module | None = None,
) -> float:
    """Backward, clip by global norm, one optimiser step at ``lr``; returns the norm before clipping.

    With ``shared`` (Hogwild), the gradients computed on ``model`` are handed to the shared
    model's parameters, which ``optimizer`` updates, with no lock.
    """
    model.zero_grad(set_to_none=True)
    loss.backward()
    norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
    if not torch.isfinite(norm):
        raise TrainingDiverged(f"training diverged: the gradient norm is {float(norm)} (lower --lr?)")
    if shared is not None:
        for target, own in zip(shared.parameters(), model.parameters(), strict=True):
            target.grad = own.grad
    if lr is not None:
        for group in optimizer.param_groups:
            group["lr"] = lr
    optimizer.step()
    return float(norm)


class ActorLearner:
    """A batch of games with its rollout buffer and action generator: the unit that plays and learns."""

    def __init__(
        self,
        game: GameConfig,
        cfg: LearnerConfig,
        num_envs: int,
        seed: int,
        device: torch.device,
        acting: ActorCritic | None = None,
    ) -> None:
        """``acting``: the network that plays, for bench/train_speed.py's variants; None: the run's acting copy.

        Acting runs on a copy of the model in the run's precision, synced each update: at 16
        observations a step, its layout and dtype are faster than the learning model's autocast.
        Given the learning model itself, it acts with no copy and no sync.
        """
        self.game, self.cfg, self.device = game, cfg, device
        self.precision = resolve_precision(cfg.precision, device)
        if acting is None:
            acting = make_acting_model(game, compute_dtype(self.precision), cfg.memory)
        self.acting = acting.to(device)
        self.memory = self.acting.initial_state(num_envs, device)
        """A recurrent network's state before the games' current observations (None without memory)."""
        self.env = MilkFactoryVectorEnv(num_envs, config=game, autoreset_mode="same_step", copy=False)
        self.rollout = Rollout(cfg.t_max, num_envs, observation_shape(game), game.n_robots, device)
        self.generator = torch.Generator().manual_seed(seed)
        self.obs, _ = self.env.reset(seed=seed)
        if cfg.stagger:
            self._stagger(np.random.default_rng(seed))
        self.episode_rewards: list[float] = []

    def _stagger(self, rng: np.random.Generator) -> None:
        """Play random actions so that game i is ``k_i`` steps into an episode, k_i uniform.

        Without it every game of the batch resets on the same step and shares the bottles'
        phase (SPEC pitfalls). These steps are not counted as training steps.
        """
        horizon = self.game.max_steps
        starts = rng.integers(0, horizon, size=self.env.num_envs)
        for s in range(horizon):
            restart = starts == s
            if restart.any():
                self.obs, _ = self.env.reset(options={"reset_mask": restart})
            self.obs, *_ = self.env.step(rng.integers(0, N_ACTIONS, size=(self.env.num_envs, self.game.n_robots)))

    def obs_tensor(self) -> torch.Tensor:
        """The games' current observations, on the device (the state after the rollout just played)."""
        return torch.from_numpy(self.obs).to(self.device, non_blocking=True)

    # 1. the rollout ---------------------------------------------------------------------------
    def training_inputs(
        self, acting: ActorCritic, rollout: Rollout, learner: ActorCritic | None
    ) -> torch.Tensor | None:
        """``rollout``'s buffer for ``learner``'s training input, if ``acting`` prepares its own input the same way.

        Then each step's frames are converted once, for the prediction that plays them and for
        the training pass that learns from them (bf16 channels-last: the acting copy of a bf16 run).
        """
        dtype = compute_dtype(self.precision)
        if learner is None or acting.channels_last != learner.channels_last or acting.input_dtype(self.device) != dtype:
            return None
        return rollout.input_buffer(input_shape(acting.obs_shape), dtype, acting.channels_last)

    @torch.no_grad()
    def collect(self, model: ActorCritic, rollout: Rollout, learner: ActorCritic | None = None) -> None:
        """Play T_max steps of every game with ``model`` (one batched prediction a step); fill ``rollout``.

        With ``learner``, the model that will learn from the rollout, its training input is
        prepared on the way where ``model``'s own input is the same numbers (:meth:`training_inputs`).
        """
        ro, clip = rollout, self.cfg.reward_clip
        ro.start(self.memory)
        inputs = self.training_inputs(model, ro, learner)
        for t in range(self.cfg.t_max):
            obs = self.obs_tensor()
            ro.obs[t].copy_(obs)
            x = obs if inputs is None else model.prepare(obs, inputs.dtype, out=inputs[t])
            logits, _, memory = model.step(x, self.memory)
            if not torch.isfinite(logits).all():
                raise TrainingDiverged("training diverged: the actor heads are no longer finite (lower --lr?)")
            actions = sample_actions(logits, self.generator)
            ro.actions[t].copy_(actions)
            self.obs, reward, terminated, truncated, info = self.env.step(actions.numpy())
            if self.cfg.reward_scale != 1.0:
                reward = reward * self.cfg.reward_scale
            if clip is not None:  # the authors' release clips the team reward; the paper does not say
                reward = np.clip(reward, -clip, clip)
            ro.rewards[t].copy_(torch.from_numpy(reward.astype(np.float32)))
            ro.ended[t] = torch.from_numpy(terminated | truncated)
            if truncated.any():  # a time limit is not a terminal state: continue from V(final obs)
                games = np.flatnonzero(truncated)
                index = torch.from_numpy(games).to(self.device)
                final = torch.from_numpy(np.stack(info["final_obs"][games])).to(self.device)
                remembered = None if memory is None else memory[:, index]
                ro.bootstrap[t, index] = state_value(model, final, remembered)
                self.episode_rewards.extend(float(v) for v in info["final_info"]["score"][games])
            if memory is not None:  # a new episode starts with an empty memory
                self.memory = forget(memory, ro.ended[t])
        if inputs is not None:
            ro.prepared = inputs.flatten(0, 1)

    # 2. returns and 3. the loss ---------------------------------------------------------------
    def value(self, model: ActorCritic, obs: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        """V(``obs``) in fp32, computed in the run's training precision (the learning side's bootstrap)."""
        with autocast(self.precision, self.device):
            return state_value(model, obs, memory)

    def loss(
        self, model: torch.nn.Module, rollout: Rollout, last_value: Callable[[], torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The VMA3C loss of a played rollout, its returns bootstrapped from ``last_value()``, V(the state after it).

        ``last_value`` is called after the batch's forward pass, so that a value computed
        elsewhere (the pipeline's acting thread) has that long to arrive.
        """
        ro, cfg = rollout, self.cfg
        obs, actions = ro.flat()
        with autocast(self.precision, self.device):  # the forward pass only: the loss is computed in fp32
            logits, values = model.unroll(obs, ro.initial_memory, ro.ended)
        returns = n_step_returns(ro.rewards, ro.ended, ro.bootstrap, last_value(), cfg.gamma).flatten()
        return a3c_loss(
            logits.float(), values.float(), actions, returns, cfg.value_alpha, cfg.entropy_beta, cfg.loss_reduction
        )

    # 4. the update ----------------------------------------------------------------------------
    def update(
        self,
        model: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        step: int,
        shared: torch.nn.Module | None = None,
    ) -> dict[str, float]:
        """One A3C update at training step ``step``: play the rollout, then learn from it; returns its metrics."""
        started = time.perf_counter()
        self.set_error_rate(step)
        if self.acting is not model:
            self.acting.load_state_dict(model.state_dict())
        self.collect(self.acting, self.rollout, model)
        last_value = partial(self.value, model, self.obs_tensor(), self.memory)
        record = self.learn(model, optimizer, step, self.rollout, last_value, shared)
        return self.finish_record(record, started)

    def set_error_rate(self, step: int) -> None:
        """The games' error rate for the rollout that starts at training step ``step`` (--er-schedule)."""
        if self.cfg.er_schedule:
            self.env.set_error_rate(error_rate_at(self.cfg.er_schedule, step))

    def learn(
        self,
        model: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        step: int,
        rollout: Rollout,
        last_value: Callable[[], torch.Tensor],
        shared: torch.nn.Module | None = None,
    ) -> dict[str, float]:
        """The loss of ``rollout`` and one RMSProp step at ``step``'s learning rate; the learning metrics."""
        lr = annealed_lr(self.cfg, step)
        loss, terms = self.loss(model, rollout, last_value)
        norm = apply_gradients(model, optimizer, loss, self.cfg, lr=lr, shared=shared)
        record = {k: float(v) for k, v in terms.items()}
        record.update({"train/grad_norm": norm, "train/lr": lr})
        if self.cfg.er_schedule:  # the rate the learned rollout was played at
            record["train/error_rate"] = error_rate_at(self.cfg.er_schedule, step)
        return record

    def finish_record(self, record: dict[str, float], started: float) -> dict[str, float]:
        """Add the games' side to an update's metrics, once no rollout is being played."""
        episodes = self.take_episode_rewards()  # taken every update: the list stays short
        if episodes:
            record["train/episode_reward"] = sum(episodes) / len(episodes)
        record["train/update_seconds"] = time.perf_counter() - started
        return record

    def take_episode_rewards(self) -> list[float]:
        """The scores of the episodes that ended since the last call."""
        out, self.episode_rewards = self.episode_rewards, []
        return out

    def rng_states(self) -> dict[str, torch.Tensor]:
        """The generators a checkpoint keeps beside torch's own: the action sampling's (``actions``)."""
        return {"actions": self.generator.get_state()}

    def restore_rng(self, states: dict[str, torch.Tensor]) -> None:
        self.generator.set_state(states["actions"].cpu())  # RNG states are CPU tensors whatever the device

    def restore_games(
        self, env_state: dict[str, Any], rng_states: dict[str, torch.Tensor], memory: torch.Tensor | None = None
    ) -> None:
        """Continue the games, the random streams (:meth:`rng_states`) and the network's memory of a checkpoint."""
        self.env.load_state_dict(env_state)
        self.restore_rng(rng_states)
        self.obs = self.env.current_obs()
        if self.memory is not None:
            self.memory = memory.to(self.device)
