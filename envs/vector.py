"""A Gymnasium ``VectorEnv`` that steps many Milk Factory games at once, in numpy.

This is the training env: no Python loop over games in the hot path. Game ``i`` of a
batch seeded with ``seed`` plays exactly the episode of ``MilkFactory-v0`` reset with
``seed + i`` (Gymnasium's convention for vector envs), for the same actions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from envs.colour_view import colour_frame, colour_renderer
from envs.config import GameConfig, check_error_rate, make_config
from envs.game import BatchedMilkFactory
from envs.observe import observation_space

_AUTORESET = {
    "next_step": AutoresetMode.NEXT_STEP,
    "same_step": AutoresetMode.SAME_STEP,
    "disabled": AutoresetMode.DISABLED,
}


class MilkFactoryVectorEnv(VectorEnv):
    """``num_envs`` Milk Factory games stepped together.

    ``autoreset_mode``: ``next_step`` (Gymnasium's default: the step after an episode's
    last one resets that game, ignoring its action, with reward 0), ``same_step`` (the game
    resets in the step that ends it; ``info["final_obs"]`` and ``info["final_info"]`` hold
    what the last step saw), or ``disabled``. ``reset(options={"reset_mask": mask})``
    resets only the games in ``mask``. ``copy=False`` returns the internal observation
    buffer, which the next step overwrites (for a training loop that copies it anyway).
    Infos are a dict of arrays with Gymnasium's ``_key`` masks.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        preset: str | None = "two-agent",
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = "next_step",
        copy: bool = True,
        config: GameConfig | None = None,
        **overrides: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"invalid num_envs={num_envs!r}: must be an integer >= 1")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"invalid render_mode={render_mode!r}: allowed: None, rgb_array")
        mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else _AUTORESET.get(autoreset_mode)
        if mode is None:
            raise ValueError(f"invalid autoreset_mode={autoreset_mode!r}: allowed: {', '.join(_AUTORESET)}")
        self.config = config.replace(**overrides) if config is not None else make_config(preset, **overrides)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.copy = copy
        self.game = BatchedMilkFactory(self.config, num_envs)
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = spaces.MultiDiscrete([5] * self.config.n_robots)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._masks = {key: np.ones(num_envs, dtype=bool) for key in self.game.info()}
        self._colour = colour_renderer(self.config) if render_mode == "rgb_array" else None
        self._seeded = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        options = options or {}
        mask = np.asarray(options.get("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"invalid reset_mask of shape {mask.shape}: must be ({self.num_envs},) booleans")
        games = np.flatnonzero(mask)
        self.game.reset_games(games, self._rngs(seed, games))
        self._needs_reset[games] = False
        obs = self.game.observe(fresh_only=True)  # the other games' stacks stay as they are
        return (obs.copy() if self.copy else obs), self._info()

    def _rngs(self, seed: int | list[int | None] | None, games: np.ndarray) -> list[np.random.Generator | None]:
        if seed is None and self._seeded:
            return [None] * len(games)
        if seed is None:
            seed = int(seeding.np_random()[0].integers(2**31 - 1))
        self._seeded = True
        seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"invalid seed list of length {len(seeds)}: must have one seed per game ({self.num_envs})")
        return [None if seeds[g] is None else seeding.np_random(seeds[g])[0] for g in games]

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64)
        if actions.shape != (self.num_envs, self.config.n_robots) or actions.min() < 0 or actions.max() > 4:
            raise ValueError(
                f"invalid actions of shape {actions.shape}: must be ({self.num_envs}, "
                f"{self.config.n_robots}) integers in 0..4"
            )
        active = ~self._needs_reset
        rewards, truncated = self.game.step(actions, active)
        team = rewards.sum(axis=1)
        terminated = np.zeros(self.num_envs, dtype=bool)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and not active.all():
            games = np.flatnonzero(~active)  # ended last step: reset now, their actions ignored
            self.game.reset_games(games, [None] * len(games))
        obs = self.game.observe()
        info = self._info()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and truncated.any():
            games = np.flatnonzero(truncated)
            info.update(self._final(games, obs, info))
            self.game.reset_games(games, [None] * len(games))
            obs = self.game.observe(fresh_only=True)
            info.update({k: v for k, v in self._info().items() if not k.startswith("final")})
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._needs_reset = truncated.copy()
        return (obs.copy() if self.copy else obs), team, terminated, truncated, info

    def _final(self, games: np.ndarray, final_obs: np.ndarray, final_info: dict[str, Any]) -> dict[str, Any]:
        """SAME_STEP autoreset: what the ended games saw before they were reset."""
        obs = np.full(self.num_envs, None, dtype=object)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[games] = True
        for g in games:
            obs[g] = final_obs[g].copy()
        return {"final_obs": obs, "_final_obs": mask, "final_info": dict(final_info), "_final_info": mask}

    def _info(self) -> dict[str, Any]:
        info = self.game.info()
        info.update({f"_{key}": mask for key, mask in self._masks.items()})
        return info

    def state_dict(self) -> dict[str, Any]:
        """The whole state of the batch (games, generators, frame stacks), for exact resumption."""
        return {"game": self.game.state_dict(), "needs_reset": self._needs_reset.copy(), "seeded": self._seeded}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.game.load_state_dict(state["game"])
        self._needs_reset = np.asarray(state["needs_reset"], dtype=bool).copy()
        self._seeded = bool(state["seeded"])

    def set_error_rate(self, error_rate: float) -> None:
        """Change the failure probability of every game from the next step on (a training curriculum)."""
        check_error_rate("error_rate", error_rate)
        self.game.engine.error_rate = float(error_rate)

    def current_obs(self) -> np.ndarray:
        """The latest observation of every game (the internal buffer; copy it to keep it)."""
        return self.game.observer.stack

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self._colour is None:
            return None
        return tuple(self.render_game(g) for g in range(self.num_envs))

    def render_game(self, game: int) -> np.ndarray:
        """The colour picture of one game (needs ``render_mode="rgb_array"``)."""
        if self._colour is None:
            raise ValueError("invalid render call: make the env with render_mode='rgb_array'")
        return colour_frame(self.game.engine, game, self._colour, self.game.engine.status())


def make_vec(num_envs: int, **kwargs: Any) -> MilkFactoryVectorEnv:
    """``num_envs`` games in one numpy batch; keyword arguments as for ``MilkFactory-v0``."""
    return MilkFactoryVectorEnv(num_envs, **kwargs)
