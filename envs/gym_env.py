"""``MilkFactory-v0``: the game as a single-agent Gymnasium env with a joint action."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.colour_view import colour_frame, colour_renderer
from envs.config import GameConfig, make_config
from envs.game import BatchedMilkFactory
from envs.observe import observation_space


class MilkFactoryEnv(gym.Env):
    """Milk Factory, the benchmark game of "A Visual Communication Map for Multi-Agent Deep RL".

    ==================  ===========================================================
    Robots (N)          ``n_pickup`` pick-up robots, then ``n_mechanic`` mechanics
    Action space        ``MultiDiscrete([5] * N)``: one action per robot
    Observation space   ``Box(0, 255, (4, 84, 84), uint8)`` (``holder``, ``none``);
                        ``(1 + M, 4, 84, 84)`` for ``separate``; ``(4, C, H, W)`` for
                        ``observation="grid"``; with ``observation_radius`` R each
                        robot's own view first: ``(N, 4, 84, 84)`` or
                        ``(N, 4, C + 1, 2R + 1, 2R + 1)`` (:mod:`envs.observe`)
    Import              ``gymnasium.make("MilkFactory-v0", preset="two-agent")``
    ==================  ===========================================================

    ## Description
    A factory of ``width`` x ``height`` tiles. Row 0 is a conveyor belt carrying milk
    bottles to the right, one column every ``milk_period`` steps; they wrap around. Pick-up
    robots pick a bottle from row 1 below it and put it into a box. Pick-up robots fail at
    random (probability ``error_rate`` per step) and then ignore every action until a
    mechanic next to them repairs them. Who carries a bottle and who failed is *not* visible
    on the robots: the visual communication map (``comm_map``) shows it as icons.

    ## Action Space
    ``MultiDiscrete([5] * N)``, robot order pick-up robots then mechanics. Each robot:
    ``0`` left, ``1`` right, ``2`` up, ``3`` down, ``4`` act (pick / drop for a pick-up
    robot, repair for a mechanic). Moves into an edge, the belt or another robot do nothing;
    robots act one after the other in index order.

    ## Observation Space
    The agents' grey picture, 84 x 84, the last 4 stacked (see ``envs.observe``):
    ``none`` the grid alone (A3C); ``holder`` the grid with one band row below it whose
    slot i shows mapped robot i's icon (milk bottle: busy, question mark: failed, empty:
    idle); ``separate`` the grid picture plus one map picture per mapped robot. Robots are
    told apart by grey level and shape (discs: pick-up robots, diamonds: mechanics).

    ## Rewards
    +10 to a pick-up robot for each pick and each drop, +10 to a mechanic for each repair.
    The env's reward is the team reward (their sum); ``info["agent_rewards"]`` has each.

    ## Starting State
    Robots on distinct random floor tiles, bottle j on the belt at column j, nobody failed.

    ## Episode End
    Truncation after ``max_steps`` (200) steps; the game has no terminal state.

    ## Info
    ``agent_rewards`` (N,), ``status`` (N,) of ``idle``/``busy``/``failed``, ``carrying``
    (P,), ``robots`` (N, 2), ``bottles`` (K,) (-1 while picked, ``width`` past the edge),
    ``boxes`` (B, 2), ``step`` and ``score`` (team reward so far).

    ## Arguments
    ``preset`` (``two-agent``, ``three-agent`` or ``None``), ``render_mode`` (``rgb_array``),
    and any field of :class:`envs.config.GameConfig` (``error_rate``, ``comm_map``,
    ``map_all``, ``width``, ``boxes``, ...), or ``config=GameConfig(...)`` whole.

    ## Version History
    * v0: first release, the rules of SPEC section 1.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self,
        preset: str | None = "two-agent",
        render_mode: str | None = None,
        config: GameConfig | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"invalid render_mode={render_mode!r}: allowed: None, rgb_array")
        self.config = config.replace(**overrides) if config is not None else make_config(preset, **overrides)
        self.render_mode = render_mode
        self.game = BatchedMilkFactory(self.config, 1)
        self.observation_space = observation_space(self.config)
        self.action_space = spaces.MultiDiscrete([5] * self.config.n_robots)
        self._colour = colour_renderer(self.config) if render_mode == "rgb_array" else None
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random if (seed is not None or not self._seeded) else None
        self._seeded = True
        self.game.reset_games([0], [rng])
        return self.game.observe()[0].copy(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.int64).reshape(1, -1)
        if action.shape[1] != self.config.n_robots or (action < 0).any() or (action > 4).any():
            raise ValueError(
                f"invalid action={action.ravel().tolist()!r}: one of 0..4 per robot ({self.config.n_robots} robots)"
            )
        rewards, truncated = self.game.step(action)
        obs = self.game.observe()[0].copy()
        return obs, float(rewards.sum()), False, bool(truncated[0]), self._info()

    def render(self) -> np.ndarray | None:
        if self._colour is None:
            return None
        return colour_frame(self.game.engine, 0, self._colour, self.game.engine.status())

    def _info(self) -> dict[str, Any]:
        return {key: value[0] for key, value in self.game.info().items()}
