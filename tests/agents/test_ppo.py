"""PPO (agents/ppo.py): GAE and the clipped loss against hand-computed values, determinism, resume, learning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from helpers import TINY, assert_same_tree, learn_tiny_game

from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.config import PPO_DEFAULTS, LearnerConfig
from agents.loss import n_step_returns
from agents.ppo import PPOLearner, gae, joint_log_prob, ppo_loss
from agents.sync import SyncTrainer
from envs.config import make_config
from envs.validation import ConfigError


def ppo_config(**changes) -> LearnerConfig:
    return LearnerConfig(**{**PPO_DEFAULTS, **changes})


# -- GAE -----------------------------------------------------------------------------------------


def test_gae_equals_the_hand_computed_value_across_an_episode_end():
    """T = 3, one game, the episode truncated at t = 1 (continue from V(final) = 2.0)."""
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    ended = torch.tensor([[False], [True], [False]])
    bootstrap = torch.tensor([[0.0], [2.0], [0.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    last = torch.tensor([3.0])
    g, lam = 0.9, 0.8
    d2 = 2.0 + g * 3.0 - 1.5
    d1 = 0.0 + g * 2.0 - 1.0  # from the truncation's bootstrap, not V(s_2)
    d0 = 1.0 + g * 1.0 - 0.5
    a2, a1 = d2, d1  # the estimate restarts after the end
    a0 = d0 + g * lam * a1
    advantages, returns = gae(rewards, ended, bootstrap, values, last, g, lam)
    assert advantages.flatten().tolist() == pytest.approx([a0, a1, a2])
    assert returns.flatten().tolist() == pytest.approx([a0 + 0.5, a1 + 1.0, a2 + 1.5])


def test_gae_at_lambda_one_gives_the_n_step_returns_and_at_zero_the_td_error():
    gen = torch.Generator().manual_seed(0)
    rewards = torch.rand(6, 4, generator=gen)
    ended = torch.rand(6, 4, generator=gen) < 0.3
    bootstrap = torch.where(ended, torch.rand(6, 4, generator=gen), torch.zeros(6, 4))
    values, last = torch.rand(6, 4, generator=gen), torch.rand(4, generator=gen)
    _, returns = gae(rewards, ended, bootstrap, values, last, 0.99, 1.0)
    assert torch.allclose(returns, n_step_returns(rewards, ended, bootstrap, last, 0.99), atol=1e-6)
    advantages, _ = gae(rewards, ended, bootstrap, values, last, 0.99, 0.0)
    next_values = torch.cat([values[1:], last[None]])
    td = rewards + 0.99 * torch.where(ended, bootstrap, next_values) - values
    assert torch.allclose(advantages, td, atol=1e-6)


# -- the loss ------------------------------------------------------------------------------------


def test_ppo_loss_equals_the_hand_computed_value():
    """Two samples, one robot of two actions' logits; sample 0 inside the clip range, sample 1 clipped."""
    logits = torch.tensor([[[0.0, 0.0, -50.0, -50.0, -50.0]], [[1.0, 0.0, -50.0, -50.0, -50.0]]])
    actions = torch.tensor([[0], [0]])
    p0, p1 = 0.5, math.e / (math.e + 1)
    old = torch.log(torch.tensor([0.45, 0.5]))  # ratios 1.111 and 1.462
    advantages, returns = torch.tensor([1.0, 2.0]), torch.tensor([1.0, 0.0])
    values, old_values = torch.tensor([0.5, 0.4]), torch.tensor([0.45, 0.0])
    clip, alpha, beta = 0.2, 0.5, 0.01
    loss, terms = ppo_loss(logits, values, actions, old, old_values, advantages, returns, clip, True, alpha, beta)
    r0, r1 = p0 / 0.45, p1 / 0.5
    policy = (-(1.0 * min(r0, 1 + clip)) + -(2.0 * min(r1, 1 + clip))) / 2
    value = 0.5 * (max(0.5**2, 0.5**2) + max(0.4**2, 0.2**2)) / 2  # clipped V_1 = 0.0 + 0.2
    h = lambda p: -(p * math.log(p) + (1 - p) * math.log(1 - p))  # noqa: E731 (the -50 logits are ~0)
    entropy = (h(p0) + h(p1)) / 2
    assert float(terms["loss/policy"]) == pytest.approx(policy, rel=1e-5)
    assert float(terms["loss/value"]) == pytest.approx(value, rel=1e-5)
    assert float(terms["train/entropy"]) == pytest.approx(entropy, rel=1e-4)
    assert float(loss) == pytest.approx(policy + alpha * value - beta * entropy, rel=1e-5)
    assert float(terms["train/clip_fraction"]) == 0.5  # r1 > 1.2, r0 < 1.2


def test_a_clipped_ratio_gives_the_policy_no_gradient():
    logits = torch.zeros(1, 2, 5, requires_grad=True)
    actions = torch.tensor([[1, 3]])
    old = joint_log_prob(logits.detach(), actions) - 1.0  # ratio e, far past 1 + clip
    zero = torch.zeros(1)
    loss, _ = ppo_loss(logits, zero, actions, old, zero, torch.ones(1), zero, 0.1, False, 0.0, 0.0)
    loss.backward()
    assert torch.count_nonzero(logits.grad) == 0


def test_the_joint_log_probability_is_the_sum_over_the_heads():
    logits = torch.randn(3, 2, 5, generator=torch.Generator().manual_seed(1))
    actions = torch.tensor([[0, 4], [2, 2], [1, 3]])
    per_head = torch.log_softmax(logits, -1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    assert torch.allclose(joint_log_prob(logits, actions), per_head.sum(1))


# -- the learner ---------------------------------------------------------------------------------


def short_ppo(seed: int, steps: int, total: int = 1024, precision: str = "fp32") -> SyncTrainer:
    game = make_config("two-agent", comm_map="holder", error_rate=0.05)
    cfg = ppo_config(total_steps=total, num_envs=2, t_max=32, seed=seed, precision=precision, ppo_minibatches=2)
    trainer = SyncTrainer(game, cfg)
    trainer.train(steps)
    return trainer


def test_ppo_cuts_a_rollout_into_as_many_minibatches_as_asked_even_where_they_do_not_divide():
    cfg = ppo_config(t_max=5, num_envs=2, ppo_minibatches=4)  # 10 samples: 3, 3, 2, 2 (chunk would give 3)
    actor = PPOLearner(make_config("two-agent", comm_map="holder"), cfg, 2, 2, torch.device("cpu"))
    batches = actor._minibatches(actor.rollout)
    assert sorted(len(indices) for indices, memory in batches) == [2, 2, 3, 3]
    assert torch.equal(torch.cat([indices for indices, _ in batches]).sort().values, torch.arange(10))


def test_a_ppo_update_takes_epochs_times_minibatches_steps_and_logs_its_terms():
    trainer = short_ppo(3, 64)
    assert isinstance(trainer.actor, PPOLearner) and trainer.pipeline is None
    assert isinstance(trainer.optimizer, torch.optim.Adam)
    adam_steps = {int(v["step"]) for v in trainer.optimizer.state_dict()["state"].values()}
    assert adam_steps == {4 * 2}  # one update: 4 epochs x 2 minibatches
    record = trainer.actor.learn(trainer.model, trainer.optimizer, 64, trainer.actor.rollout, lambda: torch.zeros(2))
    logged = {"loss/total", "loss/policy", "loss/value", "train/entropy", "train/approx_kl", "train/clip_fraction"}
    assert logged <= set(record)
    assert record["train/lr"] == pytest.approx(2.5e-4 * (1 - 64 / 1024))
    trainer.close()


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_ppo_runs_are_bit_identical_with_the_same_seed(precision):
    a, b, c = (short_ppo(s, 128, precision=precision) for s in (7, 7, 8))
    sa, sb, sc = a.model.state_dict(), b.model.state_dict(), c.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)
    assert_same_tree(a.optimizer.state_dict(), b.optimizer.state_dict())
    assert torch.equal(a.actor.shuffle.get_state(), b.actor.shuffle.get_state())


@pytest.mark.slow
def test_a_resumed_ppo_run_equals_an_uninterrupted_one(tmp_path):
    a = short_ppo(11, 256)
    b = short_ppo(11, 128)
    path = save_checkpoint(tmp_path / "b.pt", b.state_dict())
    b.close()
    torch.manual_seed(12345)  # whatever happens to the global generator in between
    c = short_ppo(11, 0)
    c.load_state_dict(load_checkpoint(path))
    assert c.step == 128
    c.train(256)
    sa, sc = a.model.state_dict(), c.model.state_dict()
    assert all(torch.equal(sa[k], sc[k]) for k in sa)
    assert_same_tree(a.optimizer.state_dict(), c.optimizer.state_dict())
    assert torch.equal(a.actor.shuffle.get_state(), c.actor.shuffle.get_state())
    assert np.array_equal(a.actor.env.current_obs(), c.actor.env.current_obs())


@pytest.mark.slow
@pytest.mark.usefixtures("one_thread")
def test_ppo_solves_a_tiny_game():
    """Measured on the AMD EPYC (fp32, one thread, beside two training runs): seeds 1-3 learn 154.8, 160.8 and
    153.2 per 50-step episode in 21-28 s; scripted 195, random ~14."""
    cfg = ppo_config(total_steps=20_480, num_envs=16, t_max=32, lr=1e-3, seed=1, precision="fp32")
    learned, ceiling, chance = learn_tiny_game(TINY, cfg, "PPO")
    assert learned > 0.6 * ceiling, (learned, ceiling, chance)


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"mode": "async"}, "invalid mode='async'"),
        ({"pipeline": "on"}, "invalid pipeline='on'"),
        ({"ppo_minibatches": 1000, "t_max": 4, "num_envs": 2}, "invalid ppo_minibatches=1000"),
        ({"ppo_clip": 0.0}, "invalid ppo_clip=0.0"),
        ({"gae_lambda": 1.5}, "invalid gae_lambda=1.5"),
        ({"loss_reduction": "sum"}, "invalid loss_reduction='sum'"),
    ],
)
def test_ppo_settings_that_cannot_work_are_refused_naming_the_value(changes, named):
    with pytest.raises(ConfigError, match=named.replace("(", r"\(").replace(".", r"\.")):
        ppo_config(**changes)


def test_adam_is_refused_in_async_mode():
    with pytest.raises(ConfigError, match="invalid optimizer='adam'"):
        LearnerConfig(mode="async", optimizer="adam")


def test_the_ppo_algos_bring_ppos_defaults_below_what_the_user_gives():
    from vmap_cli.store.config import resolve

    ppo = resolve(cli_values={"run": {"algo": "vmappo"}})
    assert ppo.learner.learner == "ppo" and ppo.game.comm_map == "holder"
    assert {k: getattr(ppo.learner, k) for k in PPO_DEFAULTS} == PPO_DEFAULTS
    mine = resolve(cli_values={"run": {"algo": "ppo"}, "learner": {"lr": 1e-3, "t_max": 64}})
    assert (mine.learner.lr, mine.learner.t_max, mine.learner.num_envs) == (1e-3, 64, 8)
    assert mine.game.comm_map == "none"
    a3c = resolve(cli_values={"run": {"algo": "a3c"}})
    assert (a3c.learner.learner, a3c.learner.lr, a3c.learner.optimizer) == ("a2c", 1e-3, "rmsprop")


@pytest.mark.parametrize("learner", ["a2c", "ppo"])
@pytest.mark.parametrize("algo", ["a3c", "vma3c", "ppo", "vmappo"])
def test_a_learner_beside_an_algo_is_taken_where_it_is_the_algos_and_refused_naming_both_where_not(algo, learner):
    from vmap_cli.store.config import resolve

    own = "ppo" if "ppo" in algo else "a2c"
    values = {"run": {"algo": algo}, "learner": {"learner": learner}}
    if learner == own:
        assert resolve(cli_values=values).learner.learner == learner
        return
    with pytest.raises(ConfigError, match=rf"invalid learner for algo {algo}='{learner}': {algo} learns with {own}"):
        resolve(cli_values=values)


def test_a_record_from_before_ppo_reads_as_an_a2c_run():
    from vmap_cli.store.config import Config
    from vmap_cli.store.record import with_added_settings

    config = Config.from_dict(with_added_settings(old_record_config()))
    assert config.learner.learner == "a2c" and config.learner.optimizer == "rmsprop"


def old_record_config() -> dict:
    """A config as a run of vmap before PPO recorded it: no learner, adam_eps, gae_lambda or ppo_* keys."""
    from vmap_cli.store.config import resolve

    data = resolve(cli_values={"run": {"algo": "vma3c"}}).to_dict()
    for key in ("learner", "adam_eps", "gae_lambda", "ppo_epochs", "ppo_minibatches", "ppo_clip"):
        del data["learner"][key]
    del data["learner"]["ppo_clip_value"], data["learner"]["normalize_advantages"]
    return data


def test_the_defaults_docs_learners_lists_for_ppo_are_what_algo_ppo_runs_with():
    """Every `--flag value` of the PPO column of docs/learners.md's table, and every switch it says is on
    (`off: --no-flag`), against the resolved config."""
    import re
    from pathlib import Path

    from vmap_cli.store.config import resolve

    text = (Path(__file__).parents[2] / "docs" / "learners.md").read_text()
    table = text[text.index("| setting | A3C (the paper) | PPO (CleanRL's ppo_atari) |") :].split("\n\n")[0]
    column = "\n".join(row.split("|")[3] for row in table.splitlines()[2:])
    given = re.findall(r"`--([a-z-]+) ([^`\s]+)`", column)
    switches = re.findall(r"off: `--no-([a-z-]+)`", column)
    assert len(given) == 13 and len(switches) == 2, (given, switches)
    learner = resolve(cli_values={"run": {"algo": "ppo"}}).learner
    for flag, value in given:
        default = getattr(learner, flag.replace("-", "_"))
        assert str(default) == value or (isinstance(default, float) and default == float(value)), (flag, default)
    for flag in switches:
        assert getattr(learner, flag.replace("-", "_")) is True, flag
