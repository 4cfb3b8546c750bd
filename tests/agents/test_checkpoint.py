"""Checkpoints: exact resumption, refusal of what is missing, corrupt or mismatched; config validation."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import assert_same_tree

from agents.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    OutdatedCheckpoint,
    check_compatible,
    load_checkpoint,
    load_format_1,
    save_checkpoint,
    stored_format,
)
from agents.config import LearnerConfig
from agents.network import make_model
from agents.sync import SyncTrainer
from envs.config import make_config

pytestmark = pytest.mark.slow  # trains, or starts processes

torch.set_num_threads(1)

GRID = make_config("two-agent", observation="grid", error_rate=0.05, max_steps=30)


def payload(trainer: SyncTrainer) -> dict:
    return trainer.state_dict()  # a trainer's state alone is a checkpoint


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    """A real checkpoint of a few updates on the grid game."""
    trainer = SyncTrainer(GRID, LearnerConfig(total_steps=1000, num_envs=2, seed=5))
    trainer.train(40)
    path = save_checkpoint(tmp_path_factory.mktemp("ckpt") / "run" / "step40.pt", payload(trainer))
    trainer.close()
    return path


# -- resumption -------------------------------------------------------------------------------


@pytest.mark.parametrize("comm_map", ["holder", "vector"])
def test_resumed_training_equals_uninterrupted_training(tmp_path, comm_map):
    """Pixels, ER 0.05 (the failure streams matter): 2k steps straight == 1k, checkpoint, new trainer, 1k."""
    game = make_config("two-agent", comm_map=comm_map, error_rate=0.05)
    cfg = LearnerConfig(total_steps=2000, num_envs=4, t_max=5, seed=11)
    a = SyncTrainer(game, cfg)
    a.train(2000)

    b = SyncTrainer(game, cfg)
    b.train(1000)
    path = save_checkpoint(tmp_path / "b.pt", b.state_dict())
    b.close()
    torch.manual_seed(12345)  # whatever happens to the global generator in between

    c = SyncTrainer(game, cfg)
    state = load_checkpoint(path)
    check_compatible(state, game.to_dict(), path)
    c.load_state_dict(state)
    assert c.step == 1000 and c.updates == 50
    c.train(2000)

    assert a.step == c.step == 2000 and a.updates == c.updates == 100
    sa, sc = a.model.state_dict(), c.model.state_dict()
    for k in sa:
        assert torch.equal(sa[k], sc[k]), k
    assert_same_tree(a.optimizer.state_dict(), c.optimizer.state_dict())
    assert_same_tree(a.actor.env.state_dict(), c.actor.env.state_dict())
    assert torch.equal(a.actor.generator.get_state(), c.actor.generator.get_state())
    assert np.array_equal(a.actor.env.current_obs(), c.actor.env.current_obs())


def test_a_checkpoint_round_trips_every_state(saved):
    state = load_checkpoint(saved)
    assert state["format"] == FORMAT_VERSION == 2 and state["step"] == 40 and state["updates"] == 4
    assert state["config"]["game"] == GRID.to_dict()
    env = state["env"]
    assert isinstance(env["game"]["engine"]["pos"], np.ndarray)  # numpy comes back as numpy
    assert isinstance(env["game"]["observer"]["stack"], np.ndarray)
    trainer = SyncTrainer(GRID, LearnerConfig(total_steps=1000, num_envs=2, seed=99))
    trainer.load_state_dict(state)
    assert_same_tree(  # the config is the new trainer's own (seed 99): what it was built with, not restored
        {k: v for k, v in payload(trainer).items() if k not in ("rng", "config")},
        {k: v for k, v in state.items() if k not in ("format", "rng", "config")},
    )
    assert_same_tree(payload(trainer)["rng"], state["rng"])  # the action generator too, not seed 99's
    trainer.train(80)  # and it goes on
    assert trainer.step == 80


def test_save_is_atomic_and_overwrites(tmp_path):
    path = tmp_path / "x.pt"
    rest = {"optimizer": {}, "updates": 0, "config": {"game": {}, "learner": {}}}  # what every checkpoint holds
    save_checkpoint(path, {"model": {"w": torch.ones(2)}, "step": 1, **rest})
    save_checkpoint(path, {"model": {"w": torch.zeros(2)}, "step": 2, **rest})
    assert load_checkpoint(path)["step"] == 2
    with pytest.raises(Exception):  # noqa: B017  (whatever pickle raises for a lambda)
        save_checkpoint(path, {"model": {}, "step": 3, **rest, "bad": lambda: 0})
    assert [p.name for p in tmp_path.iterdir()] == ["x.pt"]  # no temporary file left behind
    assert load_checkpoint(path)["step"] == 2  # the old checkpoint is intact


# -- refusals ---------------------------------------------------------------------------------


def test_a_checkpoint_without_its_parts_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "thin.pt", {"model": {}, "step": 1})
    with pytest.raises(CheckpointError, match=r"corrupt checkpoint .*thin.pt: not a vmap checkpoint \(no 'optimizer'"):
        load_checkpoint(path)


def expect_refusal(path: Path, *words: str) -> str:
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message, message
    return message


def test_a_missing_file_is_refused(tmp_path):
    expect_refusal(tmp_path / "nope.pt", "missing")
    expect_refusal(tmp_path, "missing")  # a folder is not a checkpoint either


def test_random_bytes_are_refused(tmp_path):
    path = tmp_path / "noise.pt"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    expect_refusal(path, "corrupt")
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    expect_refusal(empty, "corrupt")


@pytest.mark.parametrize("fraction", [0.5, 0.9, 0.99])
def test_a_truncated_checkpoint_is_refused(saved, tmp_path, fraction):
    data = saved.read_bytes()
    path = tmp_path / "cut.pt"
    path.write_bytes(data[: int(len(data) * fraction)])
    expect_refusal(path, "corrupt")


@pytest.mark.parametrize(
    "content",
    [{"weights": torch.ones(3)}, torch.ones(3), [1, 2, 3], {"format": 2, "model": {}}, {"format": 3, "model": {}}],
    ids=["plain-dict", "tensor", "list", "unsealed", "future-format"],
)
def test_a_torch_file_that_is_not_a_vmap_checkpoint_is_refused(tmp_path, content):
    path = tmp_path / "other.pt"
    torch.save(content, path)
    expect_refusal(path, "not a vmap checkpoint")


def test_a_sealed_payload_without_a_model_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "no-model.pt", {"step": 3})
    expect_refusal(path, "not a vmap checkpoint", "no 'model'")


def test_a_vmap_0_1_checkpoint_is_refused_naming_the_migration_which_alone_reads_it(saved, tmp_path):
    """vmap 0.1 wrote the payload unsealed (format 1), the whole config in it and game_config beside."""
    state = load_checkpoint(saved)
    sealed = torch.load(saved, weights_only=True)
    payload = torch.load(io.BytesIO(sealed["content"].numpy().tobytes()), weights_only=True)
    payload.update(format=1, game_config=state["config"]["game"])
    old = tmp_path / "step-000000040.pt"
    torch.save(payload, old)
    expect_refusal(old, "written by vmap 0.1: run `vmap runs migrate`", "format 1")
    with pytest.raises(OutdatedCheckpoint):  # a CheckpointError: one line, exit 2, in every command
        load_checkpoint(old)
    read = load_format_1(old)
    assert read["step"] == 40 and read["game_config"] == state["config"]["game"]
    assert_same_tree(read["env"], state["env"])  # numpy arrays restored as the sealed loader restores them
    assert (stored_format(old), stored_format(saved), stored_format(tmp_path / "nope.pt")) == (1, 2, None)
    with pytest.raises(CheckpointError, match="not vmap 0.1's format 1"):
        load_format_1(saved)


class Payload:
    """An arbitrary class: the safe loader must refuse to unpickle it."""

    def __init__(self) -> None:
        self.x = 1


def test_a_pickled_object_is_refused_by_the_safe_loader(tmp_path):
    path = tmp_path / "code.pt"
    torch.save({"format": 1, "model": Payload()}, path)
    expect_refusal(path, "corrupt")


def test_check_compatible_names_the_differing_field(saved):
    state = load_checkpoint(saved)
    check_compatible(state, GRID.to_dict(), saved)
    # the error rate and the episode length may differ (the robustness experiment)
    check_compatible(state, GRID.replace(error_rate=0.2, max_steps=200).to_dict(), saved)
    with pytest.raises(CheckpointError, match="comm_map") as info:
        check_compatible(state, GRID.replace(comm_map="separate").to_dict(), saved)
    assert str(saved) in str(info.value) and "holder" in str(info.value)
    three = make_config("three-agent", observation="grid", error_rate=0.05, max_steps=30)
    with pytest.raises(CheckpointError) as info:
        check_compatible(state, three.to_dict(), saved)
    fields = [k for k in GRID.to_dict() if GRID.to_dict()[k] != three.to_dict()[k]]
    assert any(f"{k}=" in str(info.value) for k in fields), str(info.value)
    with pytest.raises(CheckpointError, match="observation"):
        check_compatible(state, GRID.replace(observation="pixels").to_dict(), saved)


def test_a_holder_model_does_not_load_into_a_separate_model():
    """Not a CheckpointError: check_compatible stops this before, and torch's own error is clear."""
    holder = make_model(make_config("two-agent", comm_map="holder"))
    separate = make_model(make_config("two-agent", comm_map="separate"))
    with pytest.raises(RuntimeError, match="size mismatch"):
        separate.load_state_dict(holder.state_dict())


def test_a_trainer_refuses_a_checkpoint_of_another_layout(saved):
    three = make_config("three-agent", observation="grid", error_rate=0.05, max_steps=30)
    trainer = SyncTrainer(three, LearnerConfig(total_steps=1000, num_envs=2, seed=5))
    with pytest.raises((RuntimeError, ValueError)):
        trainer.load_state_dict(load_checkpoint(saved))


# -- config validation ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lr", 0),
        ("lr", -1e-3),
        ("gamma", 0.0),
        ("gamma", 1.5),
        ("t_max", 0),
        ("t_max", 2.5),
        ("num_envs", 0),
        ("total_steps", 0),
        ("mode", "x"),
        ("loss_reduction", "x"),
        ("reward_clip", -1),
        ("reward_clip", 0),
        ("device", "tpu"),
        ("max_grad_norm", 0),
        ("rms_eps", 0),
        ("entropy_beta", -0.1),
        ("value_alpha", -1),
        ("workers", 0),
        ("checkpoints", True),
    ],
)
def test_learner_config_refuses_bad_values(field, value):
    with pytest.raises(ValueError) as info:
        LearnerConfig(**{field: value})
    message = str(info.value)
    assert field in message and repr(value) in message, message


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lr", float("nan")),
        ("max_grad_norm", float("nan")),
        ("entropy_beta", float("nan")),
        ("reward_clip", float("nan")),
        ("lr", True),
        ("entropy_beta", "0.01"),
        ("value_alpha", None),
        ("reward_clip", "1"),
    ],
)
def test_learner_config_refuses_nan_bools_and_strings_with_a_value_error(field, value):
    """NaN passes every ``x <= 0`` check and a string makes ``x < 0`` a TypeError: both must be ValueErrors."""
    with pytest.raises(ValueError) as info:
        LearnerConfig(**{field: value})
    assert field in str(info.value) and repr(value) in str(info.value), str(info.value)


def test_learner_config_accepts_the_edges_and_replace_validates():
    LearnerConfig(gamma=1.0, reward_clip=None, entropy_beta=0.0, value_alpha=0.0, device="cuda:1")
    cfg = LearnerConfig(mode="async", workers=4, num_envs=4)
    with pytest.raises(ValueError, match="num_envs"):
        cfg.replace(num_envs=2)
    with pytest.raises(ValueError, match="mode"):
        LearnerConfig().replace(mode="hogwild")
    assert LearnerConfig().steps_per_update == 5 * 16


def test_a_checkpoint_error_is_a_value_error():
    assert issubclass(CheckpointError, ValueError)


def test_no_temporary_files_after_saving(saved):
    assert not [p for p in os.listdir(saved.parent) if p.endswith(".tmp")]


@pytest.mark.parametrize("damage", ["16 bytes", "one bit"])
def test_a_checkpoint_carries_its_own_integrity_check(saved, tmp_path, damage):
    """The weights changed in place load fine with torch; the seal catches it, whatever names the file."""
    data = bytearray(saved.read_bytes())
    middle = len(data) // 2
    if damage == "16 bytes":
        data[middle : middle + 16] = bytes(b ^ 0xFF for b in data[middle : middle + 16])
    else:
        data[middle] ^= 0x01
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(bytes(data))
    expect_refusal(damaged, "corrupt checkpoint")


def test_the_pickle_refusal_does_not_advise_loading_it_unsafely(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": 2, "model": Payload()}, path)
    message = expect_refusal(path, "corrupt checkpoint", "never loads")
    assert "do not load it with weights_only=False" in message
    assert "likely succeed" not in message  # torch's own hint is not passed on
