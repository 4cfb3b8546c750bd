"""--memory lstm: the unrolled pass against step-by-step play, the state through rollouts, checkpoints and
evaluations, determinism, resume equal to uninterrupted (A2C and PPO), a tiny-game learning test."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import TINY, assert_same_tree, learn_tiny_game, play_step_by_step

from agents.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from agents.config import PPO_DEFAULTS, LearnerConfig
from agents.evaluate import evaluate, model_policy
from agents.learner import ActorLearner
from agents.loss import a3c_loss, n_step_returns
from agents.network import make_acting_model, make_model
from agents.policy import load_policy
from agents.ppo import PPOLearner
from agents.precision import autocast, resolve_pipeline
from agents.sync import SyncTrainer
from envs.config import make_config
from envs.validation import ConfigError

torch.set_num_threads(1)
GAME = make_config("two-agent", comm_map="holder", error_rate=0.05, max_steps=12)
"""Episodes of 12 steps, so that a rollout of a few steps crosses episode ends."""
PARTIAL = make_config("three-agent", observation="grid", observation_radius=1, error_rate=0.05, max_steps=12)
"""Each robot its own window, and its own memory."""
CPU = torch.device("cpu")


def observations(steps: int, games: int, seed: int = 0) -> torch.Tensor:
    """Real frames of ``GAME`` (random play), (steps, games, ...) uint8."""
    env = ActorLearner(GAME, LearnerConfig(precision="fp32", stagger=False), games, seed, CPU).env
    rng = np.random.default_rng(seed)
    frames = [env.reset(seed=seed)[0]]
    for _ in range(steps - 1):
        frames.append(env.step(rng.integers(0, 5, size=(games, GAME.n_robots)))[0].copy())
    return torch.from_numpy(np.stack(frames))


# -- the network ---------------------------------------------------------------------------------


def test_the_unrolled_pass_equals_playing_step_by_step_with_the_state_reset_where_an_episode_ended():
    torch.manual_seed(0)
    model = make_model(GAME, memory="lstm")
    obs = observations(5, 3)
    ended = torch.zeros(5, 3, dtype=torch.bool)
    ended[1, 0] = ended[3, 2] = True
    start = torch.randn(2, 3, 256)
    logits, values = model.unroll(obs.flatten(0, 1), start, ended)
    step_logits, step_values, _ = play_step_by_step(model, obs, start, ended)
    assert torch.allclose(logits, step_logits, atol=1e-6)
    assert torch.allclose(values, step_values, atol=1e-6)
    # after game 0's end its outputs are those of an empty memory, whatever came before
    fresh_logits, _, _ = model.step(obs[2, :1], model.initial_state(1))
    assert torch.allclose(logits.view(5, 3, 2, 5)[2, 0], fresh_logits[0], atol=1e-6)


def test_with_partial_views_each_robot_has_its_own_state_and_the_unrolled_pass_equals_step_by_step_play():
    torch.manual_seed(2)
    game = PARTIAL
    model = make_model(game, memory="lstm")
    actor = ActorLearner(game, LearnerConfig(precision="fp32", memory="lstm", t_max=8, num_envs=2), 2, 0, CPU)
    actor.acting.load_state_dict(model.state_dict())
    actor.collect(actor.acting, actor.rollout)
    ro = actor.rollout
    assert actor.memory.shape == (2, 2, 3, 256) and ro.ended.any()
    assert not torch.equal(actor.memory[:, :, 0], actor.memory[:, :, 1])  # one state a robot
    logits, values = model.unroll(ro.obs.flatten(0, 1), ro.initial_memory, ro.ended)
    step_logits, step_values, state = play_step_by_step(model, ro.obs, ro.initial_memory, ro.ended)
    assert torch.allclose(logits, step_logits, atol=1e-6)
    assert torch.allclose(values, step_values, atol=1e-6)
    assert torch.allclose(state, actor.memory, atol=1e-6)


def test_the_memory_changes_what_the_network_does_and_carries_gradients_back_through_time():
    torch.manual_seed(1)
    model = make_model(GAME, memory="lstm")
    obs = observations(4, 2).float().requires_grad_()
    zero = model.initial_state(2)
    a, _, state = model.step(obs[0], zero)
    b, _, _ = model.step(obs[0], state)
    assert not torch.allclose(a, b)
    ended = torch.zeros(4, 2, dtype=torch.bool)
    ended[1, 1] = True  # game 1's episode ends between its first step and its last
    logits, _ = model.unroll(obs.flatten(0, 1), zero, ended)
    logits.view(4, 2, -1)[3].sum().backward()
    first_step = obs.grad[0].flatten(1).abs().sum(1)
    assert first_step[0] > 0 and first_step[1] == 0  # through the carried state only, cut at an episode's end


def test_a_recurrent_network_refuses_a_stateless_forward_and_a_network_without_memory_passes_no_state():
    with pytest.raises(TypeError, match="step"):
        make_model(GAME, memory="lstm")(observations(1, 1)[0])
    plain = make_model(GAME)
    logits, value, state = plain.step(observations(1, 1)[0], plain.initial_state(1))
    assert state is None and logits.shape == (1, 2, 5)
    with pytest.raises(ValueError, match="memory 'gru'"):
        make_model(GAME, memory="gru")


def test_the_bf16_acting_copy_plays_with_an_fp32_state_close_to_the_fp32_networks():
    learning = make_model(GAME, memory="lstm")
    bf16 = make_acting_model(GAME, torch.bfloat16, "lstm")
    bf16.load_state_dict(learning.state_dict())
    obs = observations(3, 2)
    state_32 = state_16 = learning.initial_state(2)
    for t in range(3):
        logits_32, _, state_32 = learning.step(obs[t], state_32)
        logits_16, _, state_16 = bf16.step(obs[t], state_16)
    assert state_16.dtype == torch.float32
    assert torch.allclose(logits_16.float(), logits_32, atol=0.05)


def test_under_bf16_autocast_the_lstm_runs_in_fp32_and_the_heads_in_bf16():
    """oneDNN has no bf16 LSTM on a CPU without native bf16 (AVX2), so the LSTM leaves bf16 training's autocast."""
    model = make_model(GAME, memory="lstm")
    seen: dict[str, torch.dtype] = {}
    model.core.register_forward_hook(lambda module, inputs, output: seen.update(lstm=output[0].dtype))
    obs, ended = observations(3, 2), torch.zeros(3, 2, dtype=torch.bool)
    with autocast("bf16", CPU):
        logits, _ = model.unroll(obs.flatten(0, 1), model.initial_state(2), ended)
    assert seen["lstm"] == torch.float32
    assert logits.dtype == torch.bfloat16  # the heads' linear layers stay in autocast


# -- the learners --------------------------------------------------------------------------------


def lstm_config(learner: str = "a2c", **changes) -> LearnerConfig:
    base = {**PPO_DEFAULTS} if learner == "ppo" else {}
    return LearnerConfig(**{**base, "memory": "lstm", "precision": "fp32", **changes})


def test_a_rollout_starts_from_the_games_memory_and_leaves_the_state_play_reached():
    cfg = lstm_config(t_max=8, num_envs=3)
    actor = ActorLearner(GAME, cfg, 3, 4, CPU)
    model = make_model(GAME, memory="lstm")
    actor.acting.load_state_dict(model.state_dict())
    actor.collect(actor.acting, actor.rollout)
    first = actor.memory.clone()
    assert torch.equal(actor.rollout.initial_memory, torch.zeros(2, 3, 256))
    actor.collect(actor.acting, actor.rollout)
    assert torch.equal(actor.rollout.initial_memory, first)
    ro = actor.rollout
    assert ro.ended.any(), "8 steps of 12-step episodes from staggered starts: some end"
    # replaying the rollout's frames from its initial memory reaches the memory the games hold now
    _, _, state = play_step_by_step(actor.acting, ro.obs, ro.initial_memory, ro.ended)
    assert torch.allclose(state, actor.memory, atol=1e-6)


def test_the_a2c_loss_of_a_recurrent_rollout_is_the_loss_of_its_outputs_played_step_by_step():
    cfg = lstm_config(t_max=6, num_envs=2)
    actor = ActorLearner(GAME, cfg, 2, 5, CPU)
    model = make_model(GAME, memory="lstm")
    actor.acting.load_state_dict(model.state_dict())
    actor.collect(actor.acting, actor.rollout)
    last = actor.value(model, actor.obs_tensor(), actor.memory)
    loss, _ = actor.loss(model, actor.rollout, lambda: last)
    ro = actor.rollout
    logits, values, _ = play_step_by_step(model, ro.obs, ro.initial_memory, ro.ended)
    returns = n_step_returns(ro.rewards, ro.ended, ro.bootstrap, last, cfg.gamma).flatten()
    expected, _ = a3c_loss(
        logits,
        values,
        ro.actions.flatten(0, 1),
        returns,
        cfg.value_alpha,
        cfg.entropy_beta,
        cfg.loss_reduction,
    )
    assert torch.allclose(loss, expected, rtol=1e-5)
    _, value, after = model.step(actor.obs_tensor(), actor.memory)
    assert torch.allclose(last, value) and after is not None


@pytest.mark.parametrize("minibatches", [3, 4], ids=["dividing", "uneven"])
def test_ppos_recurrent_minibatches_are_whole_games_in_time_order_covering_the_rollout_once_an_epoch(minibatches):
    cfg = lstm_config("ppo", t_max=4, num_envs=6, ppo_minibatches=minibatches)
    actor = PPOLearner(GAME, cfg, 6, 2, CPU)
    actor.collect(actor.acting, actor.rollout)
    batches = actor._minibatches(actor.rollout)
    assert len(batches) == minibatches
    assert {len(indices) // 4 for indices, _ in batches} == {6 // minibatches, -(-6 // minibatches)}
    seen = torch.cat([indices for indices, _ in batches]).sort().values
    assert torch.equal(seen, torch.arange(24))
    for indices, memory in batches:
        games = (indices % 6).view(4, -1)
        assert (games == games[0]).all()  # the same games at every step, in time order
        assert torch.equal(indices.view(4, -1) // 6, torch.arange(4).unsqueeze(1).expand(4, games.shape[1]))
        assert torch.equal(memory, actor.rollout.initial_memory[:, games[0]])


def short_lstm(learner: str, seed: int, steps: int, precision: str = "fp32", game=GAME) -> SyncTrainer:
    changes = {"ppo_minibatches": 2} if learner == "ppo" else {}
    cfg = lstm_config(learner, total_steps=1024, num_envs=2, t_max=16, seed=seed, precision=precision, **changes)
    trainer = SyncTrainer(game, cfg)
    trainer.train(steps)
    return trainer


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["ppo"])  # A2C's recurrent path is the same unroll, tested by the resume below
def test_recurrent_runs_are_bit_identical_with_the_same_seed(learner):
    a, b, c = (short_lstm(learner, s, 96) for s in (7, 7, 8))
    sa, sb, sc = a.model.state_dict(), b.model.state_dict(), c.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)
    assert torch.equal(a.actor.memory, b.actor.memory)


@pytest.mark.slow
@pytest.mark.parametrize(("learner", "game"), [("a2c", GAME), ("ppo", PARTIAL)])
def test_a_resumed_recurrent_run_equals_an_uninterrupted_one(tmp_path, learner, game):
    a = short_lstm(learner, 11, 192, game=game)
    b = short_lstm(learner, 11, 96, game=game)
    path = save_checkpoint(tmp_path / "b.pt", b.state_dict())
    b.close()
    torch.manual_seed(12345)
    c = short_lstm(learner, 11, 0, game=game)
    state = load_checkpoint(path)
    robots = (3,) if game.partial_view else ()
    assert state["memory"].shape == (2, 2, *robots, 256) and state["memory"].abs().sum() > 0
    c.load_state_dict(state)
    c.train(192)
    sa, sc = a.model.state_dict(), c.model.state_dict()
    assert all(torch.equal(sa[k], sc[k]) for k in sa)
    assert_same_tree(a.optimizer.state_dict(), c.optimizer.state_dict())
    assert torch.equal(a.actor.memory, c.actor.memory)
    del state["memory"]
    with pytest.raises(CheckpointError, match="no memory state"):
        short_lstm(learner, 11, 0, game=game).load_state_dict(state)


def test_an_evaluation_carries_the_memory_through_its_episodes_and_a_checkpoint_loads_as_recurrent(tmp_path):
    trainer = short_lstm("a2c", 3, 32)
    model = trainer.model
    first = evaluate(GAME, lambda env: model_policy(model, CPU, True, 0), steps=24)
    assert evaluate(GAME, lambda env: model_policy(model, CPU, True, 0), steps=24).episode_rewards == (
        first.episode_rewards
    )
    policy = load_policy(save_checkpoint(tmp_path / "c.pt", trainer.state_dict()))
    assert policy.model.recurrent
    again = evaluate(GAME, lambda env: model_policy(policy.model, CPU, True, 0), steps=24)
    assert again.episode_rewards == first.episode_rewards
    # the policy steps with its carried state: the same actions as stepping the network by hand
    frames, act = observations(2, 2), model_policy(model, CPU, True, 0)
    _, _, state = model.step(frames[0], model.initial_state(2))
    act(frames[0].numpy(), {})
    assert np.array_equal(act(frames[1].numpy(), {}), model.step(frames[1], state)[0].argmax(-1).numpy())
    trainer.close()


def test_memory_settings_that_cannot_work_are_refused_naming_the_value():
    with pytest.raises(ConfigError, match=r"invalid mode='async'"):
        lstm_config(mode="async")
    with pytest.raises(ConfigError, match=r"invalid pipeline='on'"):
        lstm_config(pipeline="on")
    with pytest.raises(ConfigError, match=r"invalid ppo_minibatches=4: .*num_envs \(2\)"):
        lstm_config("ppo", num_envs=2, ppo_minibatches=4)
    with pytest.raises(ConfigError, match=r"invalid memory='gru'"):
        LearnerConfig(memory="gru")
    assert resolve_pipeline("auto", CPU, "sync", 2, "a2c", "lstm") == "off"
    assert resolve_pipeline("auto", CPU, "sync", 2, "a2c", "none") == "on"


def test_a_record_from_before_memory_reads_as_a_run_without_it():
    from vmap_cli.store.config import Config, resolve
    from vmap_cli.store.record import with_added_settings

    data = resolve(cli_values={"run": {"algo": "vma3c"}}).to_dict()
    del data["learner"]["memory"]
    assert Config.from_dict(with_added_settings(data)).learner.memory == "none"


@pytest.mark.slow
@pytest.mark.usefixtures("one_thread")
def test_a_recurrent_ppo_learner_solves_a_tiny_game():
    """test_ppo's tiny-game settings with an LSTM after the fc layer. Measured on the AMD EPYC (fp32, one thread,
    beside two training runs): 140.5 per 50-step episode in 27 s (154.8 without memory); scripted 195, random ~14.
    A2C with an LSTM at test_training's tiny-game settings learns far slower: 32.8 after 40k steps (155.5 without),
    46.5 after 80k at lr 2e-3 (docs/learners.md)."""
    cfg = lstm_config("ppo", total_steps=20_480, num_envs=16, t_max=32, lr=1e-3, seed=1)
    learned, ceiling, chance = learn_tiny_game(TINY, cfg, "PPO + LSTM")
    assert learned > 0.6 * ceiling, (learned, ceiling, chance)


def test_the_report_names_a_recurrent_method_apart():
    from vmap_cli.analysis.report import method_of
    from vmap_cli.store.config import resolve
    from vmap_cli.store.results import RunResult

    config = resolve(cli_values={"run": {"algo": "vma3c"}, "learner": {"memory": "lstm"}})
    assert method_of(RunResult(row={"id": "x"}, config=config)) == "VMA3C memory=lstm"


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (("--pipeline", "on"), "invalid pipeline='on': memory lstm plays, then learns"),
        (("--mode", "async"), "invalid mode='async': memory lstm learns in sync mode"),
        (("--algo", "ppo", "--num-envs", "2"), "invalid ppo_minibatches=4: with memory a minibatch is whole games"),
    ],
)
def test_vmap_train_refuses_what_memory_cannot_do_in_one_line_and_writes_nothing(tmp_path, args, named):
    from conftest import run_cli

    refused = run_cli("train", "--memory", "lstm", *args, "--steps", "160", "--runs-dir", tmp_path / "runs")
    assert refused.exit_code == 2 and named in refused.output and len(refused.output.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").glob("2*"))
