"""The shared ActorCritic: shapes for every observation mode, the paper's layers, independent towers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from agents.network import N_ACTIONS, ActorCritic, make_acting_model, make_model
from envs.config import make_config
from envs.observe import observation_shape
from envs.vector import MilkFactoryVectorEnv

torch.set_num_threads(1)


def random_obs(shape: tuple[int, ...], batch: int, seed: int = 0, high: int = 256) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    return torch.from_numpy(rng.integers(0, high, size=(batch, *shape), dtype=np.uint8))


def layers(model: ActorCritic, kind: type) -> list[nn.Module]:
    return [m for m in model.torso if isinstance(m, kind)]


@pytest.mark.parametrize(
    ("obs_shape", "n_robots", "observation"),
    [
        ((4, 84, 84), 2, "pixels"),  # none / holder
        ((4, 84, 84), 3, "pixels"),
        ((2, 4, 84, 84), 2, "pixels"),  # separate, M = 1 (two-agent)
        ((3, 4, 84, 84), 3, "pixels"),  # separate, M = 2 (three-agent)
        ((4, 7, 5, 5), 2, "grid"),
        ((4, 5, 3, 3), 1, "grid"),
    ],
)
def test_output_shapes(obs_shape, n_robots, observation):
    model = ActorCritic(obs_shape, n_robots, observation)
    high = 2 if observation == "grid" else 256
    for batch in (1, 3):
        logits, value = model(random_obs(obs_shape, batch, high=high))
        assert logits.shape == (batch, n_robots, N_ACTIONS)
        assert value.shape == (batch,)
        assert logits.dtype == value.dtype == torch.float32
        assert torch.isfinite(logits).all() and torch.isfinite(value).all()


@pytest.mark.parametrize(
    ("preset", "comm_map", "observation"),
    [
        ("two-agent", "none", "pixels"),
        ("two-agent", "holder", "pixels"),
        ("two-agent", "separate", "pixels"),
        ("three-agent", "separate", "pixels"),
        ("three-agent", "holder", "grid"),
        ("two-agent", "vector", "pixels"),
        ("three-agent", "vector", "grid"),
    ],
)
def test_make_model_fits_the_envs_observations(preset, comm_map, observation):
    game = make_config(preset, comm_map=comm_map, observation=observation)
    env = MilkFactoryVectorEnv(2, config=game)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, *observation_shape(game))
    model = make_model(game)
    logits, value = model(torch.from_numpy(obs))
    assert logits.shape == (2, game.n_robots, N_ACTIONS)
    assert value.shape == (2,)


@pytest.mark.parametrize("views", [1, 2, 3])
def test_the_papers_layer_sizes(views):
    """conv 16@8x8/4, conv 32@4x4/2, fc 256 (per tower: V towers as one grouped conv), ReLU after each."""
    shape = (4, 84, 84) if views == 1 else (views, 4, 84, 84)
    model = ActorCritic(shape, 2, "pixels")
    conv1, conv2 = layers(model, nn.Conv2d)
    assert (conv1.in_channels, conv1.out_channels) == (views * 4, views * 16)
    assert conv1.kernel_size == (8, 8) and conv1.stride == (4, 4) and conv1.groups == views
    assert (conv2.in_channels, conv2.out_channels) == (views * 16, views * 32)
    assert conv2.kernel_size == (4, 4) and conv2.stride == (2, 2) and conv2.groups == views
    assert conv1.padding == conv2.padding == (0, 0)
    (fc,) = layers(model, nn.Linear)
    assert fc.in_features == views * 32 * 9 * 9  # 84 -> 20 -> 9
    assert fc.out_features == 256
    assert len(layers(model, nn.ReLU)) == 3
    assert isinstance(model.torso[-1], nn.ReLU)
    assert (model.critic.in_features, model.critic.out_features) == (256, 1)
    assert (model.actors.in_features, model.actors.out_features) == (256, 2 * N_ACTIONS)


def test_pixels_are_scaled_to_unit_range():
    model = ActorCritic((4, 84, 84), 2, "pixels")
    obs = random_obs((4, 84, 84), 2)
    with torch.no_grad():
        direct = model(obs)
        features = model.torso(obs.float() / 255.0)
    torch.testing.assert_close(direct[1], model.critic(features).squeeze(-1))


@pytest.mark.parametrize(("preset", "comm_map"), [("two-agent", "holder"), ("two-agent", "separate")])
def test_prepared_frames_are_what_the_network_makes_of_the_raw_ones(preset, comm_map):
    """The pipeline hands the training pass prepared frames: the same numbers, bf16 or fp32, either layout."""
    game = make_config(preset, comm_map=comm_map)
    obs = random_obs(observation_shape(game), 8)
    for channels_last in (True, False):
        model = make_model(game, channels_last=channels_last)
        with torch.no_grad():
            fp32 = model.prepare(obs)
            assert fp32.dtype == torch.float32 and torch.equal(model(fp32)[1], model(obs)[1])
            bf16 = model.prepare(obs, torch.bfloat16)
            assert torch.equal(bf16, fp32.to(torch.bfloat16))  # scaling in bf16 rounds as autocast's cast does
            assert bf16.is_contiguous(memory_format=torch.channels_last) == channels_last
            with torch.autocast("cpu", dtype=torch.bfloat16):
                assert torch.equal(model(bf16)[1], model(obs)[1])
            for dtype, expected in ((torch.float32, fp32), (torch.bfloat16, bf16)):
                out = torch.empty_like(expected).contiguous(memory_format=torch.channels_last)
                assert model.prepare(obs, dtype, out=out) is out and torch.equal(out, expected)  # in place


@pytest.mark.parametrize("observation", ["pixels", "grid"])
def test_the_acting_copy_computes_in_the_runs_precision(observation):
    """fp32: an NCHW fp32 copy; bf16: bf16 weights (channels-last pixels), within bf16 rounding of autocast."""
    game = make_config("two-agent", observation=observation)
    learning = make_model(game)
    fp32, bf16 = make_acting_model(game, torch.float32), make_acting_model(game, torch.bfloat16)
    assert not fp32.channels_last and fp32.critic.weight.dtype == torch.float32
    assert bf16.channels_last == (observation == "pixels") and bf16.critic.weight.dtype == torch.bfloat16
    obs = random_obs(observation_shape(game), 16)
    for copy in (fp32, bf16):
        copy.load_state_dict(learning.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(fp32(obs)[1], learning(obs)[1])
        with torch.autocast("cpu", dtype=torch.bfloat16):
            autocast = learning(obs)
        for theirs, ours in zip(autocast, bf16(obs), strict=True):
            assert ours.dtype == torch.bfloat16
            torch.testing.assert_close(ours.float(), theirs.float(), rtol=0.02, atol=0.02)


def tower_features(model: ActorCritic, obs: torch.Tensor) -> torch.Tensor:
    """The conv features before the fc layer, (B, V, 32 * 9 * 9): tower k's block is [:, k]."""
    with torch.no_grad():
        flat = model.torso[:6](obs.float() * model.scale)
    return flat.view(obs.shape[0], obs.shape[1], -1)


def test_separate_towers_are_independent():
    """Changing map picture k changes only tower k's features (one grouped conv = V ConvNets)."""
    views = 3
    torch.manual_seed(0)
    model = ActorCritic((views, 4, 84, 84), 3, "pixels")
    assert isinstance(model.torso[5], nn.Flatten) and isinstance(model.torso[6], nn.Linear)
    obs = random_obs((views, 4, 84, 84), 2, seed=1)
    base = tower_features(model, obs)
    for k in range(views):
        changed = obs.clone()
        changed[:, k] = random_obs((4, 84, 84), 2, seed=10 + k)
        feats = tower_features(model, changed)
        for j in range(views):
            same = torch.equal(feats[:, j], base[:, j])
            assert same == (j != k), (k, j)


def test_a_zeroed_tower_makes_the_output_blind_to_its_view():
    views = 2
    torch.manual_seed(0)
    model = ActorCritic((views, 4, 84, 84), 2, "pixels")
    conv1 = layers(model, nn.Conv2d)[0]
    with torch.no_grad():
        conv1.weight[:16] = 0.0  # tower 0's first conv: output channels 0..15
    obs = random_obs((views, 4, 84, 84), 2, seed=2)
    other = obs.clone()
    other[:, 0] = random_obs((4, 84, 84), 2, seed=3)
    with torch.no_grad():
        a, b = model(obs), model(other)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    other[:, 1] = random_obs((4, 84, 84), 2, seed=4)  # tower 1 still sees its view
    with torch.no_grad():
        assert not torch.equal(model(other)[0], a[0])


def test_towers_have_their_own_weights():
    model = ActorCritic((2, 4, 84, 84), 2, "pixels")
    conv1, conv2 = layers(model, nn.Conv2d)
    assert not torch.equal(conv1.weight[:16], conv1.weight[16:])
    assert not torch.equal(conv2.weight[:32], conv2.weight[32:])


def test_actor_heads_share_the_torso_and_differ_by_robot():
    """Head i is rows 5i..5i+4 of one linear layer over the shared features."""
    torch.manual_seed(0)
    model = ActorCritic((4, 84, 84), 3, "pixels")
    obs = random_obs((4, 84, 84), 2, seed=5)
    with torch.no_grad():
        logits, _ = model(obs)
        features = model.torso(obs.float() / 255.0)
        for i in range(3):
            head = features @ model.actors.weight[5 * i : 5 * i + 5].T + model.actors.bias[5 * i : 5 * i + 5]
            torch.testing.assert_close(logits[:, i], head)
    assert not torch.equal(logits[:, 0], logits[:, 1])


def test_all_parameters_get_gradients():
    model = ActorCritic((2, 4, 84, 84), 2, "pixels")
    logits, value = model(random_obs((2, 4, 84, 84), 2))
    (logits.sum() + value.sum()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name  # none unused, none dead


@pytest.mark.parametrize("observation", ["pixels", "grid"])
def test_the_vector_channel_joins_at_the_fc_layer_and_skips_the_convolutions(observation):
    """The status entries change the output, never the convolutional features; the fc layer takes them all."""
    game = make_config("three-agent", comm_map="vector", observation=observation)
    torch.manual_seed(0)
    model = make_model(game, channels_last=False)
    stack, k = observation_shape(game)[0], game.status_vector_size
    fc = layers(model, nn.Linear)[0]
    convolved_size = fc.in_features - stack * k
    env = MilkFactoryVectorEnv(2, config=game)
    obs = torch.from_numpy(env.reset(seed=0)[0])
    other = obs.clone()
    on = 255 if observation == "pixels" else 1
    if observation == "pixels":
        other[:, :, -1, :k] = on - other[:, :, -1, :k]  # every entry flipped
    else:
        other[:, :, -1].view(2, stack, -1)[..., :k] = on - other[:, :, -1].reshape(2, stack, -1)[..., :k]
    with torch.no_grad():
        x, y = model.prepare(obs), model.prepare(other)
        (frames_x, status_x), (frames_y, status_y) = model._split(x), model._split(y)
        assert torch.equal(frames_x, frames_y) and status_x.shape == (2, stack * k)
        assert torch.equal(status_x + status_y, torch.ones_like(status_x))  # 0/1 entries after the scaling
        assert model.torso[1:-2](frames_x).shape == (2, convolved_size)
        assert not torch.equal(model(obs)[0], model(other)[0])


@pytest.mark.parametrize(
    ("observation", "comm_map", "high"), [("grid", "holder", 2), ("pixels", "holder", 256), ("pixels", "vector", 256)]
)
def test_with_partial_views_each_robot_acts_from_its_own_window_and_index_and_the_critic_sees_the_team(
    observation, comm_map, high
):
    game = make_config("three-agent", observation=observation, comm_map=comm_map, observation_radius=1)
    model = make_model(game)
    assert model.per_robot and model.actors.out_features == N_ACTIONS  # one head shared by the robots
    obs = random_obs(observation_shape(game), 2, high=high)
    logits, value = model(obs)
    assert logits.shape == (2, 3, N_ACTIONS) and value.shape == (2,)
    changed = obs.clone()
    changed[:, 2] = high - 1 - changed[:, 2]  # robot 2's window only
    other_logits, other_value = model(changed)
    assert torch.equal(other_logits[:, :2], logits[:, :2]) and not torch.equal(other_logits[:, 2], logits[:, 2])
    assert not torch.equal(other_value, value)
    same = obs.clone()
    same[:, 1] = same[:, 0]  # robots 0 and 1 see the same window: their index tells them apart
    both, _ = model(same)
    assert not torch.equal(both[:, 0], both[:, 1])


def test_a_per_robot_network_needs_one_view_a_robot():
    with pytest.raises(
        ValueError, match=r"per_robot needs one view a robot, \(N, S, ...\); got the shape \(4, 84, 84\)"
    ):
        ActorCritic((4, 84, 84), 2, "pixels", per_robot=True)
