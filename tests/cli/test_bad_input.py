"""Randomised bad input: every option of train, eval and sweep, drawn from values a hostile user types;
and damaged or odd folders and files given to ``vmap export --out`` and ``vmap report``.

For each drawn value the command either accepts it (it gets as far as the registry or the
evaluation, where a stub stops it: nothing runs) or refuses it with exit status 2, exactly
one ``Error`` line, no traceback, and no runs folder made. For each drawn folder, export and
report either do their work (a results folder that reads back, a report) or end with one
line on stderr, a non-zero exit status and no traceback, leaving every file as it was and
making no folder; a folder drawn with damage a result could be lost to is always refused.
Seeded, so a failure repeats.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from conftest import THREADS_ENV, Trained

from vmap_cli.cli.main import cli
from vmap_cli.store.results import read_results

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


def command_params(name: str) -> list[click.Parameter]:
    """The options of command ``name`` (the group imports a command when asked for it)."""
    return cli.get_command(click.Context(cli), name).params


def drawn_cases() -> list:
    rng = random.Random(20261214)
    cases = []
    for name in BASE:
        for param in command_params(name):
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
        options = [p for p in command_params(name) if isinstance(p, click.Option) and not p.is_flag]
        expected = {p.opts[0] for p in options if p.name not in NOT_DRAWN and not p.secondary_opts}
        assert {flag for command, flag in drawn if command == name} == expected, name
    assert len(drawn_cases()) > 200


# Damaged and odd results folders, for export --out and report ---------------------------------
COMMITTED = Path(__file__).resolve().parents[2] / "results" / "er-curriculum-3"
"""A small committed results folder (one run): what a drawn folder is made from."""
FOLDERS_DRAWN = 40
FILE_DAMAGE = ("garbage", "empty", "zeros", "other-header", "huge-field", "folder", "fifo", "link-loop", "link-nowhere")
"""What runs.csv or evaluations.csv may be instead of itself: each one export and report must refuse."""
FILE_ODD = ("absent", "cut", "crlf", "lines-shuffled")
"""What they may be that can go either way (a cut at a line end is a shorter file, CRLF lines are CSV)."""
PART_DRAWS = {
    "runs.csv": FILE_DAMAGE + FILE_ODD,
    "evaluations.csv": FILE_DAMAGE + FILE_ODD,
    "configs": ("absent", "a-file", "link-loop", "foreign-file", "toml-folder", "garbage-toml"),
    "top": ("foreign-file", "foreign-folder"),
}
"""A folder's parts and what each may be drawn as, besides intact (top: what lies beside export's own files)."""
REPORT_OUT = ("new", "new", "a-file", "fifo", "link-loop", "under-a-file", "name-too-long", "holding-files")


def drawn_folders() -> list:
    """One or two parts of the committed folder drawn damaged or odd, the rest intact; and report's --out."""
    rng = random.Random(20261220)
    cases = []
    for i in range(FOLDERS_DRAWN):
        kinds = dict.fromkeys(PART_DRAWS, "intact") | {"top": "nothing"}
        for part in rng.sample(sorted(PART_DRAWS), rng.choice((1, 1, 2))):
            kinds[part] = rng.choice(PART_DRAWS[part])
        kinds["report-out"] = rng.choice(REPORT_OUT)
        cases.append(pytest.param(i, kinds, id=f"{i} " + " ".join(f"{k}={v}" for k, v in kinds.items())))
    return cases


def _file_as(path: Path, kind: str, rng: random.Random) -> None:
    """``path`` (a copy of the committed file) turned into ``kind``."""
    good = path.read_bytes()
    if kind in ("intact", "garbage", "empty", "zeros", "other-header", "huge-field", "cut", "crlf", "lines-shuffled"):
        lines = good.splitlines(keepends=True)
        if kind == "lines-shuffled":
            rng.shuffle(lines)
        cut = rng.randrange(1, len(good) - 1)
        data = {
            "intact": good,
            "garbage": bytes([0xFF]) + rng.randbytes(rng.randrange(1, 400)),  # 0xFF: never UTF-8
            "empty": b"",
            "zeros": bytes(rng.randrange(1, 4096)),
            "other-header": b"id,score\n" + b"".join(lines[1:]),
            "huge-field": good + b"x" * 200_000 + b"\n",  # over the csv module's field limit
            "cut": good[:cut],
            "crlf": good.replace(b"\n", b"\r\n"),
            "lines-shuffled": b"".join(lines),
        }[kind]
        path.write_bytes(data)
        return
    path.unlink()
    if kind == "folder":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "link-loop":
        path.symlink_to(path.name)
    elif kind == "link-nowhere":
        path.symlink_to("nowhere")


def make_folder(root: Path, case: int, kinds: dict[str, str]) -> Path:
    """A copy of the committed folder, damaged as ``kinds`` says (the same every time for one case)."""
    rng = random.Random(case)
    folder = root / "results"
    shutil.copytree(COMMITTED, folder)
    for name in ("runs.csv", "evaluations.csv"):
        _file_as(folder / name, kinds[name], rng)
    configs = folder / "configs"
    toml = next(configs.glob("*.toml"))
    if kinds["configs"] in ("absent", "a-file", "link-loop"):
        shutil.rmtree(configs)
        if kinds["configs"] == "a-file":
            configs.write_text("not a folder\n")
        elif kinds["configs"] == "link-loop":
            configs.symlink_to("configs")
    elif kinds["configs"] == "foreign-file":
        (configs / "notes.txt").write_text("mine\n")
    elif kinds["configs"] == "toml-folder":
        toml.unlink()
        toml.mkdir()
    elif kinds["configs"] == "garbage-toml":
        toml.write_bytes(rng.randbytes(64))
    if kinds["top"] == "foreign-file":
        (folder / "README.md").write_text("my notes\n")
    elif kinds["top"] == "foreign-folder":
        (folder / "e1").mkdir()
    return folder


def odd_out(root: Path, kind: str) -> Path:
    """A --out for report: a new folder, or something no report folder can be."""
    if kind == "a-file":
        (root / "out").write_text("x")
    elif kind == "fifo":
        os.mkfifo(root / "out")
    elif kind == "link-loop":
        (root / "out").symlink_to("out")
    elif kind == "under-a-file":
        (root / "file").write_text("x")
        return root / "file" / "out"
    elif kind == "name-too-long":
        return root / ("o" * 300)
    elif kind == "holding-files":
        (root / "out").mkdir()
        (root / "out" / "notes.md").write_text("mine\n")
    return root / "out"


def snapshot(root: Path) -> dict[str, object]:
    """Every entry under ``root``, by what it is and holds (links and FIFOs are not followed, nor opened)."""
    found: dict[str, object] = {}
    for path in sorted(root.rglob("*")):
        name = str(path.relative_to(root))
        if path.is_symlink():
            found[name] = ("link", os.readlink(path))
        elif path.is_file():
            found[name] = path.read_bytes()
        else:
            found[name] = "folder" if path.is_dir() else "other"
    return found


def invoke(args: list[str]):
    """The command in this process, given 60 s: opening a FIFO would block it for ever."""
    signal.alarm(60)
    try:
        return CliRunner().invoke(cli, args, env=THREADS_ENV, prog_name="vmap")
    finally:
        signal.alarm(0)


def assert_one_line_refusal(result, before: dict, root: Path) -> None:
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code != 0 and "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
    assert snapshot(root) == before, "a refused command changed or made files"


NOT_ITSELF = ("folder", "fifo", "link-loop", "link-nowhere")
"""What export refuses at its own file names whatever else the folder holds: it did not write them."""


def must_refuse(kinds: dict[str, str], command: str) -> bool:
    """Whether the drawn folder holds damage a result could be lost to (export) or read wrong from (report)."""
    runs, evaluations, configs = kinds["runs.csv"], kinds["evaluations.csv"], kinds["configs"]
    if command == "export":
        # no runs.csv: a new folder, or one an export was killed in; evaluations without runs are no results
        damaged = runs in FILE_DAMAGE or (evaluations in FILE_DAMAGE and runs != "absent") or evaluations in NOT_ITSELF
        return damaged or configs in ("a-file", "link-loop", "foreign-file", "toml-folder") or kinds["top"] != "nothing"
    damaged = runs in (*FILE_DAMAGE, "absent") or evaluations in (*FILE_DAMAGE, "absent")
    return damaged or configs in ("absent", "a-file", "link-loop", "toml-folder", "garbage-toml")


@pytest.fixture(scope="module")
def exportable(cli_trained: Trained, tmp_path_factory: pytest.TempPathFactory) -> Trained:
    """A copy of the shared trained run's registry, for export to read."""
    runs_dir = tmp_path_factory.mktemp("exportable") / "runs"
    shutil.copytree(cli_trained.runs_dir, runs_dir)
    return Trained(runs_dir, cli_trained.run_id, cli_trained.output)


@pytest.mark.parametrize(("case", "kinds"), drawn_folders())
def test_export_into_a_damaged_or_odd_folder_adds_its_run_or_refuses_in_one_line(
    exportable: Trained, tmp_path: Path, case: int, kinds: dict[str, str]
) -> None:
    folder = make_folder(tmp_path, case, kinds)
    before = snapshot(tmp_path)
    result = invoke(["export", exportable.run_id, "--out", str(folder), "--runs-dir", str(exportable.runs_dir)])
    if result.exit_code == 0:
        assert not must_refuse(kinds, "export"), f"exported into {kinds}: {result.output}"
        assert exportable.run_id in {r.id for r in read_results(folder)}  # the folder reads back, with the run
        return
    assert_one_line_refusal(result, before, tmp_path)


@pytest.mark.parametrize(("case", "kinds"), drawn_folders())
def test_report_of_a_damaged_or_odd_folder_reports_or_refuses_in_one_line(
    tmp_path: Path, case: int, kinds: dict[str, str]
) -> None:
    folder = make_folder(tmp_path, case, kinds)
    out = odd_out(tmp_path, kinds["report-out"])
    before = snapshot(tmp_path)
    result = invoke(["report", str(folder), "--out", str(out), "--runs-dir", str(tmp_path / "runs")])
    if result.exit_code == 0:
        assert not must_refuse(kinds, "report") and kinds["report-out"] in ("new", "holding-files"), kinds
        assert (out / "report.md").is_file()
        return
    assert_one_line_refusal(result, before, tmp_path)
