"""The error-rate curriculum (--er-schedule): the schedule, what the games see, resumption, the CLI."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner
from helpers import assert_same_tree

from agents.config import LearnerConfig
from agents.curriculum import close_schedule, error_rate_at, parse_schedule, schedule_text
from agents.sync import SyncTrainer
from envs.config import make_config
from envs.validation import ConfigError
from vmap_cli.cli.main import cli
from vmap_cli.store.config import resolve

pytestmark = pytest.mark.slow  # trains, or starts processes

torch.set_num_threads(1)

SOLO = make_config(
    None, width=3, height=3, n_pickup=2, n_mechanic=0, n_bottles=1, boxes=((2, 1),), error_rate=1.0, max_steps=400
)
"""Two pick-up robots and no mechanic: a failure lasts to the episode's end, so the games show every failure."""


def test_the_error_rate_is_linear_between_the_points_and_held_outside():
    schedule = ((100, 0.01), (300, 0.05), (400, 0.02))
    expected = {0: 0.01, 100: 0.01, 200: 0.03, 250: 0.04, 300: 0.05, 350: 0.035, 400: 0.02, 10**6: 0.02}
    for step, rate in expected.items():
        assert error_rate_at(schedule, step) == pytest.approx(rate), step


def test_the_command_line_form_round_trips_and_an_open_end_takes_the_runs_error_rate():
    assert parse_schedule("0:0.01, 250_000:0.01,500000:0.05") == ((0, 0.01), (250000, 0.01), (500000, 0.05))
    assert schedule_text(((0, 0.01), (500000, 0.05))) == "0:0.01,500000:0.05"
    opened = parse_schedule("0:0.01,500000")
    assert opened == ((0, 0.01), (500000, None)) and schedule_text(opened) == "0:0.01,500000"
    assert close_schedule(opened, 0.04) == ((0, 0.01), (500000, 0.04))
    config = resolve(cli_values={"game": {"error_rate": 0.03}, "learner": {"er_schedule": opened}})
    assert config.learner.er_schedule == ((0, 0.01), (500000, 0.03))


@pytest.mark.parametrize(
    "points, message",
    [
        (((0, 0.01), (0, 0.05)), "steps must increase"),
        (((-1, 0.01),), "steps must be integers >= 0"),
        (((0, 1.5),), "error rate in er_schedule"),
        (((0, "x"),), "error rates must be numbers"),
        ((0.01,), "list of (step, error rate) pairs"),
    ],
)
def test_a_bad_schedule_is_refused_with_what_is_wrong(points, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        LearnerConfig(er_schedule=points)


def test_the_games_fail_at_the_scheduled_rate_not_the_configs():
    """ER 0 for the updates that start at steps 0 and 10, then 1: no failure while it is 0, all failed at the end."""
    cfg = LearnerConfig(total_steps=40, num_envs=2, t_max=5, seed=0, stagger=False, er_schedule=((10, 0.0), (11, 1.0)))
    trainer = SyncTrainer(SOLO, cfg)
    seen = []
    trainer.train(
        40,
        lambda step, record: seen.append(
            (step, record["train/error_rate"], trainer.actor.env.game.engine.failed.copy())
        ),
    )
    assert [(step, rate) for step, rate, _ in seen] == [(10, 0.0), (20, 0.0), (30, 1.0), (40, 1.0)]
    assert not seen[1][2].any() and seen[-1][2].all()
    trainer.close()


def test_without_a_schedule_the_games_keep_the_configs_rate():
    trainer = SyncTrainer(SOLO, LearnerConfig(total_steps=10, num_envs=2, t_max=5, seed=0, stagger=False))
    records = []
    trainer.train(10, lambda step, record: records.append(record))
    assert "train/error_rate" not in records[0] and trainer.actor.env.game.engine.failed.all()
    trainer.close()


def test_a_run_resumed_mid_ramp_equals_an_uninterrupted_one():
    game = make_config("two-agent", observation="grid", error_rate=0.2, max_steps=40)
    cfg = LearnerConfig(total_steps=400, num_envs=2, t_max=5, seed=5, er_schedule=((0, 0.0), (400, 0.2)))
    straight = SyncTrainer(game, cfg)
    straight.train(400)
    first = SyncTrainer(game, cfg)
    first.train(200)
    resumed = SyncTrainer(game, cfg)
    resumed.load_state_dict(first.state_dict())
    resumed.train(400)
    for key, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key
    assert_same_tree(straight.actor.env.state_dict(), resumed.actor.env.state_dict())
    for trainer in (straight, first, resumed):
        trainer.close()


def test_a_schedule_that_stays_at_the_runs_error_rate_trains_exactly_as_none():
    """So a curriculum method held at the run's ER is the paper's run, bit for bit."""
    game = make_config("two-agent", observation="grid", error_rate=0.05, max_steps=40)
    plain = SyncTrainer(game, LearnerConfig(total_steps=200, num_envs=2, t_max=5, seed=2))
    flat = SyncTrainer(
        game, LearnerConfig(total_steps=200, num_envs=2, t_max=5, seed=2, er_schedule=((0, 0.05), (100, 0.05)))
    )
    plain.train(200)
    flat.train(200)
    for key, value in plain.model.state_dict().items():
        assert torch.equal(value, flat.model.state_dict()[key]), key
    assert_same_tree(plain.actor.env.state_dict(), flat.actor.env.state_dict())
    plain.close()
    flat.close()


def test_vmap_train_records_the_schedule_and_evaluates_at_the_runs_error_rate(tmp_path):
    """At checkpoint 400 the schedule trains at ER 0.025; its evaluation still plays the run's 0.05."""
    runs = tmp_path / "runs"
    args = ["train", "--observation", "grid", "--steps", "800", "--checkpoints", "2", "--eval-steps", "200"]
    args += ["--error-rate", "0.05", "--er-schedule", "0:0,800", "--runs-dir", str(runs)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    (record_file,) = runs.glob("*/run.json")
    record = json.loads(record_file.read_text())
    assert record["config"]["learner"]["er_schedule"] == [[0, 0.0], [800, 0.05]]
    assert record["config"]["game"]["error_rate"] == 0.05
    assert "er_schedule = [" in (record_file.parent / "config.toml").read_text()
    logged = next(e["episode_rewards"] for e in record["evaluations"] if e["step"] == 400)

    def replayed(*er: str) -> list[float]:
        checkpoint = f"{record['id']}:400"
        args = ["eval", "--checkpoint", checkpoint, "--steps", "200", "--json", "--runs-dir", str(runs), *er]
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0, result.output
        return json.loads(result.stdout)["episode_rewards"]

    assert logged == replayed() and logged != replayed("--error-rate", "0.025")


@pytest.mark.parametrize(
    "schedule, message",
    [
        ("0:0.01,x", "give STEP:ER points"),
        ("0:0.01,400:0.02", "must end at the run's error rate 0.05"),
        ("0:0.01,900000", "its last step is past the budget"),
    ],
)
def test_a_bad_schedule_on_the_command_line_is_one_line_and_writes_nothing(tmp_path, schedule, message):
    runs = tmp_path / "runs"
    args = ["train", "--steps", "800", "--checkpoints", "1", "--error-rate", "0.05", "--er-schedule", schedule]
    result = CliRunner().invoke(cli, [*args, "--runs-dir", str(runs)])
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output
    assert not runs.exists() or not any(runs.iterdir())


def test_a_sweep_passes_one_open_schedule_to_every_cell(tmp_path):
    args = ["sweep", "--name", "cur", "--er", "0.02,0.04", "--algo", "vma3c", "--steps", "800", "--checkpoints", "1"]
    args += ["--er-schedule", "0:0.01,400", "--runs-dir", str(tmp_path / "runs"), "--list"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 2 and all("--er-schedule 0:0.01,400 " in line for line in lines)
    again = CliRunner().invoke(cli, args)  # the same command continues the named sweep (it was refused once)
    assert again.exit_code == 0 and again.output == result.output, again.output
    other = CliRunner().invoke(cli, [a.replace("0:0.01,400", "0:0.02,400") for a in args])
    assert (
        other.exit_code == 2
        and "this sweep was made with" in other.output
        and "--er-schedule 0:0.01,400" in other.output
    )


def test_a_sweep_with_boxes_continues_with_the_same_boxes(tmp_path):
    args = ["sweep", "--name", "wide", "--er", "0.02", "--algo", "vma3c", "--steps", "800", "--checkpoints", "1"]
    args += ["--boxes", "4,0 4,4", "--runs-dir", str(tmp_path / "runs"), "--list"]
    first, again = CliRunner().invoke(cli, args), CliRunner().invoke(cli, args)
    assert first.exit_code == again.exit_code == 0 and first.output == again.output
    continued = CliRunner().invoke(cli, ["sweep", "--name", "wide", "--runs-dir", str(tmp_path / "runs"), "--list"])
    assert continued.exit_code == 0 and "--boxes '4,0 4,4'" in continued.output, continued.output


def test_one_schedule_is_one_method_at_every_error_rate_in_a_report():
    from vmap_cli.analysis.report import method_of
    from vmap_cli.store.results import RunResult

    def named(error_rate: float) -> str:
        values = {"game": {"error_rate": error_rate}, "learner": {"er_schedule": parse_schedule("0:0.01,500000")}}
        return method_of(RunResult(row={"id": "x"}, config=resolve(cli_values=values)))

    assert named(0.03) == named(0.05) == "VMA3C er_schedule=0:0.01,500000"
    fixed = resolve(cli_values={"game": {"error_rate": 0.05}, "learner": {"er_schedule": ((0, 0.05),)}})
    assert method_of(RunResult(row={"id": "y"}, config=fixed)) == "VMA3C er_schedule=0"
