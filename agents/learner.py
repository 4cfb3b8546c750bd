"""The parts both runners are built from: model, optimiser, one actor-learner, one update.

An :class:`ActorLearner` owns a batch of games and a rollout buffer: it plays T_max steps
with a model (batched prediction, as GA3C) and turns them into the VMA3C loss. The sync
runner has one of them on the shared model; the async runner has one per process.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from agents.config import LearnerConfig
from agents.loss import a3c_loss
from agents.network import N_ACTIONS, ActorCritic
from agents.rollout import Rollout
from envs.config import GameConfig
from envs.observe import observation_shape
from envs.vector import MilkFactoryVectorEnv

UpdateHook = Callable[[int, dict[str, Any]], None]
"""Called after each update with the step count and that update's metrics."""


def resolve_device(name: str) -> torch.device:
    """The torch device, with a clear error where it does not exist here."""
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"invalid device={name!r}: allowed: cpu, cuda, cuda:N, mps") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"invalid device={name!r}: no CUDA GPU is available here (use cpu)")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"invalid device={name!r}: MPS is not available here (use cpu)")
    return device


def make_model(game: GameConfig) -> ActorCritic:
    return ActorCritic(observation_shape(game), game.n_robots, game.observation)


def make_optimizer(params: Any, cfg: LearnerConfig) -> torch.optim.RMSprop:
    return torch.optim.RMSprop(params, lr=cfg.lr, alpha=cfg.rms_decay, eps=cfg.rms_eps)


def annealed_lr(cfg: LearnerConfig, step: int) -> float:
    """The paper's linear annealing of the learning rate to 0 over the budget."""
    if not cfg.lr_anneal:
        return cfg.lr
    return cfg.lr * max(0.0, 1.0 - step / cfg.total_steps)


def sample_actions(logits: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """One action per robot per game from the softmax heads, with our own generator (on the CPU)."""
    probs = torch.softmax(logits.float(), dim=-1).cpu().view(-1, N_ACTIONS)
    return torch.multinomial(probs, 1, generator=generator).view(logits.shape[:-1])


def apply_gradients(
    model: torch.nn.Module, optimizer: torch.optim.Optimizer, loss: torch.Tensor, cfg: LearnerConfig
) -> float:
    """Backward, clip by global norm, one RMSProp step; returns the norm before clipping."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
    optimizer.step()
    return float(norm)


def learner_state(model: torch.nn.Module, optimizer: torch.optim.Optimizer, step: int, updates: int) -> dict[str, Any]:
    """What every checkpoint of either runner holds; each runner adds its random states."""
    return {
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "step": step,
        "updates": updates,
        "rng": {"torch": torch.get_rng_state()},
    }


def update_record(
    terms: dict[str, torch.Tensor], grad_norm: float, lr: float, seconds: float, episodes: list[float]
) -> dict[str, float]:
    """The metrics of one update, as both runners report them (per-sample means, see ``a3c_loss``)."""
    record = {k: float(v) for k, v in terms.items()}
    record.update({"train/grad_norm": grad_norm, "train/lr": lr, "train/update_seconds": seconds})
    if episodes:
        record["train/episode_reward"] = sum(episodes) / len(episodes)
    return record


class ActorLearner:
    """A batch of games with its rollout buffer and action generator."""

    def __init__(self, game: GameConfig, cfg: LearnerConfig, num_envs: int, seed: int, device: torch.device) -> None:
        self.game, self.cfg, self.device = game, cfg, device
        self.env = MilkFactoryVectorEnv(num_envs, config=game, autoreset_mode="same_step", copy=False)
        self.rollout = Rollout(cfg.t_max, num_envs, observation_shape(game), game.n_robots, device)
        self.generator = torch.Generator().manual_seed(seed)
        self.env.reset(seed=seed)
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
                self.env.reset(options={"reset_mask": restart})
            self.env.step(rng.integers(0, N_ACTIONS, size=(self.env.num_envs, self.game.n_robots)))

    def _obs(self) -> torch.Tensor:
        return torch.from_numpy(self.env.current_obs()).to(self.device, non_blocking=True)

    @torch.no_grad()
    def collect(self, model: torch.nn.Module) -> None:
        """Play T_max steps of every game with ``model``; fill the rollout buffer."""
        ro, clip = self.rollout, self.cfg.reward_clip
        ro.bootstrap.fill_(float("nan"))
        for t in range(self.cfg.t_max):
            obs = self._obs()
            ro.obs[t].copy_(obs)
            logits, _ = model(obs)
            actions = sample_actions(logits, self.generator)
            ro.actions[t].copy_(actions)
            _, reward, terminated, truncated, info = self.env.step(actions.numpy())
            if clip is not None:
                reward = np.clip(reward, -clip, clip)
            ro.rewards[t].copy_(torch.from_numpy(reward.astype(np.float32)))
            if terminated.any():
                ro.bootstrap[t, torch.from_numpy(terminated)] = 0.0
            if truncated.any():
                ended = np.flatnonzero(truncated)
                final = torch.from_numpy(np.stack(info["final_obs"][ended])).to(self.device)
                ro.bootstrap[t, torch.from_numpy(ended)] = model(final)[1].float()
                self.episode_rewards.extend(float(v) for v in info["final_info"]["score"][ended])

    def loss(self, model: torch.nn.Module) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The VMA3C loss of the collected rollout, bootstrapped from the current state."""
        with torch.no_grad():
            last_value = model(self._obs())[1].float()
        returns = self.rollout.returns(last_value, self.cfg.gamma).flatten()
        obs, actions = self.rollout.flat()
        logits, values = model(obs)
        return a3c_loss(
            logits.float(),
            values.float(),
            actions,
            returns,
            self.cfg.value_alpha,
            self.cfg.entropy_beta,
            self.cfg.loss_reduction,
        )

    def take_episode_rewards(self) -> list[float]:
        out, self.episode_rewards = self.episode_rewards, []
        return out
