"""The validated Milk Factory game config and its named presets.

Every number of SPEC section 1 is a field of :class:`GameConfig`; the presets are just
field values. Validation happens once, at construction, so that the engine, the renderer
and the three env faces can trust the config and a user gets one clear ``ConfigError`` (a ValueError)
naming the bad value and what is allowed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.validation import check_choice, check_names, check_number, check_types, fail

COMM_MAPS = ("none", "holder", "separate", "blank", "vector")
STATUS_MAPS = ("holder", "separate", "vector")
"""The map modes that carry the mapped robots' status (none and blank carry nothing)."""
STATUS_CODES = ("idle", "busy", "failed", "repairing")
"""What the map says of a mapped robot, in the order of the vector channel's one-hot entries (the holder's icons:
none, a bottle, a question mark, a wrench)."""
OBSERVATIONS = ("pixels", "grid")
PIXEL_TORSO_MIN = 20
"""The smallest frame the pixel ConvNet takes: conv 8x8 stride 4, then conv 4x4 stride 2 (agents/network.py)."""


@dataclass(frozen=True)
class GameConfig:
    """One Milk Factory layout and how the agents see it."""

    width: int = 5
    """Tiles per row (columns of the belt and the floor)."""
    height: int = 5
    """Tile rows, the belt (row 0) included."""
    n_pickup: int = 1
    """Pick-up robots: carry bottles from the belt to a box; fail at random."""
    n_mechanic: int = 1
    """Mechanics: repair failed pick-up robots; never fail."""
    n_bottles: int = 1
    """Bottles on the belt; bottle j starts at column j."""
    boxes: tuple[tuple[int, int], ...] = ((4, 2),)
    """(row, col) of every box, given as 'ROW,COL ROW,COL'; boxes lie on the floor (rows 1..height-1) and do not
    block."""
    milk_period: int = 3
    """Bottles advance one column after every step whose number is a multiple of this."""
    error_rate: float = 0.01
    """Probability per step that a working pick-up robot fails (ER)."""
    max_steps: int = 200
    """Episode length; ending there is a truncation, not a terminal state."""
    comm_map: str = dataclasses.field(default="holder", metadata={"choices": COMM_MAPS})
    """How the robots' statuses reach the network: 'none' (A3C, PPO), 'holder' (one picture), 'separate' (one per
    robot), 'blank' (a control without a map: the holder's picture, its band always empty) or 'vector' (beyond the
    paper: the same statuses as one-hot numbers beside the picture, not drawn; the network concatenates them to its
    convolutional features). none and blank go with --algo a3c/ppo, the others with vma3c/vmappo."""
    map_all: bool = False
    """Map every robot; the default is the paper's condensed rule (pick-up robots only)."""
    status_on_robots: bool = False
    """Ablation: draw each robot's status into its own sprite (off: status is hidden)."""
    observation: str = dataclasses.field(default="pixels", metadata={"choices": OBSERVATIONS})
    """'pixels' (grey 84x84 frames, the paper) or 'grid' (symbolic planes at grid resolution)."""
    frame_size: int = 84
    """Side of the square grey frame the network sees."""
    frame_stack: int = 4
    """How many of the latest pictures are stacked into one observation."""
    observation_radius: int = 0
    """Beyond the paper: each robot sees only the tiles within this many rows and columns of itself, egocentric
    and padded with wall beyond the factory, one view per robot (grid planes, or its own 84 x 84 picture); the map,
    when on, is the one thing every robot sees whole. 0: every robot sees the whole factory (the paper)."""

    def __post_init__(self) -> None:
        boxes = self.boxes
        if not isinstance(boxes, list | tuple) or not all(isinstance(b, list | tuple) for b in boxes):
            fail("boxes", boxes, "must be a list of (row, col) pairs, e.g. [[4, 0], [4, 4]]")
        if not all(isinstance(v, int | np.integer) and not isinstance(v, bool) for b in boxes for v in b):
            fail("boxes", boxes, "rows and columns must be integers")
        object.__setattr__(self, "boxes", tuple(tuple(int(v) for v in box) for box in boxes))
        check_types(self)
        _validate(self)

    @property
    def n_robots(self) -> int:
        """Robots in index order: pick-up robots first, then mechanics."""
        return self.n_pickup + self.n_mechanic

    @property
    def n_mapped(self) -> int:
        """Robots shown on the communication map (the condensed rule maps pick-up robots only)."""
        return self.n_robots if self.map_all else self.n_pickup

    @property
    def map_rows(self) -> int:
        """Tile rows a band of one slot per mapped robot (row-major) needs, whatever the mode."""
        return -(-self.n_mapped // self.width)

    @property
    def band_rows(self) -> int:
        """Tile rows of the holder band below the grid in the agents' picture (0 unless ``holder`` or ``blank``).

        ``blank`` draws the band and leaves it empty: the grid's rows shrink to make room for it
        (14 px a tile in two-agent against 17 px with no map), so an A3C that sees it differs
        from VMA3C in information only, not in the scale of its picture.
        """
        return self.map_rows if self.comm_map in ("holder", "blank") else 0

    @property
    def shows_status(self) -> bool:
        """Whether the map carries the mapped robots' status (holder, separate, vector), not nothing (none, blank)."""
        return self.comm_map in STATUS_MAPS

    @property
    def draws_status(self) -> bool:
        """Whether the status is drawn: in the picture's band or map pictures (holder, separate), or grid planes."""
        return self.comm_map in ("holder", "separate")

    @property
    def status_vector_size(self) -> int:
        """One-hot entries of the ``vector`` channel a frame: one of STATUS_CODES per mapped robot (0 otherwise)."""
        return self.n_mapped * len(STATUS_CODES) if self.comm_map == "vector" else 0

    @property
    def partial_view(self) -> bool:
        """Whether each robot sees its own window of the factory (``observation_radius`` > 0), not the whole."""
        return self.observation_radius > 0

    @property
    def view_side(self) -> int:
        """Tiles on a side of a robot's window: 2R + 1, the robot at its centre."""
        return 2 * self.observation_radius + 1

    @property
    def view_band_rows(self) -> int:
        """Tile rows of the holder band below a robot's own pixel window: its slots in rows of 2R + 1 (0 unless
        ``holder`` or ``blank``)."""
        return -(-self.n_mapped // self.view_side) if self.comm_map in ("holder", "blank") else 0

    @property
    def agent_names(self) -> tuple[str, ...]:
        """PettingZoo agent ids in robot index order."""
        return tuple(f"pickup_{i}" for i in range(self.n_pickup)) + tuple(
            f"mechanic_{i}" for i in range(self.n_mechanic)
        )

    def replace(self, **changes: Any) -> GameConfig:
        """A copy with some fields changed, validated again; an unknown field is a ValueError."""
        check_names(GameConfig, changes)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (boxes as lists), for JSON, TOML and checkpoints."""
        values = dataclasses.asdict(self)
        values["boxes"] = [list(box) for box in self.boxes]
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> GameConfig:
        """The inverse of :meth:`to_dict`; unknown keys are a ValueError naming them."""
        check_names(cls, values)
        return cls(**values)


def _validate(cfg: GameConfig) -> None:
    if cfg.width < 1:
        fail("width", cfg.width, "must be >= 1")
    if cfg.height < 2:
        fail("height", cfg.height, "must be >= 2 (row 0 is the belt, the floor needs a row)")
    if cfg.n_pickup < 1:
        fail("n_pickup", cfg.n_pickup, "must be >= 1 (the game needs a pick-up robot)")
    if cfg.n_mechanic < 0:
        fail("n_mechanic", cfg.n_mechanic, "must be >= 0")
    floor_tiles = cfg.width * (cfg.height - 1)
    if cfg.n_robots > floor_tiles:
        fail("robots", cfg.n_robots, f"at most {floor_tiles} (the floor tiles of a {cfg.width}x{cfg.height} grid)")
    if not 1 <= cfg.n_bottles <= cfg.width:
        fail("n_bottles", cfg.n_bottles, f"must be in 1..{cfg.width} (bottle j starts at column j)")
    if len(cfg.boxes) < 1:
        fail("boxes", cfg.boxes, "at least one box is needed")
    for box in cfg.boxes:
        if len(box) != 2 or not (1 <= box[0] < cfg.height and 0 <= box[1] < cfg.width):
            fail(
                "box", box, f"must be a (row, col) on the floor: row in 1..{cfg.height - 1}, col in 0..{cfg.width - 1}"
            )
    if len(set(cfg.boxes)) != len(cfg.boxes):
        fail("boxes", cfg.boxes, "box positions must be distinct")
    if cfg.milk_period < 1:
        fail("milk_period", cfg.milk_period, "must be >= 1")
    check_error_rate("error_rate", cfg.error_rate)
    if cfg.max_steps < 1:
        fail("max_steps", cfg.max_steps, "must be >= 1")
    if cfg.observation_radius < 0:
        fail("observation_radius", cfg.observation_radius, "must be >= 0 (0: every robot sees the whole factory)")
    if cfg.partial_view and cfg.observation == "pixels":
        min_side = 4 * (cfg.view_side + cfg.view_band_rows)
    else:
        min_side = max(4 * (cfg.height + cfg.band_rows), 4 * cfg.width)
    if cfg.frame_size < min_side:
        fail("frame_size", cfg.frame_size, f"must be >= {min_side} (4 px per tile)")
    if cfg.observation == "pixels" and cfg.frame_size < PIXEL_TORSO_MIN:
        fail(
            "frame_size", cfg.frame_size, f"must be >= {PIXEL_TORSO_MIN} (the pixel network's 8 x 8 and 4 x 4 kernels)"
        )
    if cfg.frame_stack < 1:
        fail("frame_stack", cfg.frame_stack, "must be >= 1")
    if cfg.observation == "pixels" and cfg.status_vector_size > cfg.frame_size:  # the status row of each frame
        needs = f"{cfg.status_vector_size} one-hot entries ({cfg.n_mapped} robots x {len(STATUS_CODES)})"
        fail("frame_size", cfg.frame_size, f"comm_map 'vector' needs a row of {needs}")
    if cfg.observation == "grid" and cfg.status_vector_size > cfg.width * cfg.height:  # the status plane
        fail("comm_map", cfg.comm_map, f"{cfg.status_vector_size} one-hot entries do not fit a grid plane")
    if cfg.partial_view and cfg.observation == "pixels" and cfg.comm_map == "separate":
        fail(
            "comm_map",
            cfg.comm_map,
            "'separate' draws one map picture per robot beside one whole-factory picture; a robot's own pixel "
            "window takes 'none', 'holder', 'blank' or 'vector'",
        )
    if cfg.partial_view and cfg.observation == "grid" and cfg.status_vector_size > cfg.view_side**2:
        fail(
            "observation_radius",
            cfg.observation_radius,
            f"comm_map 'vector' needs a view of {cfg.status_vector_size} cells for its one-hot entries",
        )


def check_error_rate(name: str, value: float) -> None:
    """An error rate is a probability; the one check for the game, evaluations at another ER and sweeps."""
    check_number(name, value, low=0, high=1)


PRESETS: dict[str, dict[str, Any]] = {
    "two-agent": dict(n_pickup=1, n_mechanic=1, n_bottles=1, boxes=((4, 2),)),
    "three-agent": dict(n_pickup=2, n_mechanic=1, n_bottles=2, boxes=((4, 0), (4, 4))),
    "four-agent": dict(n_pickup=3, n_mechanic=1, n_bottles=3, boxes=((4, 0), (4, 2), (4, 4))),
    "six-agent": dict(width=7, n_pickup=4, n_mechanic=2, n_bottles=4, boxes=((4, 0), (4, 2), (4, 4), (4, 6))),
    "ten-agent": dict(
        width=9, height=6, n_pickup=7, n_mechanic=3, n_bottles=6, boxes=((5, 0), (5, 2), (5, 4), (5, 6), (5, 8))
    ),
}


def make_config(preset: str | None = "two-agent", **overrides: Any) -> GameConfig:
    """The config of a named preset with some fields overridden (``preset=None``: the defaults)."""
    if preset is not None and preset not in PRESETS:
        check_choice("preset", preset, tuple(PRESETS))
    check_names(GameConfig, overrides)
    values: dict[str, Any] = dict(PRESETS[preset]) if preset is not None else {}
    values.update(overrides)
    return GameConfig(**values)


__all__ = ["COMM_MAPS", "OBSERVATIONS", "STATUS_MAPS", "GameConfig", "PRESETS", "make_config"]
