"""Click options generated from the settings dataclasses, and the two options every command shares.

No setting's option is written by hand: a new field of ``GameConfig``, ``LearnerConfig``,
``RunConfig``, ``EvalConfig`` or ``SweepConfig`` is a new option, its help the field's
docstring, its choices the field's ``choices`` metadata. Options default to None so that a
command knows what was given (and the dataclass supplies the rest); :func:`vmap_cli.store.config_args.to_args`
turns given values back into ``vmap train`` arguments, for the runs of a sweep.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable, Iterable
from typing import Any

import click

from agents.config import PPO_DEFAULTS
from agents.curriculum import parse_schedule
from envs.config import PRESETS
from envs.validation import ConfigError
from vmap_cli.store.config import ALGOS, SECTIONS, field_docs
from vmap_cli.store.config_args import option_name, shown_value

Decorator = Callable[[Any], Any]

runs_dir_option: Decorator = click.option(
    "--runs-dir",
    default="runs",
    show_default=True,
    envvar="VMAP_RUNS_DIR",
    help="The registry folder [env: VMAP_RUNS_DIR].",
)
json_option: Decorator = click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")


def _parse_boxes(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    if value is None:
        return None
    try:
        return tuple(tuple(int(v) for v in box.split(",")) for box in value.split())
    except ValueError:
        raise click.BadParameter(f"{value!r}: give boxes as 'ROW,COL ROW,COL', e.g. '4,0 4,4'") from None


def _parse_optional_float(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    if value is None or value.lower() == "none":
        return None if value is None else "none"
    try:
        return float(value)
    except ValueError:
        raise click.BadParameter(f"{value!r}: a number, or 'none'") from None


def _parse_er_schedule(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    if value is None:
        return None
    try:
        return parse_schedule(value)
    except ConfigError as exc:
        raise click.BadParameter(str(exc).removeprefix("invalid --er-schedule ")) from None


def _default_text(section: str | None, f: dataclasses.Field) -> str:
    """The default as a run gets it: the field's own, unless --preset or --algo sets it (``store.config.resolve``).

    A help that showed the dataclass's value alone would tell a ten-agent or PPO user the wrong number.
    """
    shown = shown_value(f.name, f.default)
    if section == "game" and f.name == "comm_map":
        by_algo = {mode: [a for a, m in ALGOS.items() if m == mode] for mode in dict.fromkeys(ALGOS.values())}
        return "; ".join(f"{mode} for {'/'.join(algos)}" for mode, algos in by_algo.items())
    if section == "game" and any(f.name in preset for preset in PRESETS.values()):
        return f"the --preset's; two-agent: {shown_value(f.name, PRESETS['two-agent'].get(f.name, f.default))}"
    if section == "learner" and f.name in PPO_DEFAULTS and PPO_DEFAULTS[f.name] != f.default:
        return f"{shown}; ppo/vmappo: {shown_value(f.name, PPO_DEFAULTS[f.name])}"
    return str(shown)


def _option(cls: type, f: dataclasses.Field, flag: str, dest: str, section: str | None = None) -> Decorator:
    kind = typing.get_type_hints(cls)[f.name]
    required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    default_text = "" if required or f.default is None else f" [default: {_default_text(section, f)}]"
    help_text = f"{field_docs(cls).get(f.name, '')}{default_text}"
    common: dict[str, Any] = {"default": None, "help": help_text, "required": required}
    if "choices" in f.metadata:
        return click.option(f"--{flag}", dest, type=click.Choice(f.metadata["choices"]), **common)
    if kind is bool:
        return click.option(f"--{flag}/--no-{flag}", dest, **common)
    if kind in (int, float, str):
        return click.option(f"--{flag}", dest, type=kind, **common)
    if kind == float | None:
        return click.option(f"--{flag}", dest, callback=_parse_optional_float, **common)
    if f.name == "boxes":
        return click.option(f"--{flag}", dest, callback=_parse_boxes, **common)
    if f.name == "er_schedule":
        return click.option(f"--{flag}", dest, callback=_parse_er_schedule, **common)
    return click.option(f"--{flag}", dest, type=str, **common)


def _apply(command: Any, options: list[Decorator]) -> Any:
    for option in reversed(options):  # click lists options in decoration order, bottom up
        command = option(command)
    return command


def config_options(
    exclude: Iterable[tuple[str, str]] = (), rename: dict[tuple[str, str], str] | None = None
) -> Decorator:
    """An option for every field of the run, game and learner sections; values land as ``section__field``.

    ``rename`` gives some fields another flag where the command has an option of that name already.
    """
    skipped, flags = set(exclude), rename or {}
    options = [
        _option(cls, f, flags.get((section, f.name), option_name(section, f.name)), f"{section}__{f.name}", section)
        for section, cls in SECTIONS.items()
        for f in dataclasses.fields(cls)
        if (section, f.name) not in skipped
    ]
    return lambda command: _apply(command, options)


def dataclass_options(cls: type) -> Decorator:
    """An option for every field of ``cls`` (a command's own settings); values land under the field's name."""
    options = [_option(cls, f, option_name(None, f.name), f.name) for f in dataclasses.fields(cls)]
    return lambda command: _apply(command, options)


def take_config_values(kwargs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Pop the ``section__field`` values given on the command line out of ``kwargs``, by section."""
    values: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
    for key in [k for k in kwargs if "__" in k]:
        section, name = key.split("__", 1)
        value = kwargs.pop(key)
        if value is not None:
            values[section][name] = value
    return values


def take_values(cls: type, kwargs: dict[str, Any]) -> dict[str, Any]:
    """Pop the given (not None) values of ``cls``'s fields out of ``kwargs``."""
    names = [f.name for f in dataclasses.fields(cls)]
    return {name: value for name in names if (value := kwargs.pop(name, None)) is not None}
