"""What a hostile test of v0.1 broke, each case as its own regression test (the issue's numbering)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import (
    VMAP_BIN,
    Trained,
    assert_machine_error,
    assert_nothing_registered,
    assert_user_error,
    read_record,
    run_cli,
    run_dirs,
    subprocess_env,
)
from mcap.reader import make_reader

pytestmark = pytest.mark.slow  # trains, or starts processes

ROOT = Path(__file__).resolve().parents[2]
GRID_BUDGET = ("--observation", "grid", "--num-envs", "4", "--steps", "800", "--checkpoints", "2")
GRID_BUDGET += ("--eval-steps", "200", "--quiet")

KILL_AT_CREATION = textwrap.dedent(
    """
    import os, signal, sys
    from vmap_cli.store import registry
    from vmap_cli.cli.main import cli

    real_rename = os.rename
    where = sys.argv[1]

    def rename_then_die(src, dst):
        if where == "after-rename":
            real_rename(src, dst)  # the folder is in place; the index transaction is not committed
        os.kill(os.getpid(), signal.SIGKILL)

    registry.os.rename = rename_then_die
    cli.main(sys.argv[2:], prog_name="vmap")
    """
)


def killed_during_creation(tmp_path: Path, where: str) -> Path:
    """A ``vmap train`` SIGKILLed at an exact point of creating its run (a hook, not a timing race)."""
    script = tmp_path / "kill.py"
    script.write_text(KILL_AT_CREATION)
    runs_dir = tmp_path / "runs"
    args = [sys.executable, str(script), where, "train", *GRID_BUDGET, "--runs-dir", str(runs_dir)]
    proc = subprocess.run(args, cwd=ROOT, env=subprocess_env(), capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    return runs_dir


# 1 ---------------------------------------------------------------------------------------------
def test_1_a_run_killed_between_its_rename_and_the_index_commit_is_listed_failed_and_resumes(tmp_path):
    runs_dir = killed_during_creation(tmp_path, "after-rename")
    (run_dir,) = run_dirs(runs_dir)
    assert read_record(run_dir)["status"] == "running"  # what the kill left
    listed = run_cli("runs", "list", "--json", "--runs-dir", runs_dir)
    assert [(r["id"], r["status"]) for r in json.loads(listed.stdout)] == [(run_dir.name, "failed")]
    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output
    assert read_record(run_dir)["status"] == "finished"
    assert run_cli("runs", "rm", run_dir.name, "--yes", "--runs-dir", runs_dir).exit_code == 0


def test_1_a_run_killed_before_its_rename_leaves_no_temporary_folder_after_the_next_command(tmp_path):
    runs_dir = killed_during_creation(tmp_path, "before-rename")
    assert [p.name for p in runs_dir.iterdir() if p.name.startswith(".new-")]  # what the kill left
    listed = run_cli("runs", "list", "--json", "--runs-dir", runs_dir)
    assert listed.exit_code == 0 and json.loads(listed.stdout) == []
    assert not [p.name for p in runs_dir.iterdir() if p.name.startswith(".new-")]


# 2 ---------------------------------------------------------------------------------------------
def test_2_runs_rm_refuses_a_run_that_started_training_while_it_asked(cli_trained_copy: Trained, monkeypatch):
    from vmap_cli.store.registry import Registry

    record = json.loads((cli_trained_copy.run_dir / "run.json").read_text())
    record["status"] = "interrupted"
    (cli_trained_copy.run_dir / "run.json").write_text(json.dumps(record))

    def resume_meanwhile(*args, **kwargs) -> bool:  # `vmap train --resume` starts while rm waits at [y/N]
        Registry(cli_trained_copy.runs_dir).reopen(cli_trained_copy.run_id)
        return True

    monkeypatch.setattr("click.confirm", resume_meanwhile)
    result = run_cli("runs", "rm", cli_trained_copy.run_id, "--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(result, "is running")
    assert cli_trained_copy.run_dir.is_dir()


# 3 ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("flip", ["16 bytes", "one bit"])
def test_3_a_damaged_checkpoint_is_refused_through_a_file_path(cli_trained_copy: Trained, tmp_path, flip):
    original = cli_trained_copy.run_dir / "checkpoints" / "step-000000800.pt"
    data = bytearray(original.read_bytes())
    middle = len(data) // 2
    for i in range(16 if flip == "16 bytes" else 1):
        data[middle + i] ^= 0xFF if flip == "16 bytes" else 0x01
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(bytes(data))
    assert_user_error(run_cli("eval", "--checkpoint", damaged, "--steps", "200", "--json"), "corrupt checkpoint")


# 4 ---------------------------------------------------------------------------------------------
def flip_bit(path: Path, at: float) -> None:
    data = bytearray(path.read_bytes())
    data[int(len(data) * at)] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["a flipped bit at 30 %", "cut to 90 %", "deleted"])
def test_4_a_damaged_log_loses_no_evaluation_and_says_so(cli_trained_copy: Trained, tmp_path, damage):
    log = cli_trained_copy.run_dir / "log.mcap"
    if damage == "deleted":
        log.unlink()
    elif damage == "cut to 90 %":
        log.write_bytes(log.read_bytes()[: int(log.stat().st_size * 0.9)])
    else:
        flip_bit(log, 0.3)
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    shown = run_cli("runs", "show", cli_trained_copy.run_id, "--json", *runs)
    assert shown.exit_code == 0 and "Warning:" in shown.stderr, shown.output
    assert [e["step"] for e in json.loads(shown.stdout)["evaluations"]] == [400, 800]
    plotted = run_cli("plot", cli_trained_copy.run_id, "--out", tmp_path / "f", *runs)
    assert plotted.exit_code == 0 and "Warning:" in plotted.stderr


def test_4_a_resume_after_the_log_was_deleted_keeps_every_evaluation(tmp_path, monkeypatch):
    from conftest import after_every_update

    def stop_after_the_first_checkpoint(step: int) -> None:
        if step == 420:
            os.kill(os.getpid(), signal.SIGINT)

    after_every_update(monkeypatch, stop_after_the_first_checkpoint)
    runs_dir = tmp_path / "runs"
    assert run_cli("train", *GRID_BUDGET, "--runs-dir", runs_dir).exit_code == 130
    (run_dir,) = run_dirs(runs_dir)
    (run_dir / "log.mcap").unlink()
    monkeypatch.undo()
    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir)
    assert resumed.exit_code == 0, resumed.output
    assert [e["step"] for e in read_record(run_dir)["evaluations"]] == [400, 800]
    from vmap_cli.store.logread import read_log

    metrics = read_log(run_dir).metrics  # the new segment holds the lost evaluation and ceiling again
    assert sorted(m["step"] for m in metrics["/eval"]) == [400, 800] and len(metrics["/ceiling"]) == 1


# 6 ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("toml", "named"),
    [
        ('[game]\nmap_all = "false"', "map_all='false'"),
        ('[learner]\nstagger = "no"', "stagger='no'"),
        ("[game]\nstatus_on_robots = 0", "status_on_robots=0"),
        ("[learner]\nlr_anneal = 1", "lr_anneal=1"),
        ("[game]\nboxes = [[4.7, 2.2]]", "boxes"),
        ("[learner]\nseed = true", "seed=True"),
        ('[learner]\nreward_clip = "big"', "reward_clip='big'"),
    ],
)
def test_6_toml_values_of_the_wrong_type_are_refused(tmp_path, toml, named):
    config = tmp_path / "bad.toml"
    config.write_text(toml + "\n")
    runs_dir = tmp_path / "runs"
    assert_user_error(run_cli("train", "--config", config, "--runs-dir", runs_dir), named)
    assert not runs_dir.exists()


# 7 and 8 ---------------------------------------------------------------------------------------
REFUSED = [
    (("train", "--eval-steps", "1000000000000"), "--eval-steps"),
    (("train", "--t-max", "1000000000"), "t_max x num_envs"),
    (("train", "--t-max", "1000000", "--steps", "1000000000000", "--checkpoints", "1"), "--t-max"),
    (("train", "--num-envs", "100000000"), "num_envs"),
    (("train", "--num-envs", "100000000", "--steps", "100000000000000", "--checkpoints", "1"), "--num-envs"),
    (("train", "--frame-size", "100000"), "--frame-size"),
    (("train", "--frame-stack", "1000000"), "--frame-stack"),
    (("eval", "--policy", "scripted", "--steps", "1000000000000"), "--steps"),
    (("sweep", "--er", "0..1", "--step", "1e-9"), "at most 1,000"),
    (("sweep", "--er", "0.01", "--seeds", "10000000"), "--seeds"),
    (("sweep", "--er", "0..1", "--step", "1e-5"), "at most 1,000"),
    (("train", "--lr", "1e308"), "lr="),
    (("train", "--rms-decay", "2"), "rms_decay="),
    (("train", "--seed", "-1"), "seed=-1"),
    (("train", "--seed", str(2**63)), "seed="),
    (("eval", "--policy", "scripted", "--seed", "-1"), "--seed -1"),
    (("train", "--steps", "2000", "--checkpoints", "5000"), "checkpoints=5000"),
    (("runs", "list", "--er", "nan"), "--er nan"),
]


@pytest.mark.parametrize(("args", "needle"), REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_7_8_out_of_bounds_values_are_one_line_and_create_nothing(tmp_path, args, needle):
    runs_dir = tmp_path / "runs"
    assert_user_error(run_cli(*args, "--runs-dir", runs_dir), needle)
    assert not runs_dir.exists()


COMMANDS_ON_A_REGISTRY = [
    ("train", *GRID_BUDGET),
    ("sweep", "--er", "0.01", "--steps", "80", "--checkpoints", "1"),
    ("runs", "list"),
    ("runs", "show", "x"),
    ("runs", "rm", "x", "--yes"),
    ("plot", "x"),
    ("eval", "--checkpoint", "x"),
]


@pytest.mark.parametrize("args", COMMANDS_ON_A_REGISTRY, ids=[" ".join(a[:2]) for a in COMMANDS_ON_A_REGISTRY])
def test_7_a_runs_dir_that_is_a_file_is_one_line(tmp_path, args):
    file = tmp_path / "not-a-folder"
    file.write_text("x")
    assert_user_error(run_cli(*args, "--runs-dir", file), "not-a-folder")
    assert file.read_text() == "x"


def test_8_an_empty_runs_dir_and_a_preset_beside_a_checkpoint_are_refused(cli_trained_copy: Trained, tmp_path):
    assert_user_error(run_cli("train", *GRID_BUDGET, "--runs-dir", ""), "--runs-dir ''")
    runs = ("--runs-dir", cli_trained_copy.runs_dir, "--steps", "200")
    result = run_cli("eval", "--checkpoint", cli_trained_copy.run_id, "--preset", "three-agent", *runs)
    assert_user_error(result, "--preset 'three-agent'", "layout it was trained on")


def test_7_plot_out_that_is_a_file_and_a_video_under_a_file_are_one_line(
    cli_trained_copy: Trained, tmp_path, monkeypatch
):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(run_cli("plot", cli_trained_copy.run_id, "--out", blocker, *runs), "file")

    def evaluated(*args, **kwargs):
        raise AssertionError("the evaluation ran before --video was refused")

    monkeypatch.setattr("vmap_cli.cli.commands.evaluate.evaluate", evaluated)
    video = blocker / "episode.mp4"
    result = run_cli("eval", "--policy", "scripted", "--steps", "10000", "--video", video)
    assert_user_error(result, "--video", "is a file, not a folder")  # refused before the evaluation


def test_7_read_only_places_are_one_line(tmp_path, monkeypatch):
    """A folder the user may not create in (root may write anywhere, so the refusal is the file system's, faked)."""

    def refused(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refused)
    result = run_cli("train", *GRID_BUDGET, "--runs-dir", tmp_path / "ro" / "runs")
    assert_machine_error(result, "cannot create --runs-dir: Permission denied")  # the machine's refusal: exit 1


def wait_until_loaded(pid: int, library: str, timeout: float = 30.0) -> None:
    """Until process ``pid`` has mapped ``library``: a fixed sleep lands in Python's own start on a loaded machine,
    where a SIGINT is Python's fatal error, not vmap's to handle."""
    maps = Path(f"/proc/{pid}/maps")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if library in maps.read_text():  # not Linux, or the process gone: FileNotFoundError fails the test
            return
        time.sleep(0.01)
    pytest.fail(f"process {pid} did not load {library} in {timeout:.0f} s")


def test_7_ctrl_c_during_start_up_is_a_clean_exit(tmp_path):
    proc = subprocess.Popen(
        [str(VMAP_BIN), "train", *GRID_BUDGET, "--runs-dir", str(tmp_path / "runs")],
        env=subprocess_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal: a suite started in the background (nohup ... &) passes SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    wait_until_loaded(proc.pid, "libtorch")  # inside torch's imports (about a second), past Python's own start
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().endswith("Aborted.") and not (tmp_path / "runs").exists(), err  # start-up's own handler


def test_7_a_diverging_run_is_one_line(tmp_path):
    runs_dir = tmp_path / "runs"
    blow_up = ("--lr", "1", "--max-grad-norm", "1e30", "--rms-eps", "1e-30", "--reward-clip", "none")
    result = run_cli("train", *GRID_BUDGET, *blow_up, "--runs-dir", runs_dir)
    if result.exit_code == 0:
        pytest.fail("lr 1 with no clipping and eps 1e-30 did not diverge: pick settings that do")
    assert_user_error(result, "training diverged")
    (run_dir,) = run_dirs(runs_dir)
    assert read_record(run_dir)["status"] == "failed"


# 9 ---------------------------------------------------------------------------------------------
def test_9_a_refused_resume_leaves_the_record_as_it_was(cli_trained_copy: Trained):
    path = cli_trained_copy.run_dir / "run.json"
    record = json.loads(path.read_text())
    record["status"] = "interrupted"
    path.write_text(json.dumps(record))
    flip_bit(cli_trained_copy.run_dir / "checkpoints" / "step-000000800.pt", 0.5)
    result = run_cli("train", "--resume", cli_trained_copy.run_id, "--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(result, "corrupt checkpoint")
    after = json.loads(path.read_text())
    assert (after["status"], after["steps"]) == ("interrupted", 800)


# 10 --------------------------------------------------------------------------------------------
def test_10_a_killed_runs_logs_open_with_the_standard_reader_after_the_next_command(tmp_path):
    runs_dir = tmp_path / "runs"
    budget = ("--observation", "grid", "--steps", "3200", "--checkpoints", "4", "--eval-steps", "200", "--quiet")
    proc = subprocess.Popen([str(VMAP_BIN), "train", *budget, "--runs-dir", str(runs_dir)], env=subprocess_env())
    deadline = time.monotonic() + 120
    while not any(len(read_record(d).get("evaluations", [])) for d in run_dirs(runs_dir) if (d / "run.json").exists()):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    (run_dir,) = run_dirs(runs_dir)
    (run_dir / "checkpoints" / ".step-000001600.pt.abc.tmp").write_bytes(b"")  # as a kill mid-write leaves it
    assert run_cli("runs", "list", "--runs-dir", runs_dir).exit_code == 0  # the next command touches it
    assert read_record(run_dir)["status"] == "failed"
    for segment in run_dir.glob("log*.mcap"):
        with open(segment, "rb") as stream:
            topics = {channel.topic for _, channel, _ in make_reader(stream).iter_messages()}
        assert "/eval" in topics and "/ceiling" in topics
    assert not list(run_dir.glob("checkpoints/.*.tmp"))


# 11 --------------------------------------------------------------------------------------------
def test_11_runs_rm_of_a_symlinked_run_folder_leaves_no_link_and_keeps_the_target(cli_trained: Trained, tmp_path):
    runs_dir = tmp_path / "runs"
    runs_dir.mkdir()
    target = tmp_path / "elsewhere"
    shutil.copytree(cli_trained.run_dir, target)
    (runs_dir / cli_trained.run_id).symlink_to(target)
    assert run_cli("runs", "rm", cli_trained.run_id, "--yes", "--runs-dir", runs_dir).exit_code == 0
    assert [p.name for p in runs_dir.iterdir() if not p.name.startswith("index.sqlite")] == []
    assert (target / "run.json").is_file()


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"checkpoints": "x"}, "checkpoints"),
        ({"checkpoints": [{"path": "checkpoints/a.pt", "step": 1, "size": 1}]}, "checkpoints"),
        ({"steps": -5}, "steps"),
        ({"evaluations": [{"mean": 1.0}]}, "evaluations"),
        ({"status": "done"}, "status"),
    ],
)
def test_11_a_hand_edited_run_json_is_reported_and_can_be_removed(cli_trained_copy: Trained, change, named):
    path = cli_trained_copy.run_dir / "run.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **change}))
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(run_cli("runs", "show", cli_trained_copy.run_id, *runs), "corrupt run record", named)
    assert_user_error(run_cli("train", "--resume", cli_trained_copy.run_id, *runs), "corrupt run record")
    assert run_cli("runs", "rm", cli_trained_copy.run_id, "--yes", *runs).exit_code == 0
    assert_nothing_registered(cli_trained_copy.runs_dir)
