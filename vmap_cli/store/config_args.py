"""A config's settings spelled as ``vmap train`` arguments: the option names and how values are written.

The command line's options are generated from these names (:mod:`vmap_cli.cli.options`), and
a sweep writes each run's settings back as arguments with :func:`to_args`: one spelling for both.
"""

from __future__ import annotations

from typing import Any

from agents.curriculum import schedule_text

ALIASES = {("learner", "total_steps"): "steps"}
"""Option names that read better than the field names; everything else is the field name in kebab case."""


def option_name(section: str | None, name: str) -> str:
    return ALIASES.get((section, name), name).replace("_", "-")


def shown_value(name: str, value: Any) -> Any:
    """A setting's value as its option takes it."""
    if name == "er_schedule":
        return schedule_text(value)  # '0:0.01,500000:0.05'
    if isinstance(value, tuple | list) and value and isinstance(value[0], tuple | list):
        return " ".join(",".join(str(v) for v in item) for item in value)  # boxes: '4,0 4,4'
    return value


def to_args(values: dict[str, dict[str, Any]]) -> list[str]:
    """``vmap train`` arguments that give these section values (the inverse of the generated options)."""
    args: list[str] = []
    for section, fields in values.items():
        for name, value in fields.items():
            flag = option_name(section, name)
            if isinstance(value, bool):
                args.append(f"--{flag}" if value else f"--no-{flag}")
            else:
                args += [f"--{flag}", str(shown_value(name, value))]
    return args
