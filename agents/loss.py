"""The VMA3C loss (SPEC section 3, the paper's Algorithm 1) as named terms."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def n_step_returns(
    rewards: torch.Tensor,
    ended: torch.Tensor,
    bootstrap: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """n-step returns R_t of a (T, B) rollout, computed backwards from its last state.

    ``ended`` (T, B) marks the steps where an episode ended; there ``bootstrap`` holds the
    value to continue from (V(final observation) at a time-limit truncation, 0 at a terminal
    state). ``last_value`` (B,) is V(s_T), the state after the rollout.
    R_t = r_t + gamma * (bootstrap_t if the episode ended at t else R_{t+1}).
    """
    returns = torch.empty_like(rewards)
    running = last_value
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = torch.where(ended[t], bootstrap[t], running)
        running = rewards[t] + gamma * running
        returns[t] = running
    return returns


def a3c_loss(
    logits: torch.Tensor,
    values: torch.Tensor,
    actions: torch.Tensor,
    returns: torch.Tensor,
    value_alpha: float,
    entropy_beta: float,
    reduction: str = "sum",
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total loss = sum_i L_i^actor + alpha * L^critic - beta * H, and its terms.

    logits (M, N, A) of N actor heads, values (M,), actions (M, N), returns (M,) for M
    samples. The advantage is not differentiated. ``reduction='sum'`` sums over the
    samples as GA3C does (the paper's lr 0.001 and RMSProp eps 0.1 were tuned for it);
    'mean' divides by M (about 80x smaller updates with the default batch).
    """
    log_probs = F.log_softmax(logits, dim=-1)
    taken = log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)  # (M, N)
    advantage = (returns - values).detach()

    # actor: one policy-gradient term per robot, summed over robots
    policy_loss = -(taken.sum(dim=1) * advantage)
    # critic: 1/2 (R - V)^2
    value_loss = 0.5 * (returns - values).pow(2)
    # entropy: H = sum_i H(pi_i), maximised
    entropy = -(log_probs.exp() * log_probs).sum(dim=-1).sum(dim=1)

    per_sample = policy_loss + value_alpha * value_loss - entropy_beta * entropy
    if reduction not in ("sum", "mean"):
        raise ValueError(f"invalid reduction={reduction!r}: allowed: sum, mean")
    reduce = torch.sum if reduction == "sum" else torch.mean
    # Logged terms are per-sample means whatever the reduction, so that they add up:
    # loss/total = loss/policy + alpha * loss/value - beta * train/entropy.
    terms = {
        "loss/total": per_sample.mean().detach(),
        "loss/policy": policy_loss.mean().detach(),
        "loss/value": value_loss.mean().detach(),
        "train/entropy": entropy.mean().detach(),
        "train/advantage": advantage.mean(),
    }
    return reduce(per_sample), terms
