"""The learner end to end: gradient steps, rollouts, a tiny game solved, determinism, async, evaluation."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY, assert_same_tree, learn_tiny_game
from torch import nn

from agents.config import LearnerConfig
from agents.evaluate import evaluate, model_policy, random_policy, scripted_policy
from agents.learner import ActorLearner, annealed_lr, apply_gradients
from agents.loss import a3c_loss, n_step_returns
from agents.network import make_model
from agents.precision import autocast
from agents.sync import SyncTrainer
from envs.config import STATUS_CODES, make_config
from envs.observe import observation_shape
from envs.optimum import optimum

pytestmark = pytest.mark.slow  # trains, or starts processes

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]


def params(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


# -- one gradient step ------------------------------------------------------------------------


def linear_setup(scale: float):
    torch.manual_seed(0)
    model = nn.Linear(3, 2)
    x = torch.tensor([[1.0, 2.0, 3.0]])
    loss = scale * model(x).sum()
    # d loss / d weight = scale * x per output row, d loss / d bias = scale
    grads = [torch.full((2, 3), scale) * x, torch.full((2,), scale)]
    norm = scale * math.sqrt(2 * (1 + 4 + 9) + 2)
    return model, loss, grads, norm


def test_apply_gradients_clips_a_huge_gradient_to_the_max_norm():
    cfg = LearnerConfig(max_grad_norm=1.5)
    model, loss, grads, norm = linear_setup(1e6)
    before = [p.detach().clone() for p in model.parameters()]
    sgd = torch.optim.SGD(model.parameters(), lr=1.0)
    returned = apply_gradients(model, sgd, loss, cfg)
    assert returned == pytest.approx(norm, rel=1e-5)  # the norm before clipping
    moves = [p.detach() - b for p, b in zip(model.parameters(), before, strict=True)]
    for move, g in zip(moves, grads, strict=True):
        torch.testing.assert_close(move, -g * (1.5 / norm), rtol=1e-4, atol=1e-7)
    assert math.sqrt(sum(float(m.pow(2).sum()) for m in moves)) == pytest.approx(1.5, rel=1e-4)


def test_apply_gradients_leaves_a_small_gradient_alone_and_ignores_stale_grads():
    cfg = LearnerConfig(max_grad_norm=40.0)
    model, loss, grads, norm = linear_setup(0.01)
    for p in model.parameters():
        p.grad = torch.full_like(p, 1e3)  # left over from elsewhere: must not be added in
    before = [p.detach().clone() for p in model.parameters()]
    returned = apply_gradients(model, torch.optim.SGD(model.parameters(), lr=1.0), loss, cfg)
    assert returned == pytest.approx(norm, rel=1e-5)
    for p, b, g in zip(model.parameters(), before, grads, strict=True):
        torch.testing.assert_close(p.detach() - b, -g, rtol=1e-4, atol=1e-7)


def test_apply_gradients_clips_the_real_models_grads():
    """With the paper's RMSProp on the real network: after clipping the global norm is <= max_grad_norm."""
    game = make_config("two-agent", observation="grid")
    cfg = LearnerConfig(max_grad_norm=2.0)
    model = make_model(game)
    obs = torch.randint(0, 2, (3, *observation_shape(game)), dtype=torch.uint8)
    logits, value = model(obs)
    loss = 1e4 * (logits.pow(2).sum() + value.pow(2).sum())
    captured = {}

    class Spy(torch.optim.RMSprop):
        def step(self, closure=None):
            captured["norm"] = math.sqrt(sum(float(p.grad.pow(2).sum()) for p in model.parameters()))
            return super().step(closure)

    pre = apply_gradients(model, Spy(model.parameters(), lr=1e-3, alpha=0.99, eps=0.1), loss, cfg)
    assert pre > 2.0
    assert captured["norm"] <= 2.0 * (1 + 1e-5)


def test_the_learning_rate_anneals_linearly_to_zero():
    cfg = LearnerConfig(lr=1e-3, total_steps=1000)
    assert annealed_lr(cfg, 0) == pytest.approx(1e-3)
    assert annealed_lr(cfg, 250) == pytest.approx(7.5e-4)
    assert annealed_lr(cfg, 1000) == 0.0
    assert annealed_lr(cfg, 5000) == 0.0
    assert annealed_lr(cfg.replace(lr_anneal=False), 900) == pytest.approx(1e-3)


# -- a rollout --------------------------------------------------------------------------------


def recording(actor: ActorLearner, reward_offset: float = 0.0) -> list:
    """Wrap the actor's env.step: keep every step's raw (offset) team reward and its info."""
    seen = []
    step = actor.env.step

    def wrapped(actions):
        obs, reward, terminated, truncated, info = step(actions)
        reward = reward + reward_offset
        seen.append((reward.copy(), truncated.copy(), info))
        return obs, reward, terminated, truncated, info

    actor.env.step = wrapped
    return seen


def test_collect_bootstraps_truncations_from_the_final_observations_value():
    game = TINY.replace(max_steps=3)
    cfg = LearnerConfig(t_max=5, num_envs=2, stagger=False, reward_clip=None, precision="fp32")  # exact sums
    torch.manual_seed(0)
    model = make_model(game)
    actor = ActorLearner(game, cfg, 2, seed=4, device=torch.device("cpu"))
    seen = recording(actor)
    actor.collect(model, actor.rollout)
    ro = actor.rollout
    ended = torch.tensor(np.stack([truncated for _, truncated, _ in seen]))
    assert ended[2].all() and ended.sum() == 2  # steps 3 of both games end their episodes
    assert torch.equal(ro.ended, ended)
    final = torch.from_numpy(np.stack(seen[2][2]["final_obs"]))
    with torch.no_grad():
        expected = model(final)[1]
    torch.testing.assert_close(ro.bootstrap[2], expected)
    assert len(actor.take_episode_rewards()) == 2 and actor.take_episode_rewards() == []
    # the returns chain steps 0-2 into step 2's bootstrap and steps 3-4 into V(s_T), by hand:
    with torch.no_grad():
        last = model(torch.from_numpy(actor.env.current_obs().copy()))[1]
    gamma = cfg.gamma
    expected_returns = torch.zeros(5, 2)
    for g in range(2):
        expected_returns[4, g] = ro.rewards[4, g] + gamma * last[g]
        expected_returns[3, g] = ro.rewards[3, g] + gamma * expected_returns[4, g]
        expected_returns[2, g] = ro.rewards[2, g] + gamma * ro.bootstrap[2, g]
        expected_returns[1, g] = ro.rewards[1, g] + gamma * expected_returns[2, g]
        expected_returns[0, g] = ro.rewards[0, g] + gamma * expected_returns[1, g]
    torch.testing.assert_close(n_step_returns(ro.rewards, ro.ended, ro.bootstrap, last, gamma), expected_returns)
    # the loss pairs sample (t, g) with return (t, g): time-major on both sides
    loss, terms = actor.loss(model, actor.rollout, partial(actor.value, model, actor.obs_tensor()))
    logits, values = model(ro.obs.flatten(0, 1))
    expected, _ = a3c_loss(logits, values, ro.actions.flatten(0, 1), expected_returns.flatten(), 1.0, 0.01, "sum")
    torch.testing.assert_close(loss, expected)
    assert set(terms) == {"loss/total", "loss/policy", "loss/value", "train/entropy", "train/advantage"}


@pytest.mark.parametrize("clip", [1.0, None])
def test_reward_clipping_clips_the_team_reward_of_a_step(clip):
    cfg = LearnerConfig(t_max=4, num_envs=3, stagger=False, reward_clip=clip)
    actor = ActorLearner(TINY, cfg, 3, seed=0, device=torch.device("cpu"))
    seen = recording(actor, reward_offset=25.0)  # a team reward far above the clip
    actor.collect(make_model(TINY), actor.rollout)
    raw = np.stack([r for r, _, _ in seen]).astype(np.float32)
    expected = raw if clip is None else np.clip(raw, -clip, clip)
    np.testing.assert_array_equal(actor.rollout.rewards.numpy(), expected)


def test_stagger_starts_the_games_at_different_steps():
    cfg = LearnerConfig(num_envs=8, stagger=True)
    actor = ActorLearner(TINY, cfg, 8, seed=0, device=torch.device("cpu"))
    steps = actor.env.game.engine.t
    assert len(set(steps.tolist())) > 3
    assert (steps >= 0).all() and (steps < TINY.max_steps).all()
    flat = ActorLearner(TINY, cfg.replace(stagger=False), 8, seed=0, device=torch.device("cpu"))
    assert (flat.env.game.engine.t == 0).all()


# -- the sync runner --------------------------------------------------------------------------


def test_sync_trainer_runs_to_the_budget_and_reports_metrics():
    cfg = LearnerConfig(total_steps=200, num_envs=4, t_max=5, seed=0)
    trainer = SyncTrainer(TINY.replace(max_steps=10), cfg)
    before = params(trainer.model)
    seen = []
    trainer.train(10_000, lambda step, m: seen.append((step, m)))  # capped at total_steps
    assert trainer.step == 200 and trainer.updates == 10
    assert [s for s, _ in seen] == list(range(20, 201, 20))
    keys = {"loss/total", "loss/policy", "loss/value", "train/entropy", "train/grad_norm", "train/lr"}
    assert keys <= set(seen[0][1])
    lrs = [m["train/lr"] for _, m in seen]
    assert lrs[0] == pytest.approx(1e-3) and all(a > b for a, b in zip(lrs, lrs[1:], strict=False))
    assert any("train/episode_reward" in m for _, m in seen)
    assert any(not torch.equal(before[k], v) for k, v in trainer.model.state_dict().items())
    trainer.close()


def test_a_learner_solves_a_tiny_game():
    """Measured (seeds 1-10, 40k steps, lr 5e-3, fp32): 134-160 per 50-step episode; scripted 195, random ~14."""
    cfg = LearnerConfig(total_steps=40_000, num_envs=16, lr=5e-3, seed=1, precision="fp32")  # whatever the CPU
    learned, ceiling, chance = learn_tiny_game(TINY, cfg, "A2C")
    assert ceiling >= 150 and chance < 40
    assert learned > 0.6 * ceiling, (learned, ceiling, chance)
    assert learned > 4 * chance


@pytest.mark.usefixtures("one_thread")
def test_a_learner_reading_the_statuses_as_numbers_solves_a_tiny_game():
    """The same settings with the pick-up robot's status as a one-hot vector beside the planes (``vector``). Measured
    on the AMD EPYC (fp32, one thread, beside two training runs): 160.0 per 50-step episode in 33 s."""
    cfg = LearnerConfig(total_steps=40_000, num_envs=16, lr=5e-3, seed=1, precision="fp32")
    game = TINY.replace(comm_map="vector")
    assert make_model(game).status_inputs == game.n_mapped * len(STATUS_CODES) == 4
    learned, ceiling, chance = learn_tiny_game(game, cfg, "A2C, vector")
    assert learned > 0.6 * ceiling, (learned, ceiling, chance)


def short_run(seed: int, steps: int = 100, precision: str = "auto", comm_map: str = "holder") -> SyncTrainer:
    game = make_config("two-agent", comm_map=comm_map, error_rate=0.05)
    cfg = LearnerConfig(total_steps=1000, num_envs=2, t_max=5, seed=seed, precision=precision)
    trainer = SyncTrainer(game, cfg)
    trainer.train(steps)
    return trainer


@pytest.mark.parametrize(("precision", "comm_map"), [("fp32", "holder"), ("bf16", "holder"), ("fp32", "vector")])
def test_sync_runs_are_bit_identical_with_the_same_seed(precision, comm_map):
    a, b, c = (short_run(seed, precision=precision, comm_map=comm_map) for seed in (7, 7, 8))
    assert a.updates == b.updates == 10
    sa, sb, sc = a.model.state_dict(), b.model.state_dict(), c.model.state_dict()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)
    assert_same_tree(a.optimizer.state_dict(), b.optimizer.state_dict())
    assert_same_tree(a.actor.env.state_dict(), b.actor.env.state_dict())


def test_a_sync_trainer_takes_the_networks_it_is_given(monkeypatch):
    """bench/train_speed.py's variants: a learning model of another layout, and acting with it itself (no copy)."""
    game = make_config("two-agent", error_rate=0.05)
    cfg = LearnerConfig(total_steps=1000, num_envs=2, t_max=5, seed=3, precision="fp32", pipeline="off")
    model = make_model(game, channels_last=False)
    trainer = SyncTrainer(game, cfg, model=model, acting=model)
    assert trainer.model is model and trainer.actor.acting is model and not model.channels_last
    copies = []
    monkeypatch.setattr(type(model), "load_state_dict", lambda self, *a, **k: copies.append(self))
    before = params(model)
    trainer.train(20)
    assert trainer.updates == 2 and copies == []  # acting with the learning model: nothing to sync
    assert any(not torch.equal(before[k], v) for k, v in model.state_dict().items())
    trainer.close()
    with pytest.raises(ValueError, match="pipelining needs an acting copy"):
        SyncTrainer(game, cfg.replace(pipeline="on"), model=model, acting=model)


# -- the async runner -------------------------------------------------------------------------

ASYNC_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import torch
    from agents.async_ import AsyncTrainer
    from agents.checkpoint import load_checkpoint, save_checkpoint
    from agents.config import LearnerConfig
    from envs.config import make_config


    def changed(a, b):
        return any(not torch.equal(a[k], b[k]) for k in a)


    def main(folder):
        torch.set_num_threads(1)
        game = make_config("two-agent", observation="grid", max_steps=40)
        cfg = LearnerConfig(mode="async", workers=2, num_envs=2, total_steps=2000, seed=3)
        out = {}
        trainer = AsyncTrainer(game, cfg)
        before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
        seen = []
        trainer.train(300, lambda step, m: seen.append((step, m)))
        out["step"] = trainer.step
        out["updates"] = trainer.updates
        out["changed"] = changed(before, trainer.model.state_dict())
        out["hook_calls"] = len(seen)
        out["hook_keys"] = sorted(set().union(*(m for _, m in seen))) if seen else []
        out["workers_seen"] = sorted({int(m["train/worker"]) for _, m in seen})
        out["hook_steps"] = [s for s, _ in seen]
        out["finite"] = all(v == v for _, m in seen for v in m.values())
        # the RMSProp statistics are shared: the parent sees the workers' updates
        stats = list(trainer.optimizer.state.values())
        out["rms_steps"] = sorted({int(s["step"]) for s in stats})
        out["rms_nonzero"] = all(bool(s["square_avg"].abs().sum() > 0) for s in stats)
        path = save_checkpoint(f"{folder}/async.pt", trainer.state_dict())
        saved = {k: v.clone() for k, v in trainer.model.state_dict().items()}
        procs = list(trainer._procs)
        trainer.close()
        out["alive_after_close"] = [p.is_alive() for p in procs]

        again = AsyncTrainer(game, cfg.replace(workers=1, num_envs=1))  # one worker: one spawn less
        again.load_state_dict(load_checkpoint(path))
        out["resumed_step"] = again.step
        out["resumed_updates"] = again.updates
        out["resumed_equal"] = not changed(saved, again.model.state_dict())
        a, b = trainer.optimizer.state_dict()["state"], again.optimizer.state_dict()["state"]
        out["optimizer_equal"] = all(torch.equal(a[i][k], b[i][k]) for i in a for k in a[i])
        again.train(again.step + 100)
        out["continued_step"] = again.step
        out["continued_changed"] = changed(saved, again.model.state_dict())
        procs = list(again._procs)
        again.close()
        out["alive_after_close_2"] = [p.is_alive() for p in procs]
        print("RESULT " + json.dumps(out))


    if __name__ == "__main__":
        main(sys.argv[1])
    """
)


def test_async_trainer_smoke(tmp_path):
    """Two Hogwild workers, a few hundred steps, a checkpoint round trip: in a subprocess that cannot hang."""
    script = tmp_path / "async_smoke.py"
    script.write_text(ASYNC_SCRIPT)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "VMAP_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the workers die with it on a timeout
    )
    try:
        stdout, stderr = proc.communicate(timeout=150)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        pytest.fail(f"the async run hung (killed after 150 s)\n{stdout}\n{stderr[-3000:]}")
    assert proc.returncode == 0, stderr[-3000:]
    (line,) = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")]
    out = json.loads(line.removeprefix("RESULT "))
    assert out["step"] >= 300
    assert out["step"] == 5 * out["updates"]  # each update: t_max 5 x 1 game per worker
    assert out["changed"]
    assert out["hook_calls"] == out["updates"] > 0
    assert {"loss/total", "loss/policy", "loss/value", "train/entropy", "train/grad_norm", "train/lr"} <= set(
        out["hook_keys"]
    )
    assert out["workers_seen"] == [0, 1]
    assert max(out["hook_steps"]) == out["step"]
    assert out["finite"]
    assert out["rms_nonzero"]
    assert 0 < min(out["rms_steps"]) <= max(out["rms_steps"]) <= out["updates"]  # Hogwild may lose a count
    assert out["alive_after_close"] == [False, False]
    assert out["resumed_step"] == out["step"] and out["resumed_updates"] == out["updates"]
    assert out["resumed_equal"] and out["optimizer_equal"]
    assert out["continued_step"] >= out["step"] + 100
    assert out["continued_changed"]
    assert out["alive_after_close_2"] == [False]


def test_async_trainer_refuses_a_gpu_device():
    with pytest.raises(ValueError, match="device"):
        from agents.async_ import AsyncTrainer

        AsyncTrainer(TINY, LearnerConfig(mode="async", device="cuda"))


# -- evaluation -------------------------------------------------------------------------------


def test_evaluate_statistics_are_consistent():
    game = make_config("two-agent", observation="grid", error_rate=0.05, max_steps=30)
    result = evaluate(game, lambda env: random_policy(env, 3), steps=100, seed=2)
    assert result.episodes == 100 // 30 == len(result.episode_rewards)
    rewards = np.array(result.episode_rewards)
    assert result.mean == pytest.approx(rewards.mean())
    assert result.stderr == pytest.approx(rewards.std(ddof=1) / math.sqrt(3))
    assert len(result.agent_means) == game.n_robots
    assert sum(result.agent_means) == pytest.approx(result.mean)
    summary = result.summary()
    assert summary["episodes"] == 3 and summary["mean"] == result.mean
    assert result.frames == [] and result.observations == []
    with pytest.raises(ValueError, match="steps"):
        evaluate(game, lambda env: random_policy(env, 3), steps=29)


def test_an_evaluation_is_seeded_in_both_modes():
    game = make_config("two-agent", observation="grid", max_steps=20)
    model = make_model(game)
    for greedy in (False, True):
        result = evaluate(game, lambda env, g=greedy: model_policy(model, torch.device("cpu"), g, 0), steps=40)
        again = evaluate(game, lambda env, g=greedy: model_policy(model, torch.device("cpu"), g, 0), steps=40)
        assert result.episodes == 2
        assert result.episode_rewards == again.episode_rewards  # seeded: the same evaluation twice


def test_greedy_evaluation_plays_the_argmax_and_sampling_does_not():
    """Game 0's recorded actions against the heads' argmax on the recorded observations."""
    game = make_config("two-agent", observation="grid", max_steps=50)
    torch.manual_seed(0)
    model = make_model(game)

    def played(greedy: bool, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        result = evaluate(game, lambda env: model_policy(model, torch.device("cpu"), greedy, seed), 50, record=True)
        with torch.no_grad():
            logits, _ = model(torch.from_numpy(np.stack(result.observations[:-1])))
        return torch.tensor(result.actions), logits.argmax(dim=-1)

    actions, argmax = played(True, seed=0)
    assert torch.equal(actions, argmax)  # every step of the episode, every robot
    assert torch.equal(played(True, seed=7)[0], actions)  # greedy ignores the sampling seed
    sampled, argmax = played(False, seed=0)
    assert (sampled != argmax).float().mean() > 0.3  # an untrained model's heads are near uniform over 5 actions


def test_the_scripted_evaluation_at_er_0_is_one_bottle_from_the_optimum_at_most():
    """The evaluation's 2 episodes, each within 10 of the exact best from the start it drew (envs.optimum)."""
    game = make_config("two-agent", observation="grid", error_rate=0.0)
    result = evaluate(game, scripted_policy, steps=400)
    assert result.episodes == 2
    bound = optimum(game, "removed")
    assert all(bound.low - 10 <= r <= bound.high for r in result.episode_rewards), result.episode_rewards
    assert result.mean <= bound.mean + 10


def test_evaluate_records_game_0():
    game = make_config("two-agent", comm_map="separate", error_rate=0.1, max_steps=20)
    result = evaluate(game, scripted_policy, steps=40, record=True)
    assert result.episodes == 2
    assert len(result.frames) == len(result.observations) == len(result.statuses) == 21
    assert len(result.actions) == 20
    assert all(f.ndim == 3 and f.shape[2] == 3 and f.dtype == np.uint8 for f in result.frames)
    assert all(o.shape == observation_shape(game) for o in result.observations)
    assert all(len(s) == game.n_robots for s in result.statuses)
    assert all(len(a) == game.n_robots for a in result.actions)
    assert not np.array_equal(result.observations[0], result.observations[-1])


def test_bf16_autocast_gives_the_fp32_outputs_and_gradient_within_bf16_rounding():
    """The same rollout in both precisions (pixels, holder): outputs within 2 %, the gradient's direction kept."""
    game = make_config("two-agent")
    torch.manual_seed(0)
    model = make_model(game)
    actor = ActorLearner(game, LearnerConfig(num_envs=4, stagger=False, precision="fp32"), 4, 3, torch.device("cpu"))
    actor.collect(model, actor.rollout)
    obs, _ = actor.rollout.flat()
    outputs, grads = {}, {}
    for precision in ("fp32", "bf16"):
        actor.precision = precision
        with torch.no_grad(), autocast(precision, torch.device("cpu")):  # the learner's own context
            outputs[precision] = [t.float() for t in model(obs)]
        model.zero_grad()
        actor.loss(model, actor.rollout, partial(actor.value, model, actor.obs_tensor()))[0].backward()
        grads[precision] = torch.cat([p.grad.flatten() for p in model.parameters()])
    for exact, rounded in zip(outputs["fp32"], outputs["bf16"], strict=True):
        assert (exact - rounded).abs().max() <= 0.02 * exact.abs().max()
        assert not torch.equal(exact, rounded)  # autocast did run in bf16
    assert not torch.equal(grads["fp32"], grads["bf16"])  # the learner's loss did run in bf16
    cosine = torch.nn.functional.cosine_similarity(grads["fp32"], grads["bf16"], dim=0)
    assert cosine > 0.99, cosine


def test_rmsprop_tf_puts_epsilon_inside_the_root_and_starts_the_mean_square_at_one():
    from agents.async_ import share_optimizer_state
    from agents.optim import RMSpropTF

    p = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    opt = RMSpropTF([p], lr=0.1, alpha=0.9, eps=0.1)
    ms, value = torch.ones(2), p.detach().clone()
    for g in (torch.tensor([0.5, 1.0]), torch.tensor([-0.2, 3.0])):
        p.grad = g.clone()
        opt.step()
        ms = 0.9 * ms + 0.1 * g * g  # by hand: TF1's update
        value = value - 0.1 * g / torch.sqrt(ms + 0.1)
        torch.testing.assert_close(p.detach(), value)
    assert int(opt.state[p]["step"]) == 2
    fresh = RMSpropTF([torch.nn.Parameter(torch.zeros(3))], lr=0.1)
    share_optimizer_state(fresh)  # Hogwild: the state made up front, in shared memory, from 1
    (state,) = fresh.state.values()
    assert torch.equal(state["square_avg"], torch.ones(3)) and state["square_avg"].is_shared()
    cfg = LearnerConfig(optimizer="rmsprop-tf")
    assert isinstance(SyncTrainer(TINY, cfg.replace(num_envs=2)).optimizer, RMSpropTF)


def test_reward_scale_multiplies_the_team_reward_before_clipping():
    cfg = LearnerConfig(t_max=4, num_envs=3, stagger=False, reward_clip=1.0, reward_scale=0.1)
    actor = ActorLearner(TINY, cfg, 3, seed=0, device=torch.device("cpu"))
    seen = recording(actor, reward_offset=25.0)
    actor.collect(make_model(TINY), actor.rollout)
    raw = np.stack([r for r, _, _ in seen]).astype(np.float32)
    np.testing.assert_allclose(actor.rollout.rewards.numpy(), np.clip(raw * 0.1, -1, 1), rtol=1e-6)
