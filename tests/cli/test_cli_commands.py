"""Every ``vmap`` command end to end on tiny budgets: train, eval, sweep, plot, runs, --help, a real process."""

from __future__ import annotations

import importlib.metadata
import json
from pathlib import Path

import cv2
import pytest
from click.testing import CliRunner
from conftest import TINY, Trained, read_record, run_cli, run_dirs, vmap_process

from agents.config import PPO_DEFAULTS, LearnerConfig
from agents.evaluate import model_policy
from envs.config import make_config
from envs.optimum import optimum
from vmap_cli.cli.commands import evaluate as evaluate_command
from vmap_cli.cli.main import cli

pytestmark = pytest.mark.slow  # trains, or starts processes

ROW_FIELDS = {"id", "preset", "algo", "error_rate", "seed", "status", "steps", "best_mean"}


def json_out(result) -> object:
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def assert_images(paths: list[Path]) -> None:
    for path in paths:
        assert path.is_file() and path.stat().st_size > 0, path
        if path.suffix == ".png":
            image = cv2.imread(str(path))
            assert image is not None and image.ndim == 3 and min(image.shape[:2]) > 50, path
        else:
            text = path.read_text()
            assert text.lstrip().startswith("<?xml") and "<svg" in text and text.rstrip().endswith("</svg>"), path


def test_train_writes_a_complete_run(cli_trained: Trained) -> None:
    run_dir = cli_trained.run_dir
    assert {p.name for p in run_dir.iterdir()} >= {"run.json", "config.toml", "checkpoints", "log.mcap", ".heartbeat"}
    record = read_record(run_dir)
    assert record["status"] == "finished" and record["steps"] == 800
    assert [c["step"] for c in record["checkpoints"]] == [400, 800]
    assert [c["kind"] for c in record["checkpoints"]] == ["model", "full"]  # --keep-checkpoints models, the default
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [
        "step-000000400-model.pt",
        "step-000000800.pt",
    ]
    assert f"run {cli_trained.run_id}: finished at step 800" in cli_trained.output
    assert "[learner]" in (run_dir / "config.toml").read_text()

    rows = json_out(run_cli("runs", "list", "--json", "--runs-dir", cli_trained.runs_dir))
    assert len(rows) == 1 and ROW_FIELDS <= rows[0].keys()
    row = rows[0]
    assert (row["id"], row["preset"], row["algo"], row["error_rate"], row["seed"]) == (
        cli_trained.run_id,
        "two-agent",
        "vma3c",
        0.01,
        1,
    )
    assert (row["status"], row["steps"]) == ("finished", 800) and isinstance(row["best_mean"], float)

    table = run_cli("runs", "list", "--runs-dir", cli_trained.runs_dir)
    assert table.exit_code == 0 and cli_trained.run_id in table.output and "finished" in table.output

    shown = json_out(run_cli("runs", "show", cli_trained.run_id, "--json", "--runs-dir", cli_trained.runs_dir))
    assert ROW_FIELDS <= shown.keys() and shown["id"] == cli_trained.run_id
    assert [e["step"] for e in shown["evaluations"]] == [400, 800]
    for e in shown["evaluations"]:
        assert set(e) == {"step", "mean", "stderr"} and isinstance(e["mean"], float)
    assert shown["best_mean"] == max(e["mean"] for e in shown["evaluations"]) == row["best_mean"]
    text = run_cli("runs", "show", cli_trained.run_id, "--runs-dir", cli_trained.runs_dir)
    assert text.exit_code == 0 and "step        400" in text.output


def test_eval_of_a_run_a_step_and_a_file(cli_trained: Trained, monkeypatch: pytest.MonkeyPatch) -> None:
    runs = ("--runs-dir", cli_trained.runs_dir, "--steps", "200")
    latest = run_cli("eval", "--checkpoint", cli_trained.run_id, *runs)
    assert latest.exit_code == 0, latest.output
    assert f"{cli_trained.run_id} step 800" in latest.output and "mean total reward" in latest.output

    at_step = json_out(run_cli("eval", "--checkpoint", f"{cli_trained.run_id}:400", "--json", *runs))
    assert {"mean", "stderr", "episodes", "agent_means"} <= at_step.keys()
    assert at_step["episodes"] == 1 and len(at_step["agent_means"]) == 2 and at_step["stderr"] == 0.0
    assert at_step["label"] == f"{cli_trained.run_id} step 400"

    file = cli_trained.run_dir / "checkpoints" / "step-000000800.pt"
    by_file = json_out(run_cli("eval", "--checkpoint", file, "--json", *runs))
    by_run = json_out(run_cli("eval", "--checkpoint", cli_trained.run_id, "--json", *runs))
    assert by_file["label"] == "step-000000800.pt step 800"
    assert by_file["mean"] == by_run["mean"] and by_file["episode_rewards"] == by_run["episode_rewards"]

    asked = []

    def watched(model, device, greedy, seed):
        asked.append(greedy)
        return model_policy(model, device, greedy, seed)

    monkeypatch.setattr(evaluate_command, "model_policy", watched)
    greedy_other_er = json_out(
        run_cli("eval", "--checkpoint", cli_trained.run_id, "--greedy", "--error-rate", "0.2", "--json", *runs)
    )
    assert greedy_other_er["error_rate"] == 0.2 and asked == [True]  # the argmax asked of the policy


def test_eval_of_the_reference_policies(tmp_path: Path) -> None:
    scripted = json_out(run_cli("eval", "--policy", "scripted", "--steps", "400", "--json", "--runs-dir", tmp_path))
    assert scripted["policy"] == "scripted" and scripted["episodes"] == 2 and len(scripted["agent_means"]) == 2
    best = optimum(make_config("two-agent", error_rate=0.0), "removed")  # the ER 0.01 default adds repairs: +10 each
    assert best.low - 10 <= min(scripted["episode_rewards"]) and scripted["mean"] <= best.high + 50
    three = json_out(run_cli("eval", "--policy", "scripted", "--preset", "three-agent", "--steps", "200", "--json"))
    assert len(three["agent_means"]) == 3
    random = run_cli("eval", "--policy", "random", "--steps", "200", "--runs-dir", tmp_path)
    assert random.exit_code == 0, random.output
    assert "random policy, two-agent" in random.output and "pickup_0" in random.output


def test_eval_writes_a_readable_video(cli_trained: Trained, tmp_path: Path) -> None:
    video = tmp_path / "out" / "episode.mp4"
    args = ("--steps", "200", "--runs-dir", cli_trained.runs_dir, "--video", video)
    result = run_cli("eval", "--checkpoint", cli_trained.run_id, *args)
    assert result.exit_code == 0, result.output
    assert video.is_file() and "video:" in result.output
    capture = cv2.VideoCapture(str(video))
    try:
        assert capture.isOpened()
        frames = 0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            assert frame.ndim == 3 and frame.shape[2] == 3 and frame.any()
            frames += 1
    finally:
        capture.release()
    assert frames == 201  # the first episode: the reset frame and one per step


def test_sweep_then_plot_the_sweep_and_a_run(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    args = ("--er", "0.01,0.02", "--algo", "vma3c", "--steps", "320", "--checkpoints", "2", "--eval-steps", "200")
    result = run_cli("sweep", *args, "--workers", "2", "--runs-dir", runs_dir, "--json")
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output and "sweep sweep-" in result.output
    json_start = result.stdout.index("\n[\n") + 1 if not result.stdout.startswith("[") else 0
    rows = json.loads(result.stdout[json_start:])
    sweep_ids = {r["sweep"] for r in rows}
    assert len(rows) == 2 and len(sweep_ids) == 1 and None not in sweep_ids
    (sweep_id,) = sweep_ids
    assert sorted(r["error_rate"] for r in rows) == [0.01, 0.02]
    assert {(r["algo"], r["status"], r["steps"]) for r in rows} == {("vma3c", "finished", 320)}
    assert (runs_dir / "sweeps" / f"{sweep_id}.json").is_file()

    listed = json_out(run_cli("runs", "list", "--sweep", sweep_id, "--json", "--runs-dir", runs_dir))
    assert sorted(r["id"] for r in listed) == sorted(r["id"] for r in rows)
    assert json_out(run_cli("runs", "list", "--sweep", "sweep-nope", "--json", "--runs-dir", runs_dir)) == []
    one_er = json_out(run_cli("runs", "list", "--er", "0.02", "--json", "--runs-dir", runs_dir))
    assert [r["error_rate"] for r in one_er] == [0.02]

    out = tmp_path / "figures"
    plotted = run_cli("plot", sweep_id, "--out", out, "--runs-dir", runs_dir)
    assert plotted.exit_code == 0, plotted.output
    names = {Path(line).name for line in plotted.stdout.split()}
    expected = {f"{stem}.{ext}" for stem in ("mean", "sweep-two-agent") for ext in ("png", "svg")}
    expected |= {f"distribution-{r['id']}.{ext}" for r in rows for ext in ("png", "svg")}
    assert names == expected and {p.name for p in out.iterdir()} == expected
    assert_images(sorted(out.iterdir()))

    run_out = tmp_path / "one-run"
    plotted = run_cli("plot", rows[0]["id"], "--out", run_out, "--runs-dir", runs_dir)
    assert plotted.exit_code == 0, plotted.output
    expected = {f"{stem}.{ext}" for stem in ("mean", f"distribution-{rows[0]['id']}") for ext in ("png", "svg")}
    assert {p.name for p in run_out.iterdir()} == expected
    assert_images(sorted(run_out.iterdir()))

    # Last, so that all of the above is checked first: `--json` output must be JSON alone (a pipe to jq).
    assert json_start == 0, f"`vmap sweep --json` prints progress lines before its JSON: {result.stdout[:120]!r}"


def test_runs_rm(cli_trained_copy: Trained) -> None:
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    result = run_cli("runs", "rm", cli_trained_copy.run_id, "--yes", *runs)
    assert result.exit_code == 0 and f"removed {cli_trained_copy.run_id}" in result.output
    assert not cli_trained_copy.run_dir.exists() and run_dirs(cli_trained_copy.runs_dir) == []
    assert json_out(run_cli("runs", "list", "--json", *runs)) == []
    again = run_cli("runs", "rm", cli_trained_copy.run_id, "--yes", *runs)
    assert again.exit_code == 2 and "unknown run" in again.stderr


def test_runs_rm_asks_first(cli_trained_copy: Trained) -> None:
    args = ["runs", "rm", cli_trained_copy.run_id, "--runs-dir", str(cli_trained_copy.runs_dir)]
    result = CliRunner().invoke(cli, args, input="n\n")
    assert result.exit_code == 1 and "remove 1 run(s)" in result.output and cli_trained_copy.run_dir.is_dir()


COMMANDS = [(), ("train",), ("eval",), ("sweep",), ("plot",), ("runs",), ("runs", "list"), ("runs", "show")]
COMMANDS += [("runs", "rm")]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "vmap")
def test_help_shows_examples(command: tuple[str, ...]) -> None:
    result = run_cli(*command, "--help")
    assert result.exit_code == 0, result.output
    assert "Usage: " in result.output
    assert "Examples:" in result.output, f"`vmap {' '.join(command)} --help` shows no examples"
    examples = result.output.split("Examples:", 1)[1]
    assert f"vmap {' '.join(command)}".strip() in examples


def test_version() -> None:
    result = run_cli("--version")
    assert result.exit_code == 0 and importlib.metadata.version("vmap") in result.output


def test_train_help_lists_the_generated_options() -> None:
    result = run_cli("train", "-h")
    assert result.exit_code == 0
    for option in ("--steps", "--error-rate", "--comm-map", "--observation", "--lr", "--seed", "--lr-anneal / --no"):
        assert option in result.output, option
    words = " ".join(result.output.split())  # click wraps the help
    doc = "Training budget in environment steps (summed over games)."  # LearnerConfig.total_steps's docstring
    assert f"{doc} [default: {LearnerConfig().total_steps}]" in words


def test_train_help_shows_the_default_a_run_gets_from_its_preset_and_algo() -> None:
    words = " ".join(run_cli("train", "-h").output.split())
    lr, ppo_lr, t_max = LearnerConfig().lr, PPO_DEFAULTS["lr"], PPO_DEFAULTS["t_max"]
    assert f"[default: {lr}; ppo/vmappo: {ppo_lr}]" in words
    assert f"[default: {LearnerConfig().t_max}; ppo/vmappo: {t_max}]" in words
    assert "[default: the --preset's; two-agent: 1]" in words.split("--n-pickup", 1)[1]
    assert "[default: none for a3c/ppo; holder for vma3c/vmappo]" in words
    assert "[default: 0.01; ppo" not in words  # entropy_beta: PPO's value is A3C's, so one default


def test_real_process_train_then_eval_json(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    train = vmap_process("train", *TINY[:6], "--observation", "grid", "--seed", "2", "--quiet", "--runs-dir", runs_dir)
    assert train.returncode == 0, train.stderr
    assert "Traceback" not in train.stderr
    (run_dir,) = run_dirs(runs_dir)
    assert read_record(run_dir)["status"] == "finished"
    evaluation = vmap_process("eval", "--checkpoint", run_dir.name, "--steps", "200", "--json", "--runs-dir", runs_dir)
    assert evaluation.returncode == 0, evaluation.stderr
    summary = json.loads(evaluation.stdout)
    assert summary["episodes"] == 1 and summary["label"] == f"{run_dir.name} step 800"
    assert isinstance(summary["mean"], float) and len(summary["agent_means"]) == 2
