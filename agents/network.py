"""The shared network: a ConvNet torso, one linear critic and one softmax actor head per robot.

Torsos by observation (SPEC section 3, the paper's Fig. 6 and Lemma 2):

* pixels (``none`` / ``holder``), input (S, 84, 84): conv 16@8x8/4, conv 32@4x4/2, fc 256, ReLU.
* pixels ``separate``, input (V, S, 84, 84): V = 1 + M towers of that ConvNet, one for the
  grid and one per map picture, each with its own weights, their features concatenated
  before the fc layer. The towers run as one grouped convolution (``groups=V``), which is
  exactly V independent ConvNets, in one kernel call.
* grid, input (S, C, H, W): two 3x3 convs (32, 64) at grid resolution, fc 256 (beyond the
  paper, for quick checks).
* ``vector`` (beyond the paper): the pixels or grid torso on the pictures alone; each stacked
  frame's status entries (one-hot, :mod:`envs.observe`) are concatenated to the flattened
  convolutional features before the fc layer, the same information as the map, not drawn.
* partial views (``observation_radius`` R > 0, beyond the paper), input (N, S, C, K, K) on the
  grid or (N, S, 84, 84) in pixels: the grid or pixels torso applied robot by robot, batched
  (the robots' windows as a batch of B x N), the robot's one-hot index joined to its
  convolutional features at the fc layer; head i is one shared 5-way head on robot i's
  features, and the critic reads the mean of the team's.

``memory='lstm'`` (beyond the paper): an LSTM of 256 after the fc layer, the heads reading
its output, so that a robot can remember what the 4-frame stack forgets (that it picked a
bottle 3 steps ago). A recurrent network plays with :meth:`ActorCritic.step`, carrying its state
(:data:`agents.config.MEMORIES`), and learns from a rollout with :meth:`ActorCritic.unroll`, which runs the
torso on every step at once and the LSTM over the steps in order, its state reset where an episode ended.

All parameters are shared between the robots; actor head i is robot i's policy.

The learning model's pixel torsos run in the channels-last memory format
(:data:`CHANNELS_LAST`), which oneDNN's training kernels prefer on these CPUs. The acting
copies (:func:`make_acting_model`) hold the same weights in the run's precision: fp32 in
NCHW, faster for fp32 inference at 16 to 50 observations, or bf16 in channels-last (measured
in bench/parts.py).
"""

from __future__ import annotations

import contextlib
import math

import torch
from torch import nn

from agents.config import MEMORIES
from envs.config import GameConfig
from envs.engine import N_ACTIONS
from envs.observe import observation_shape


def _conv_out(size: int) -> int:
    return ((size - 8) // 4 + 1 - 4) // 2 + 1


CHANNELS_LAST = True
"""Pixel torsos in channels-last layout, unless :func:`make_model` is told otherwise."""


FEATURES = 256
"""The fc layer's width, and the LSTM's."""


class ActorCritic(nn.Module):
    """``forward(obs uint8) -> (logits (B, N, 5), value (B,))``; recurrent: ``step(obs, state)``, ``unroll``."""

    def __init__(
        self,
        obs_shape: tuple[int, ...],
        n_robots: int,
        observation: str = "pixels",
        status_inputs: int = 0,
        memory: str = "none",
        per_robot: bool = False,
    ) -> None:
        """``status_inputs``: one-hot status entries a frame carries beside the picture (``comm_map='vector'``,
        :mod:`envs.observe`): they skip the convolutions and join their features at the fc layer.
        ``memory``: one of :data:`agents.config.MEMORIES`. ``per_robot``: each robot acts from its own view, the
        observation's first axis (partial views)."""
        super().__init__()
        if memory not in MEMORIES:
            raise ValueError(f"memory {memory!r}: allowed {', '.join(MEMORIES)}")
        self.obs_shape = tuple(obs_shape)
        self.n_robots = n_robots
        self.status_inputs = status_inputs
        self.memory = memory
        self.grid = observation == "grid"
        if per_robot and len(obs_shape) != (5 if self.grid else 4):
            raise ValueError(f"per_robot needs one view a robot, (N, S, ...); got the shape {tuple(obs_shape)}")
        self.per_robot = per_robot
        """Each robot acts from its own window (input (N, S, C, K, K) or (N, S, F, F)), the torso applied robot by
        robot."""
        self.stack = obs_shape[1] if self.per_robot else obs_shape[0]
        extra = status_inputs * self.stack  # the entries of every stacked frame
        extra += n_robots if self.per_robot else 0  # the robot's index, one-hot
        if observation == "grid":
            stack, planes, h, w = obs_shape[-4:]
            planes -= 1 if status_inputs else 0  # the status plane is no picture
            self.torso = nn.Sequential(
                nn.Flatten(1, 3) if self.per_robot else nn.Flatten(1, 2),
                nn.Conv2d(stack * planes, 32, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(32, 64, 3, padding=1),
                nn.ReLU(),
                nn.Flatten(),
                nn.Linear(64 * h * w + extra, FEATURES),
                nn.ReLU(),
            )
            self.scale = 1.0
        else:
            views = obs_shape[0] if len(obs_shape) == 4 and not per_robot else 1
            stack, size = obs_shape[-3], obs_shape[-1]
            side = _conv_out(size)
            self.torso = nn.Sequential(
                nn.Flatten(1, -3) if len(obs_shape) == 4 else nn.Identity(),  # V views (or N robots') as channels
                nn.Conv2d(views * stack, views * 16, 8, stride=4, groups=views),
                nn.ReLU(),
                nn.Conv2d(views * 16, views * 32, 4, stride=2, groups=views),
                nn.ReLU(),
                nn.Flatten(),
                nn.Linear(views * 32 * side * side + extra, FEATURES),
                nn.ReLU(),
            )
            self.scale = 1.0 / 255.0
        self.channels_last = observation != "grid" and CHANNELS_LAST
        self.core = nn.LSTM(FEATURES, FEATURES) if memory == "lstm" else None
        self.critic = nn.Linear(FEATURES, 1)
        # N heads of 5 logits, one matmul; one shared head applied to each robot's own features
        self.actors = nn.Linear(FEATURES, N_ACTIONS if self.per_robot else n_robots * N_ACTIONS)

    @property
    def recurrent(self) -> bool:
        return self.core is not None

    def prepare(
        self, obs: torch.Tensor, dtype: torch.dtype = torch.float32, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """uint8 observations as the first layer's input: (B, channels, H, W) in this model's layout, scaled.

        ``dtype`` is the one the first layer computes in (bf16 under bf16 autocast): 0..255 are
        exact in bf16 and the scaling rounds once, so the numbers are those of scaling in fp32
        and letting autocast cast. It reads no weights, so the pipeline's acting thread prepares
        the next training batch with the learning model while the learning thread trains it.
        ``out`` (of ``dtype``, in its own layout) receives the result: the same numbers, in place.
        """
        x = self.torso[0](obs)
        if out is not None:
            return out.copy_(x).mul_(self.scale)
        if self.channels_last and not self.per_robot:  # re-laid out while still uint8: a quarter of the bytes
            x = x.contiguous(memory_format=torch.channels_last)  # (per robot: once cut into windows, _features)
        return x.to(dtype).mul_(self.scale)  # the copy keeps the layout

    def input_dtype(self, device: torch.device) -> torch.dtype:
        """The dtype the first layer computes in on ``device`` here: autocast's when it is on, else the weights'."""
        if torch.is_autocast_enabled(device.type):
            return torch.get_autocast_dtype(device.type)
        return self.critic.weight.dtype

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs``: uint8 observations, or the floats :meth:`prepare` made of them (a network without memory)."""
        if self.recurrent:
            raise TypeError("a recurrent network plays with step(obs, state) and learns with unroll(...)")
        return self._heads(self._features(obs))

    def initial_state(self, batch: int, device: torch.device | str = "cpu") -> torch.Tensor | None:
        """``batch`` games' memory at an episode's start: zeros (2, batch, 256), the LSTM's (h, c), or with partial
        views (2, batch, N, 256), one state a robot; None without memory."""
        if not self.recurrent:
            return None
        robots = (self.n_robots,) if self.per_robot else ()
        return torch.zeros((2, batch, *robots, FEATURES), device=device)

    def step(
        self, obs: torch.Tensor, state: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """One step of play: ``(logits, value, the state after obs)``; ``state`` from :meth:`initial_state`.

        Without memory, ``forward`` with the state passed through (None). The state stays fp32
        whatever the precision the cell computes in, so that a checkpoint holds it exactly.
        """
        features = self._features(obs)
        if not self.recurrent:
            return *self._heads(features), None
        output, state = self._remember(features.unsqueeze(0), state)
        return *self._heads(output[0]), state

    def unroll(
        self, obs: torch.Tensor, state: torch.Tensor | None, ended: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A rollout's outputs, (T*B, N, 5) and (T*B,), time-major as ``obs`` (T*B, ...) is.

        ``state``: the memory before the rollout's first step; ``ended`` (T, B): the episodes
        that ended at each step, whose memory restarts at zero for the next one. The torso runs
        on all T*B observations at once, the LSTM on each stretch of steps between two episode ends
        as one sequence (3-5x faster than a cell called step by step, whose weight gradients are
        summed once a step). Without memory: ``forward``.
        """
        if not self.recurrent:
            return self(obs)
        features = self._features(obs).unflatten(0, (ended.shape[0], -1))  # (T, B or B x N, 256)
        cuts = (torch.nonzero(ended.any(dim=1)).flatten() + 1).tolist()
        outputs, start = [], 0
        for stop in [*cuts, ended.shape[0]]:
            if stop > start:
                output, state = self._remember(features[start:stop], state)
                outputs.append(output)
                state = forget(state, ended[stop - 1])
            start = stop
        return self._heads(torch.cat(outputs).flatten(0, 1))

    def _features(self, obs: torch.Tensor) -> torch.Tensor:
        """The fc layer's output: (B, 256), or (B x N, 256) robot-major within a game with partial views."""
        x = obs if obs.is_floating_point() else self.prepare(obs, self.input_dtype(obs.device))
        if self.per_robot:  # (B, N x S x C, K, K) -> a batch of B x N windows
            x = x.unflatten(1, (self.n_robots, -1)).flatten(0, 1)
            if self.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
        beside = []
        if self.status_inputs:
            x, status = self._split(x)
            beside.append(status)
        if self.per_robot:
            beside.append(torch.eye(self.n_robots, device=x.device).repeat(x.shape[0] // self.n_robots, 1))
        if not beside:
            return self.torso[1:](x)
        convolved = self.torso[1:-2](x)  # the convolutions and the flatten
        return self.torso[-2:](torch.cat([convolved, *(b.to(convolved.dtype) for b in beside)], dim=1))

    def _remember(self, features: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM over a sequence (L, B, 256) in its weights' dtype: its outputs in the features' dtype, the
        last (h, c) in fp32.

        Outside autocast: a bf16 training's autocast would run the fp32 learning model's LSTM in
        bf16, which oneDNN cannot do on a CPU without native bf16 (AVX2: "could not create a
        primitive descriptor"); the LSTM is small beside the torso, so fp32 costs little.
        """
        dtype = self.core.weight_ih_l0.dtype
        games = state.shape[1]
        state = state.flatten(1, -2)  # with partial views each robot's state is one sequence of the batch
        device = features.device.type
        outside = device != "meta" and torch.is_autocast_enabled(device)  # "meta" (the budget) has no autocast
        with torch.autocast(device, enabled=False) if outside else contextlib.nullcontext():
            output, (h, c) = self.core(features.to(dtype), (state[:1].to(dtype), state[1:].to(dtype)))
        remembered = torch.cat([h, c]).float()
        return output.to(features.dtype), remembered.unflatten(1, (games, -1)) if self.per_robot else remembered

    def _heads(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.actors(features).view(-1, self.n_robots, N_ACTIONS)
        if self.per_robot:  # the team's value from the mean of its robots' features
            features = features.view(-1, self.n_robots, FEATURES).mean(dim=1)
        return logits, self.critic(features).squeeze(-1)

    def _split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A prepared ``vector`` input as (the pictures, the status entries (B, stack x status_inputs))."""
        k = self.status_inputs
        if self.grid:  # (B, S x (C + 1), H, W): each frame's last plane holds its entries
            planes = x.unflatten(1, (self.stack, -1))
            return planes[:, :, :-1].flatten(1, 2), planes[:, :, -1].flatten(2)[..., :k].flatten(1)
        return x[..., :-1, :], x[..., -1, :k].flatten(1)  # (B, S, F + 1, F): each frame's last row


def forget(state: torch.Tensor, ended: torch.Tensor) -> torch.Tensor:
    """A recurrent state (2, B, ...) with the games where ``ended`` (B,) restarted from an empty memory."""
    return state * ~ended.view(1, -1, *[1] * (state.dim() - 2))


def input_shape(obs_shape: tuple[int, ...]) -> tuple[int, int, int]:
    """The shape of one observation as the first layer takes it (:meth:`ActorCritic.prepare`): (channels, H, W)."""
    return (math.prod(obs_shape[:-2]), *obs_shape[-2:])


def make_model(game: GameConfig, channels_last: bool | None = None, memory: str = "none") -> ActorCritic:
    """The network for ``game``'s observations and robots (channels-last: :data:`CHANNELS_LAST` by default)."""
    model = ActorCritic(
        observation_shape(game), game.n_robots, game.observation, game.status_vector_size, memory, game.partial_view
    )
    if channels_last is not None:
        model.channels_last = channels_last and game.observation != "grid"
    return model.to(memory_format=torch.channels_last) if model.channels_last else model


def make_acting_model(game: GameConfig, dtype: torch.dtype, memory: str = "none") -> ActorCritic:
    """The copy of the network that plays (its weights loaded from the learning model), for ``dtype``.

    fp32: NCHW, the faster layout for fp32 inference at 16 to 50 observations. bf16: the
    weights themselves in bf16, channels-last, which oneDNN runs on AMX at about twice the
    speed of fp32 NCHW at 16 observations (bench/parts.py); no autocast, so no cast of the
    weights at every prediction. Its layers compute as bf16 autocast would, bias included.
    """
    if dtype == torch.float32:
        return make_model(game, channels_last=False, memory=memory)
    return make_model(game, channels_last=True, memory=memory).to(dtype)
