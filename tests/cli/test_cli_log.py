"""What ``vmap train`` logs, read back with mcap's own reader, and figures drawn from the logs alone."""

from __future__ import annotations

import base64
import json
import shutil
from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import Trained, read_record, run_cli
from mcap.reader import make_reader

from agents.evaluate import evaluate, scripted_policy
from envs.config import GameConfig
from envs.engine import N_ACTIONS
from envs.observation_view import GAP
from vmap_cli.experiment.recorder import TRAIN_LOG_EVERY
from vmap_cli.store.logread import read_log

pytestmark = pytest.mark.slow  # trains, or starts processes

ACTIONS = range(N_ACTIONS)


def mcap_messages(path: Path):
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        messages = [(c.topic, s.name, json.loads(m.data)) for s, c, m in reader.iter_messages(log_time_order=True)]
    return summary, messages


def test_the_training_log_reads_with_mcap(cli_trained: Trained) -> None:
    summary, messages = mcap_messages(cli_trained.run_dir / "log.mcap")
    assert summary is not None and summary.statistics is not None  # a finished run's log has its summary

    schema_of = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert schema_of == {
        "/ceiling": "vmap.Metrics",
        "/train": "vmap.Metrics",
        "/timing": "vmap.Metrics",
        "/eval": "vmap.Evaluation",
        "/episode": "vmap.EpisodeStep",
        "/eval/frame": "foxglove.CompressedImage",
        "/eval/observation": "foxglove.CompressedImage",
    }
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    image_schema = json.loads(next(s for s in summary.schemas.values() if s.name == "foxglove.CompressedImage").data)
    assert image_schema["properties"]["data"]["contentEncoding"] == "base64"
    for s in summary.schemas.values():
        assert json.loads(s.data)["title"] == s.name

    counts = Counter(topic for topic, _, _ in messages)
    by_id = {c.id: c.topic for c in summary.channels.values()}
    assert {by_id[k]: v for k, v in summary.statistics.channel_message_counts.items()} == dict(counts)
    assert counts["/eval"] == 2  # one per checkpoint
    assert counts["/ceiling"] == 1 and counts["/train"] == 40 // TRAIN_LOG_EVERY  # 40 updates, averaged per 20
    assert counts["/timing"] == 1  # the process's seconds per part, at its end
    # Frames at the first checkpoint and the last (frames_every 5): 200 steps and 201 pictures each.
    assert counts["/episode"] == 2 * 200
    assert counts["/eval/frame"] == counts["/eval/observation"] == 2 * 201

    topics = [topic for topic, _, _ in messages]
    assert topics[0] == "/ceiling"
    evals = [payload for topic, _, payload in messages if topic == "/eval"]
    assert [e["step"] for e in evals] == [400, 800]
    for e in evals:
        assert len(e["episode_rewards"]) == 1 and e["mean"] == e["episode_rewards"][0]
        assert len(e["agent_means"]) == 2 and e["stderr"] == 0.0
    for index in (i for i, t in enumerate(topics) if t == "/eval"):  # an evaluation's frames come before it
        assert topics[index - 1] in ("/eval/frame", "/eval/observation", "/episode")
    timing = next(p for t, _, p in messages if t == "/timing")
    assert timing["step"] == 800 and {"training", "evaluations", "checkpoints"} <= set(timing["seconds"])
    ceiling = next(p for t, _, p in messages if t == "/ceiling")
    assert ceiling["policy"] == "scripted" and ceiling["step"] == 0
    game = GameConfig.from_dict(read_record(cli_trained.run_dir)["config"]["game"])
    assert ceiling["mean"] == evaluate(game, scripted_policy, steps=200, seed=0).mean  # the run's own game
    train = [p for t, _, p in messages if t == "/train"]
    assert all("loss" in p and "policy" in p["loss"] and "train" in p for p in train)

    frames = [p for t, _, p in messages if t == "/eval/frame"]
    assert {(p["format"], p["frame_id"]) for p in frames} == {("png", "colour")}
    assert sorted({p["step"] for p in frames}) == [400, 800]
    for p in frames[:3] + frames[-2:]:
        image = cv2.imdecode(np.frombuffer(base64.b64decode(p["data"]), np.uint8), cv2.IMREAD_UNCHANGED)
        assert image is not None and image.ndim == 3 and image.shape[2] == 3 and image.shape[0] > 20
        assert set(p["timestamp"]) == {"sec", "nsec"}
    observation = next(p for t, _, p in messages if t == "/eval/observation")
    grey = cv2.imdecode(np.frombuffer(base64.b64decode(observation["data"]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert grey is not None and grey.shape == (84, 4 * 84 + 3 * GAP)  # the stack's four frames side by side

    episodes: dict[int, list[dict]] = defaultdict(list)
    for t, _, p in messages:
        if t == "/episode":
            episodes[p["step"]].append(p)
    assert sorted(episodes) == [400, 800]
    for steps in episodes.values():
        assert [p["t"] for p in steps] == list(range(200)) and {p["episode"] for p in steps} == {0}
        for p in steps:
            assert len(p["actions"]) == 2 and set(p["actions"]) <= set(ACTIONS)
            assert len(p["statuses"]) == 2 and all(isinstance(s, str) and s for s in p["statuses"])


def test_read_log_agrees_with_runs_show(cli_trained: Trained) -> None:
    data = read_log(cli_trained.run_dir, images=True)
    assert data.incomplete == {} and [p.name for p in data.segments] == ["log.mcap"]
    shown = json.loads(run_cli("runs", "show", cli_trained.run_id, "--json", "--runs-dir", cli_trained.runs_dir).stdout)
    assert shown["evaluations"] == [
        {"step": m["step"], "mean": m["mean"], "stderr": m["stderr"]} for m in data.metrics["/eval"]
    ]
    assert shown["ceiling"] == data.metrics["/ceiling"][0]["mean"]
    assert len([i for i in data.images if i.topic == "/eval/frame"]) == 402
    assert data.images[0].decode().ndim == 3


def test_plots_need_only_the_logs_and_the_registry(cli_trained_copy: Trained, tmp_path: Path) -> None:
    run_dir = cli_trained_copy.run_dir
    shutil.rmtree(run_dir / "checkpoints")
    assert [c["step"] for c in read_record(run_dir)["checkpoints"]] == [400, 800]  # the entries stay
    out = tmp_path / "figures"
    result = run_cli("plot", cli_trained_copy.run_id, "--out", out, "--runs-dir", cli_trained_copy.runs_dir)
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        f"{s}.{e}" for s in ("mean", f"distribution-{cli_trained_copy.run_id}") for e in ("png", "svg")
    )
    assert sorted(Path(line).name for line in result.stdout.split()) == names
    for png in out.glob("*.png"):
        assert cv2.imread(str(png)) is not None
    shown = run_cli("runs", "show", cli_trained_copy.run_id, "--json", "--runs-dir", cli_trained_copy.runs_dir)
    assert shown.exit_code == 0 and len(json.loads(shown.stdout)["evaluations"]) == 2
    again = run_cli("eval", "--checkpoint", cli_trained_copy.run_id, "--runs-dir", cli_trained_copy.runs_dir)
    assert again.exit_code == 2 and "missing checkpoint" in again.stderr


def test_frames_are_recorded_every_nth_checkpoint_and_at_the_last(tmp_path: Path) -> None:
    """--frames-every 3 over 5 checkpoints: the episodes of checkpoints 1, 4 and 5 (the last) are in the log."""
    budget = ("--steps", "800", "--checkpoints", "5", "--eval-steps", "200", "--num-envs", "4", "--quiet")
    result = run_cli("train", *budget, "--observation", "grid", "--frames-every", "3", "--runs-dir", tmp_path)
    assert result.exit_code == 0, result.output
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir() and (p / "run.json").exists()]
    steps = [e["step"] for e in read_record(run_dir)["evaluations"]]
    with open(run_dir / "log.mcap", "rb") as stream:
        messages = make_reader(stream).iter_messages(topics=["/episode"])
        framed = {json.loads(m.data)["step"] for _, _, m in messages}
    assert len(steps) == 5 and framed == {steps[0], steps[3], steps[4]}
