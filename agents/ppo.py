"""PPO over the shared network: GAE, the clipped surrogate, minibatch epochs over a rollout of many games.

The network, the games and the rollout are A3C's (:class:`agents.learner.ActorLearner`): one
trunk, one critic on the whole picture (the centralised critic MAPPO uses) and one softmax
head per robot, the joint log-probability of a team's action the sum over its heads. Only
the learning half differs. CleanRL's ppo_atari is the reference for the details (its
defaults are :data:`agents.config.PPO_DEFAULTS`): the probability ratio and the value's change
clipped, advantages normalised per minibatch, the loss a per-sample mean, the learning rate
annealed once per rollout, the gradient clipped at every minibatch step.

The policy that played is the one the ratio is taken to: the old log-probabilities and values
are computed by the learning model, in its precision, before the first epoch, so that the
ratio is exactly 1 at the first minibatch whatever the acting copy's layout or dtype.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F

from agents.config import LearnerConfig
from agents.curriculum import error_rate_at
from agents.learner import ActorLearner, annealed_lr, apply_gradients
from agents.network import ActorCritic
from agents.precision import autocast
from agents.rollout import Rollout
from envs.config import GameConfig

SHUFFLE_SEED_OFFSET = 0x5EED
"""The minibatch shuffle's generator is seeded with the run's seed plus this: a stream of its own."""


def gae(
    rewards: torch.Tensor,
    ended: torch.Tensor,
    bootstrap: torch.Tensor,
    values: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and the returns they imply (advantage + value) of a (T, B) rollout.

    The conventions of :func:`agents.loss.n_step_returns`: where ``ended[t]``, the next state's
    value is ``bootstrap[t]`` (V(final observation) at a time limit, 0 at a terminal state) and
    the estimate restarts; ``last_value`` (B,) is V(s_T). delta_t = r_t + gamma V_next - V(s_t),
    A_t = delta_t + gamma lambda A_{t+1} (0 past an episode's end). lambda = 1 gives the
    n-step returns of A3C, lambda = 0 the one-step TD error.
    """
    advantages = torch.empty_like(rewards)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in range(rewards.shape[0] - 1, -1, -1):
        next_value = torch.where(ended[t], bootstrap[t], next_value)
        running = torch.where(ended[t], torch.zeros_like(running), running)
        delta = rewards[t] + gamma * next_value - values[t]
        running = delta + gamma * lam * running
        advantages[t] = running
        next_value = values[t]
    return advantages, advantages + values


def joint_log_prob(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """log pi(a | s) of a team's joint action: the sum over the robots' heads. logits (M, N, A), actions (M, N)."""
    log_probs = F.log_softmax(logits, dim=-1)
    return log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1).sum(dim=1)


def ppo_loss(
    logits: torch.Tensor,
    values: torch.Tensor,
    actions: torch.Tensor,
    old_log_probs: torch.Tensor,
    old_values: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    clip: float,
    clip_value: bool,
    value_alpha: float,
    entropy_beta: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total loss = L^clip + alpha * L^value - beta * H, per-sample means, and its terms.

    L^clip = mean(max(-A r, -A clip(r, 1 - c, 1 + c))) with r = exp(log pi - log pi_old) of
    the joint action; L^value = 1/2 mean(max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2))
    with ``clip_value`` (else 1/2 mean((V - R)^2)); H = the summed entropy of the heads.
    ``advantages`` are taken as given (normalised or not by the caller).
    """
    log_probs = F.log_softmax(logits, dim=-1)
    new_log_probs = log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1).sum(dim=1)
    log_ratio = new_log_probs - old_log_probs
    ratio = log_ratio.exp()
    policy_loss = torch.max(-advantages * ratio, -advantages * ratio.clamp(1 - clip, 1 + clip)).mean()
    squared = (values - returns).pow(2)
    if clip_value:
        clipped = old_values + (values - old_values).clamp(-clip, clip)
        squared = torch.max(squared, (clipped - returns).pow(2))
    value_loss = 0.5 * squared.mean()
    entropy = -(log_probs.exp() * log_probs).sum(dim=-1).sum(dim=1).mean()
    total = policy_loss + value_alpha * value_loss - entropy_beta * entropy
    with torch.no_grad():
        terms = {
            "loss/total": total.detach(),
            "loss/policy": policy_loss.detach(),
            "loss/value": value_loss.detach(),
            "train/entropy": entropy.detach(),
            "train/approx_kl": ((ratio - 1) - log_ratio).mean(),  # Schulman's k3 estimator, as CleanRL logs it
            "train/clip_fraction": ((ratio - 1).abs() > clip).float().mean(),
        }
    return total, terms


class PPOLearner(ActorLearner):
    """An :class:`ActorLearner` whose learning half is PPO's: epochs of shuffled minibatches over the rollout."""

    def __init__(self, game: GameConfig, cfg: LearnerConfig, num_envs: int, seed: int, *args: Any, **kwargs: Any):
        super().__init__(game, cfg, num_envs, seed, *args, **kwargs)
        self.shuffle = torch.Generator().manual_seed(seed + SHUFFLE_SEED_OFFSET)
        """Orders each epoch's minibatches; its state travels in checkpoints (a resume shuffles as the run would)."""

    def _inputs(self, model: torch.nn.Module, obs: torch.Tensor) -> torch.Tensor:
        """The rollout as the first layer's input, converted once for every epoch (in autocast's dtype)."""
        if obs.is_floating_point():  # prepared on the acting side
            return obs
        with autocast(self.precision, self.device):
            return model.prepare(obs, model.input_dtype(self.device))

    @torch.no_grad()
    def _old_policy(self, model: ActorCritic, x: torch.Tensor, rollout: Rollout) -> tuple[torch.Tensor, ...]:
        with autocast(self.precision, self.device):
            logits, values = model.unroll(x, rollout.initial_memory, rollout.ended)
        return joint_log_prob(logits.float(), rollout.actions.flatten(0, 1)), values.float()

    def _minibatches(self, rollout: Rollout) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        """One epoch's minibatches: (the samples' indices into the flat rollout, the games' initial memory).

        Without memory, shuffled samples; with it, shuffled games, each minibatch whole games'
        rollouts in time order (indices time-major, as :meth:`ActorCritic.unroll` returns them),
        unrolled from the memory they were played with (CleanRL's ppo_atari_lstm). Always
        ``ppo_minibatches`` of them, their sizes one apart where the count does not divide
        (``tensor_split``: ``chunk`` would give 3 for 6 games in 4).
        """
        steps, games = rollout.rewards.shape
        if rollout.initial_memory is None:
            order = torch.randperm(steps * games, generator=self.shuffle).to(self.device)
            return [(batch, None) for batch in order.tensor_split(self.cfg.ppo_minibatches)]
        order = torch.randperm(games, generator=self.shuffle).to(self.device)
        times = torch.arange(steps, device=self.device).unsqueeze(1) * games
        return [
            ((times + chosen).flatten(), rollout.initial_memory[:, chosen])
            for chosen in order.tensor_split(self.cfg.ppo_minibatches)
        ]

    def learn(
        self,
        model: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        step: int,
        rollout: Rollout,
        last_value: Callable[[], torch.Tensor],
        shared: torch.nn.Module | None = None,
    ) -> dict[str, float]:
        """``ppo_epochs`` passes of ``ppo_minibatches`` Adam steps over ``rollout``; the mean of their metrics."""
        cfg = self.cfg
        lr = annealed_lr(cfg, step)
        obs, actions = rollout.flat()
        x = self._inputs(model, obs)
        old_log_probs, old_values = self._old_policy(model, x, rollout)
        advantages, returns = gae(
            rollout.rewards,
            rollout.ended,
            rollout.bootstrap,
            old_values.view(rollout.rewards.shape),
            last_value(),
            cfg.gamma,
            cfg.gae_lambda,
        )
        advantages, returns = advantages.flatten(), returns.flatten()
        sums: dict[str, float] = {}
        steps = 0
        for _ in range(cfg.ppo_epochs):
            for batch, memory in self._minibatches(rollout):
                adv = advantages[batch]
                if cfg.normalize_advantages and adv.numel() > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                inputs = x[batch]
                if model.channels_last:  # a gather lays the minibatch out NCHW again
                    inputs = inputs.contiguous(memory_format=torch.channels_last)
                with autocast(self.precision, self.device):
                    if memory is None:
                        logits, values = model(inputs)
                    else:
                        ended = rollout.ended.flatten()[batch].view(rollout.t_max, -1)
                        logits, values = model.unroll(inputs, memory, ended)
                loss, terms = ppo_loss(
                    logits.float(),
                    values.float(),
                    actions[batch],
                    old_log_probs[batch],
                    old_values[batch],
                    adv,
                    returns[batch],
                    cfg.ppo_clip,
                    cfg.ppo_clip_value,
                    cfg.value_alpha,
                    cfg.entropy_beta,
                )
                terms["train/grad_norm"] = torch.tensor(apply_gradients(model, optimizer, loss, cfg, lr=lr))
                for key, value in terms.items():
                    sums[key] = sums.get(key, 0.0) + float(value)
                steps += 1
        record = {key: total / steps for key, total in sums.items()}
        record.update({"train/lr": lr, "train/advantage": float(advantages.mean())})
        if cfg.er_schedule:
            record["train/error_rate"] = error_rate_at(cfg.er_schedule, step)
        return record

    def rng_states(self) -> dict[str, torch.Tensor]:
        return {**super().rng_states(), "minibatches": self.shuffle.get_state()}

    def restore_rng(self, states: dict[str, torch.Tensor]) -> None:
        super().restore_rng(states)
        self.shuffle.set_state(states["minibatches"].cpu())
