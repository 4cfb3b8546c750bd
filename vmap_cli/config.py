"""The run config: game, learner and run settings, resolved from defaults, TOML and the command line.

The three dataclasses (``envs.config.GameConfig``, ``agents.config.LearnerConfig`` and
:class:`RunConfig` here) are the single source: the click options of ``vmap train`` and
the sections of a TOML config file are derived from their fields, and each option's help
is its field's docstring. Precedence: defaults < preset < ``--algo`` < TOML file < options
given on the command line. The resolved config is what a run records (``config.toml``),
and ``vmap train --config runs/RUN/config.toml`` reproduces the run.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import tomli_w

from agents.config import LearnerConfig
from envs.config import PRESETS, GameConfig, make_config

ALGOS = {"a3c": "none", "vma3c": "holder"}
"""An algorithm is the learner with a map mode: A3C sees no map, VMA3C the holder picture."""


@dataclass(frozen=True)
class RunConfig:
    """What a run is, beyond the game and the learner."""

    preset: str = "two-agent"
    """Factory layout the game starts from (two-agent, three-agent)."""
    algo: str = "vma3c"
    """a3c (no map) or vma3c (the visual communication map; holder unless --comm-map says otherwise)."""
    eval_steps: int = 10_000
    """Steps each checkpoint is evaluated over (the paper: 10,000 = 50 episodes)."""
    eval_greedy: bool = False
    """Evaluate with the heads' argmax instead of sampling from them."""
    frames_every: int = 5
    """Log the frames of one evaluation episode at every n-th checkpoint (and the last)."""

    def __post_init__(self) -> None:
        for name, kind in (("preset", str), ("algo", str), ("eval_greedy", bool)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: must be a {kind.__name__}")
        if self.preset not in PRESETS:
            raise ValueError(f"invalid preset={self.preset!r}: allowed: {', '.join(PRESETS)}")
        if self.algo not in ALGOS:
            raise ValueError(f"invalid algo={self.algo!r}: allowed: {', '.join(ALGOS)}")
        if isinstance(self.eval_steps, bool) or not isinstance(self.eval_steps, int) or self.eval_steps < 1:
            raise ValueError(f"invalid eval_steps={self.eval_steps!r}: must be an integer >= 1")
        if isinstance(self.frames_every, bool) or not isinstance(self.frames_every, int) or self.frames_every < 1:
            raise ValueError(f"invalid frames_every={self.frames_every!r}: must be >= 1")


@dataclass(frozen=True)
class ResolvedConfig:
    run: RunConfig
    game: GameConfig
    learner: LearnerConfig

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": dataclasses.asdict(self.run),
            "game": self.game.to_dict(),
            "learner": {k: v for k, v in dataclasses.asdict(self.learner).items()},
        }

    def to_toml(self) -> str:
        """TOML has no null: a None (e.g. no reward clipping) is written as the string "none"."""
        data = self.to_dict()
        for section in data.values():
            for key, value in section.items():
                if value is None:
                    section[key] = "none"
        return tomli_w.dumps(data)


SECTIONS: dict[str, type] = {"run": RunConfig, "game": GameConfig, "learner": LearnerConfig}
# Option names that read better than the field names; everything else is the field name in kebab case.
ALIASES = {("learner", "total_steps"): "steps"}


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal under it in the class body)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, after in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                docs[node.target.id] = " ".join(str(after.value.value).split())
    return docs


def option_name(section: str, name: str) -> str:
    return ALIASES.get((section, name), name).replace("_", "-")


def all_fields() -> list[tuple[str, dataclasses.Field]]:
    """(section, field) of every setting, in the order options are listed."""
    return [(section, f) for section, cls in SECTIONS.items() for f in dataclasses.fields(cls)]


def read_toml(path: Path) -> dict[str, dict[str, Any]]:
    """A TOML config file as sections; unknown sections or keys are a ValueError naming them."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"invalid config={str(path)!r}: no such file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"invalid config={str(path)!r}: not valid TOML ({exc})") from None
    for section, values in data.items():
        if section not in SECTIONS or not isinstance(values, dict):
            raise ValueError(f"invalid config section [{section}] in {path}: allowed: {', '.join(SECTIONS)}")
        known = {f.name for f in dataclasses.fields(SECTIONS[section])}
        for key in values:
            if key not in known:
                raise ValueError(f"invalid config key {section}.{key} in {path}: allowed: {', '.join(sorted(known))}")
    return data


def _none(value: Any) -> Any:
    return None if isinstance(value, str) and value.lower() == "none" else value


def resolve(
    file_values: dict[str, dict[str, Any]] | None = None, cli_values: dict[str, dict[str, Any]] | None = None
) -> ResolvedConfig:
    """Merge defaults < preset < algo < file < command line into validated configs.

    A value of the wrong type (e.g. from a TOML file) is a ValueError naming it, like a bad value.
    """
    try:
        return _resolve(file_values, cli_values)
    except TypeError as exc:
        raise ValueError(f"invalid config value: {exc}") from None


def _resolve(
    file_values: dict[str, dict[str, Any]] | None, cli_values: dict[str, dict[str, Any]] | None
) -> ResolvedConfig:
    merged: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
    for layer in (file_values or {}, cli_values or {}):
        for section, values in layer.items():
            merged[section].update(values)
    run = RunConfig(**merged["run"])
    game_values = dict(merged["game"])
    if "comm_map" not in game_values:
        game_values["comm_map"] = ALGOS[run.algo]
    elif run.algo == "a3c" and game_values["comm_map"] != "none":
        raise ValueError(
            f"invalid comm_map={game_values['comm_map']!r} for algo a3c: A3C sees no map (use --algo vma3c for a map)"
        )
    elif run.algo == "vma3c" and game_values["comm_map"] == "none":
        raise ValueError("invalid comm_map='none' for algo vma3c: VMA3C needs a map (holder or separate)")
    if "boxes" in game_values:
        boxes = game_values["boxes"]
        if not isinstance(boxes, list | tuple) or not all(isinstance(b, list | tuple) for b in boxes):
            raise ValueError(f"invalid boxes={boxes!r}: a list of [row, col] pairs, e.g. [[4, 0], [4, 4]]")
        game_values["boxes"] = tuple(tuple(b) for b in boxes)
    game = make_config(run.preset, **game_values)
    learner_values = {k: _none(v) for k, v in merged["learner"].items()}
    learner = LearnerConfig(**learner_values)
    if run.eval_steps < game.max_steps:
        raise ValueError(f"invalid eval_steps={run.eval_steps!r}: at least one episode ({game.max_steps} steps)")
    if learner.mode == "async" and learner.device != "cpu":
        raise ValueError(f"invalid device={learner.device!r} for mode async: Hogwild workers run on the cpu")
    return ResolvedConfig(run, game, learner)


def from_dict(data: dict[str, dict[str, Any]]) -> ResolvedConfig:
    """A config as recorded in a run (``ResolvedConfig.to_dict``)."""
    return resolve(file_values=data)
