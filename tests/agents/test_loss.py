"""The VMA3C loss (SPEC section 3) and the n-step returns, against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.loss import a3c_loss, n_step_returns

torch.set_num_threads(1)
NAN = float("nan")
LN5 = math.log(5.0)


# -- the loss ---------------------------------------------------------------------------------

# M = 2 samples, N = 2 robots, 5 actions
LOGITS = np.array(
    [
        [[0.5, -1.0, 2.0, 0.0, 0.3], [1.5, 0.2, -0.7, 0.0, 0.9]],
        [[-0.2, 0.4, 0.1, 1.1, -2.0], [0.0, 0.0, 3.0, -1.0, 0.5]],
    ]
)
VALUES = np.array([0.8, -0.3])
ACTIONS = np.array([[2, 4], [1, 0]])
RETURNS = np.array([1.5, -1.0])
ALPHA, BETA = 0.7, 0.05


def by_hand(logits, values, actions, returns, alpha, beta):
    """Per-sample totals, written out with numpy: sum_i -log pi_i(a_i) A + alpha 1/2 (R - V)^2 - beta sum_i H_i."""
    z = logits - logits.max(axis=-1, keepdims=True)
    log_p = z - np.log(np.exp(z).sum(axis=-1, keepdims=True))
    p = np.exp(log_p)
    m, n, _ = logits.shape
    advantage = returns - values
    policy = np.array([-sum(log_p[s, i, actions[s, i]] for i in range(n)) * advantage[s] for s in range(m)])
    value = 0.5 * (returns - values) ** 2
    entropy = np.array([sum(-(p[s, i] * log_p[s, i]).sum() for i in range(n)) for s in range(m)])
    return policy + alpha * value - beta * entropy, policy, value, entropy


def tensors(requires_grad: bool = False):
    logits = torch.tensor(LOGITS, dtype=torch.float64, requires_grad=requires_grad)
    values = torch.tensor(VALUES, dtype=torch.float64, requires_grad=requires_grad)
    return logits, values, torch.tensor(ACTIONS), torch.tensor(RETURNS, dtype=torch.float64)


@pytest.mark.parametrize("reduction", ["sum", "mean"])
def test_loss_equals_the_hand_computed_value(reduction):
    per_sample, policy, value, entropy = by_hand(LOGITS, VALUES, ACTIONS, RETURNS, ALPHA, BETA)
    expected = per_sample.sum() if reduction == "sum" else per_sample.mean()
    logits, values, actions, returns = tensors()
    loss, terms = a3c_loss(logits, values, actions, returns, ALPHA, BETA, reduction)
    assert loss.shape == ()
    assert float(loss) == pytest.approx(expected, rel=1e-9)
    assert float(terms["loss/policy"]) == pytest.approx(policy.mean(), rel=1e-9)
    assert float(terms["loss/value"]) == pytest.approx(value.mean(), rel=1e-9)
    assert float(terms["train/entropy"]) == pytest.approx(entropy.mean(), rel=1e-9)
    assert float(terms["train/advantage"]) == pytest.approx((RETURNS - VALUES).mean(), rel=1e-9)


def test_sum_is_batch_size_times_mean():
    logits, values, actions, returns = tensors()
    total, _ = a3c_loss(logits, values, actions, returns, ALPHA, BETA, "sum")
    mean, _ = a3c_loss(logits, values, actions, returns, ALPHA, BETA, "mean")
    assert float(total) == pytest.approx(2 * float(mean), rel=1e-12)


def test_loss_literal_value_with_uniform_policies():
    """Uniform heads: log pi = -ln 5 for every action. A = (1, -1), so the policy terms cancel.

    total = 0 (policy) + 1 * (0.5 + 0.5) (critic) - 0.01 * (2 ln 5 + 2 ln 5) (entropy) = 1 - 0.04 ln 5.
    """
    logits = torch.zeros(2, 2, 5)
    values = torch.tensor([1.0, 0.0])
    returns = torch.tensor([2.0, -1.0])
    actions = torch.tensor([[0, 3], [4, 4]])
    loss, terms = a3c_loss(logits, values, actions, returns, 1.0, 0.01, "sum")
    assert float(loss) == pytest.approx(1.0 - 0.04 * LN5, rel=1e-6)
    assert float(terms["train/entropy"]) == pytest.approx(2 * LN5, rel=1e-6)


def test_the_advantage_is_not_differentiated():
    """With alpha = 0 and beta = 0 only the policy term is left: the values get no gradient."""
    logits, values, actions, returns = tensors(requires_grad=True)
    loss, _ = a3c_loss(logits, values, actions, returns, 0.0, 0.0, "sum")
    loss.backward()
    assert values.grad is None or torch.count_nonzero(values.grad) == 0
    # and the logits get exactly -A (onehot(a) - pi) per robot
    p = torch.softmax(torch.tensor(LOGITS), dim=-1).numpy()
    onehot = np.eye(5)[ACTIONS]
    expected = -(RETURNS - VALUES)[:, None, None] * (onehot - p)
    np.testing.assert_allclose(logits.grad.numpy(), expected, rtol=1e-9, atol=1e-12)


def test_the_values_get_only_the_critic_gradient():
    """dL/dV = -alpha (R - V): nothing flows from the policy term through A into V."""
    logits, values, actions, returns = tensors(requires_grad=True)
    loss, _ = a3c_loss(logits, values, actions, returns, ALPHA, BETA, "sum")
    loss.backward()
    np.testing.assert_allclose(values.grad.numpy(), -ALPHA * (RETURNS - VALUES), rtol=1e-9)
    mean_logits, mean_values, _, _ = tensors(requires_grad=True)
    loss, _ = a3c_loss(mean_logits, mean_values, actions, returns, ALPHA, BETA, "mean")
    loss.backward()
    np.testing.assert_allclose(mean_values.grad.numpy(), -ALPHA * (RETURNS - VALUES) / 2, rtol=1e-9)


# -- the entropy's sign -----------------------------------------------------------------------


def entropy_only_loss(logits: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """Advantage 0 and alpha 0: only -beta H is left."""
    m, n, _ = logits.shape
    values = torch.zeros(m)
    return a3c_loss(logits, values, torch.zeros(m, n, dtype=torch.long), values.clone(), 0.0, 0.01, "sum")


def test_uniform_logits_have_entropy_n_ln5():
    for n in (1, 2, 3):
        _, terms = entropy_only_loss(torch.zeros(4, n, 5))
        assert float(terms["train/entropy"]) == pytest.approx(n * LN5, rel=1e-6)


def test_more_entropy_gives_a_lower_loss():
    peaked = torch.tensor([[[4.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 3.0, 0.0, 0.0]]])
    flatter = peaked / 4
    uniform = torch.zeros_like(peaked)
    losses, entropies = [], []
    for logits in (peaked, flatter, uniform):
        loss, terms = entropy_only_loss(logits)
        losses.append(float(loss))
        entropies.append(float(terms["train/entropy"]))
    assert entropies[0] < entropies[1] < entropies[2]
    assert losses[0] > losses[1] > losses[2]
    assert losses[2] == pytest.approx(-0.01 * 2 * LN5, rel=1e-6)


def test_a_gradient_step_on_the_entropy_term_increases_entropy():
    logits = torch.tensor([[[4.0, 0.0, 1.0, 0.0, -1.0], [0.0, 2.0, 3.0, 0.0, 0.0]]], requires_grad=True)
    loss, terms = entropy_only_loss(logits)
    loss.backward()
    with torch.no_grad():
        stepped = logits - 10.0 * logits.grad
    _, after = entropy_only_loss(stepped)
    assert float(after["train/entropy"]) > float(terms["train/entropy"])


# -- the n-step returns -----------------------------------------------------------------------


def returns_of(rewards, bootstrap, last_value, gamma):
    """The returns with ``bootstrap`` written as NaN where the episode goes on, a value where it ended."""
    r = torch.tensor(rewards, dtype=torch.float64).reshape(len(rewards), -1)
    given = torch.tensor(bootstrap, dtype=torch.float64).reshape(len(bootstrap), -1)
    ended = ~torch.isnan(given)
    b = torch.nan_to_num(given, nan=0.0)
    v = torch.tensor(np.atleast_1d(last_value), dtype=torch.float64)
    r_before, b_before = r.clone(), b.clone()
    out = n_step_returns(r, ended, b, v, gamma)
    assert out.shape == r.shape and out.dtype == r.dtype
    assert torch.equal(r, r_before) and torch.equal(b, b_before)  # inputs untouched
    return out[:, 0].tolist() if out.shape[1] == 1 else out.numpy()


def test_a_nan_value_at_an_episode_end_is_not_read_as_the_episode_going_on():
    """A diverged critic's NaN at a truncation must poison that episode's returns, not join it to the next."""
    r = torch.tensor([[1.0], [2.0], [3.0]])
    ended = torch.tensor([[False], [True], [False]])
    bootstrap = torch.tensor([[0.0], [float("nan")], [0.0]])
    out = n_step_returns(r, ended, bootstrap, torch.tensor([10.0]), 0.9)
    assert torch.isnan(out[0, 0]) and torch.isnan(out[1, 0])
    assert out[2, 0].item() == pytest.approx(12.0)  # the next episode is untouched


def test_returns_without_an_episode_end_bootstrap_from_the_last_value():
    # R2 = 3 + .9 * 10 = 12, R1 = 2 + .9 * 12 = 12.8, R0 = 1 + .9 * 12.8 = 12.52
    out = returns_of([1.0, 2.0, 3.0], [NAN, NAN, NAN], 10.0, 0.9)
    assert out == pytest.approx([12.52, 12.8, 12.0])


def test_truncation_bootstraps_from_the_final_observations_value():
    # truncated at t=1 with V(final obs) = 5: R1 = 2 + .9 * 5 = 6.5, R0 = 1 + .9 * 6.5 = 6.85;
    # step 2 belongs to the next episode: R2 = 3 + .9 * 10 = 12 (not chained into R1)
    out = returns_of([1.0, 2.0, 3.0], [NAN, 5.0, NAN], 10.0, 0.9)
    assert out == pytest.approx([6.85, 6.5, 12.0])


def test_terminal_bootstraps_from_zero():
    # R1 = 2 + .9 * 0 = 2, R0 = 1 + .9 * 2 = 2.8, R2 = 12 (new episode)
    out = returns_of([1.0, 2.0, 3.0], [NAN, 0.0, NAN], 10.0, 0.9)
    assert out == pytest.approx([2.8, 2.0, 12.0])


def test_an_end_at_the_last_step_ignores_the_last_value():
    # truncated at t=2 with V(final) = 4: R2 = 3 + .5 * 4 = 5, R1 = 2 + 2.5, R0 = 1 + .5 * 4.5
    out = returns_of([1.0, 2.0, 3.0], [NAN, NAN, 4.0], 1000.0, 0.5)
    assert out == pytest.approx([3.25, 4.5, 5.0])


def test_gamma_one_sums_the_rewards():
    assert returns_of([1.0, 2.0, 3.0], [NAN, NAN, NAN], 10.0, 1.0) == pytest.approx([16.0, 15.0, 13.0])
    assert returns_of([1.0, 2.0, 3.0], [NAN, 0.0, NAN], 10.0, 1.0) == pytest.approx([3.0, 2.0, 13.0])


def test_two_episode_ends_in_one_rollout_and_a_batch_of_games():
    """T = 5, three games side by side: each column is its own chain."""
    g = 0.9
    rewards = np.array([[1, 0, 2], [0, 1, 0], [1, 0, 0], [0, 0, 1], [2, 1, 0]], dtype=float)
    bootstrap = np.full((5, 3), NAN)
    bootstrap[1, 0] = 3.0  # game 0: truncated at t=1 ...
    bootstrap[3, 0] = 0.0  # ... and terminal at t=3
    bootstrap[4, 1] = -2.0  # game 1: truncated at the last step
    last = np.array([10.0, 7.0, -1.0])
    out = returns_of(rewards, bootstrap, last, g)
    expected = np.zeros((5, 3))
    # game 0
    expected[4, 0] = 2 + g * 10
    expected[3, 0] = 0 + g * 0
    expected[2, 0] = 1 + g * expected[3, 0]
    expected[1, 0] = 0 + g * 3
    expected[0, 0] = 1 + g * expected[1, 0]
    # game 1
    expected[4, 1] = 1 + g * -2
    for t in (3, 2, 1, 0):
        expected[t, 1] = rewards[t, 1] + g * expected[t + 1, 1]
    # game 2: no end
    running = -1.0
    for t in (4, 3, 2, 1, 0):
        running = rewards[t, 2] + g * running
        expected[t, 2] = running
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_logged_terms_add_up_to_the_logged_total():
    """The logged terms are per-sample means, whatever the reduction, so they add up."""
    torch.manual_seed(0)
    logits, values = torch.randn(6, 2, 5), torch.randn(6)
    actions, returns = torch.randint(0, 5, (6, 2)), torch.randn(6)
    for reduction in ("sum", "mean"):
        total, terms = a3c_loss(logits, values, actions, returns, 2.0, 0.01, reduction)
        combined = terms["loss/policy"] + 2.0 * terms["loss/value"] - 0.01 * terms["train/entropy"]
        torch.testing.assert_close(terms["loss/total"], combined)
        torch.testing.assert_close(terms["loss/total"] * (6 if reduction == "sum" else 1), total.detach())
