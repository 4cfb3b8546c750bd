"""A trained policy from a checkpoint file: the network and the game it was trained on."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from agents.checkpoint import CheckpointError, check_compatible, load_checkpoint
from agents.network import ActorCritic, make_model
from envs.config import GameConfig
from envs.validation import ConfigError


@dataclass(frozen=True)
class TrainedPolicy:
    """A checkpoint's network in eval mode on ``device``, with its game config and training step."""

    model: ActorCritic
    game: GameConfig
    step: int
    path: Path


def load_policy(
    path: str | Path, device: torch.device | str = "cpu", expected_game: GameConfig | None = None
) -> TrainedPolicy:
    """Load the model of checkpoint ``path``; a file that is not one, or does not fit its own config, is refused.

    ``expected_game``: the game it must have been trained on (its error rate and episode
    length may differ), e.g. its run's, so that a checkpoint copied from another run is refused.
    """
    path = Path(path)
    state = load_checkpoint(path)
    if expected_game is not None:
        check_compatible(state, expected_game.to_dict(), path)
    try:
        game = GameConfig.from_dict(state["config"]["game"])
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"corrupt checkpoint {path}: its game config is invalid ({exc})") from None
    memory = state["config"].get("learner", {}).get("memory", "none")  # checkpoints from before memory have none
    try:
        model = make_model(game, channels_last=False, memory=memory)  # for acting: NCHW is the faster layout
    except ValueError as exc:
        raise CheckpointError(f"corrupt checkpoint {path}: {exc}") from None
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path} does not fit its network: {str(exc).splitlines()[0]}") from None
    model.to(device).eval()
    return TrainedPolicy(model, game, int(state["step"]), path)
