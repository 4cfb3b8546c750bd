"""Randomised bad input: every option of train, eval and sweep, drawn from values a hostile user types.

For each drawn value the command either accepts it (it gets as far as the registry or the
evaluation, where a stub stops it: nothing runs) or refuses it with exit status 2, exactly
one ``Error`` line, no traceback, and no runs folder made. Seeded, so a failure repeats.
"""

from __future__ import annotations

import random
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from conftest import THREADS_ENV

from vmap_cli.cli.main import cli

pytestmark = pytest.mark.slow  # trains, or starts processes

BAD_VALUES = ("-1", "0", "-0.5", "1e308", "1000000000000", "nan", "inf", "-inf", "", "abc", "[1]", "true", "1,2")
DRAWS_PER_OPTION = 4
NOT_DRAWN = {"runs_dir", "as_json", "config_file", "resume_id", "sweep_id", "quiet", "checkpoint", "video", "help"}
BASE = {
    "train": ("--steps", "80", "--checkpoints", "1", "--eval-steps", "200", "--num-envs", "4"),
    "eval": ("--policy", "scripted", "--steps", "200"),
    "sweep": ("--er", "0.01", "--steps", "80", "--checkpoints", "1", "--eval-steps", "200"),
}
STOP_AT = {  # where each command has validated everything and would start to act
    "train": "vmap_cli.cli.commands.train.open_registry",
    "eval": "vmap_cli.cli.commands.evaluate.evaluate",
    "sweep": "vmap_cli.cli.commands.sweep.create_or_join",  # after every cell's config is checked
}


class Accepted(Exception):
    """The command validated its input and reached the point where it would act."""


def _accept(*args, **kwargs):
    raise Accepted


def drawn_cases() -> list:
    rng = random.Random(20261214)
    cases = []
    for name in BASE:
        for param in cli.commands[name].params:
            if not isinstance(param, click.Option) or param.is_flag or param.name in NOT_DRAWN:
                continue
            if param.secondary_opts:  # --x/--no-x switches take no value
                continue
            flag = param.opts[0]
            for value in rng.sample(BAD_VALUES, DRAWS_PER_OPTION):
                cases.append(pytest.param(name, flag, value, id=f"{name} {flag} {value!r}"))
    return cases


@pytest.mark.parametrize(("command", "flag", "value"), drawn_cases())
def test_a_bad_value_is_refused_in_one_line_or_accepted(tmp_path: Path, monkeypatch, command, flag, value):
    monkeypatch.setattr(STOP_AT[command], _accept)
    runs_dir = tmp_path / "runs"
    args = [command, *BASE[command], flag, value, "--runs-dir", str(runs_dir)]
    result = CliRunner().invoke(cli, args, env=THREADS_ENV, prog_name="vmap")
    if isinstance(result.exception, Accepted):
        return  # a valid value: nothing to refuse
    assert result.exit_code == 2, f"exit {result.exit_code} for {flag} {value!r}: {result.output}{result.exception!r}"
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error")]
    assert len(errors) == 1, result.output
    assert not runs_dir.exists(), f"{flag} {value!r} was refused but made {runs_dir}"


def test_the_draws_cover_every_option_of_every_command():
    drawn = {(case.values[0], case.values[1]) for case in drawn_cases()}
    for name in BASE:
        options = [p for p in cli.commands[name].params if isinstance(p, click.Option) and not p.is_flag]
        expected = {p.opts[0] for p in options if p.name not in NOT_DRAWN and not p.secondary_opts}
        assert {flag for command, flag in drawn if command == name} == expected, name
    assert len(drawn_cases()) > 200
