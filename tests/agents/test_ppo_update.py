"""What PPO's update hands its loss: the rollout's old policy, advantages and returns, minibatch by minibatch.

test_ppo checks GAE and the clipped loss against hand-computed values; here the assembly
between them: each minibatch's actions, old log-probabilities, old values, advantages
(normalised within the minibatch) and returns must be the rollout's, as the network that
played it computes them independently (step by step, with memory), and the first minibatch
must see the policy that played (ratio 1). The expected advantages come from ``gae`` and the
batches from the learner's own ``_minibatches`` replayed with the same draws; test_ppo checks both.
"""

from __future__ import annotations

import copy

import pytest
import torch
from helpers import play_step_by_step

import agents.ppo
from agents.config import PPO_DEFAULTS, LearnerConfig
from agents.ppo import gae
from agents.sync import SyncTrainer
from envs.config import make_config

pytestmark = pytest.mark.slow  # each test trains an update first

GAME = make_config("two-agent", comm_map="holder", error_rate=0.05, max_steps=12)
"""Episodes of 12 steps: a rollout of 8 steps crosses episode ends."""
T_MAX, GAMES, EPOCHS, MINIBATCHES = 8, 4, 2, 2


def spy_on_the_loss(monkeypatch: pytest.MonkeyPatch) -> list[list]:
    """Every call of ``ppo_loss`` during the test: its arguments (copied) and the terms it returned."""
    calls: list[list] = []
    real = agents.ppo.ppo_loss

    def spy(*args):
        total, terms = real(*args)
        calls.append([a.detach().clone() if isinstance(a, torch.Tensor) else a for a in args] + [terms])
        return total, terms

    monkeypatch.setattr(agents.ppo, "ppo_loss", spy)
    return calls


def played_trainer(memory: str, precision: str) -> SyncTrainer:
    """A PPO trainer one update in (so that a recurrent state is carried) with its next rollout played."""
    cfg = LearnerConfig(
        **{
            **PPO_DEFAULTS,
            "t_max": T_MAX,
            "num_envs": GAMES,
            "ppo_epochs": EPOCHS,
            "ppo_minibatches": MINIBATCHES,
            "memory": memory,
            "precision": precision,
            "seed": 3,
            "total_steps": 1024,
        }
    )
    trainer = SyncTrainer(GAME, cfg)
    trainer.train(T_MAX * GAMES)
    trainer.actor.collect(trainer.actor.acting, trainer.actor.rollout, trainer.model)
    return trainer


@pytest.mark.parametrize("memory", ["none", "lstm"])
def test_each_minibatch_gets_the_rollouts_old_policy_advantages_and_returns(monkeypatch, memory):
    trainer = played_trainer(memory, "fp32")
    actor, model, ro, cfg = trainer.actor, trainer.model, trainer.actor.rollout, trainer.cfg
    if memory == "lstm":
        assert ro.initial_memory.abs().sum() > 0
    before = copy.deepcopy(model)
    with torch.no_grad():
        if memory == "lstm":
            logits, values, _ = play_step_by_step(before, ro.obs, ro.initial_memory, ro.ended)
        else:
            logits, values = before(ro.obs.flatten(0, 1))
        last = actor.value(before, actor.obs_tensor(), actor.memory)
    actions = ro.actions.flatten(0, 1)
    old_log_probs = torch.distributions.Categorical(logits=logits).log_prob(actions).sum(dim=1)
    advantages, returns = gae(
        ro.rewards, ro.ended, ro.bootstrap, values.view(T_MAX, GAMES), last, cfg.gamma, cfg.gae_lambda
    )
    advantages, returns = advantages.flatten(), returns.flatten()
    shuffle = actor.shuffle.get_state()
    calls = spy_on_the_loss(monkeypatch)

    actor.learn(model, trainer.optimizer, T_MAX * GAMES, ro, lambda: last)

    actor.shuffle.set_state(shuffle)  # the same draws again: the minibatches the update cut
    batches = [batch for _ in range(EPOCHS) for batch, _ in actor._minibatches(ro)]
    assert len(calls) == EPOCHS * MINIBATCHES == len(batches)
    for call, batch in zip(calls, batches, strict=True):
        got_logits, got_values, got_actions, got_old_lp, got_old_values, got_adv, got_returns, *_, terms = call
        adv = advantages[batch]
        assert torch.equal(got_actions, actions[batch])
        torch.testing.assert_close(got_old_lp, old_log_probs[batch], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(got_old_values, values[batch], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(got_adv, (adv - adv.mean()) / (adv.std() + 1e-8), atol=1e-4, rtol=1e-4)
        torch.testing.assert_close(got_returns, returns[batch], atol=1e-5, rtol=1e-5)
    first_logits, first_values, *_, first_terms = calls[0]
    torch.testing.assert_close(first_logits, logits[batches[0]], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(first_values, values[batches[0]], atol=1e-5, rtol=1e-5)
    assert float(first_terms["train/clip_fraction"]) == 0.0 and abs(float(first_terms["train/approx_kl"])) < 1e-7
    assert float(calls[-1][-1]["train/approx_kl"]) > 1e-9  # by the last minibatch the policy has moved
    trainer.close()


@pytest.mark.parametrize("memory", ["none", "lstm"])
def test_the_first_minibatch_sees_the_policy_that_played_whatever_the_acting_copys_dtype(monkeypatch, memory):
    """bf16: the acting copy plays in bf16, the old policy is the learning model's (autocast), so the first
    minibatch's ratio is 1 up to the minibatch's own rounding, never the acting copy's."""
    trainer = played_trainer(memory, "bf16")
    calls = spy_on_the_loss(monkeypatch)
    trainer.actor.learn(trainer.model, trainer.optimizer, T_MAX * GAMES, trainer.actor.rollout, lambda: torch.zeros(4))
    terms = calls[0][-1]
    assert float(terms["train/clip_fraction"]) == 0.0 and abs(float(terms["train/approx_kl"])) < 1e-4
    trainer.close()
