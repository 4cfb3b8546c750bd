"""The MCAP run log: what it writes (read back with mcap's own reader), truncation, resumption."""

from __future__ import annotations

import base64
import json
import math
import shutil
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from vmap_cli.store.log import RunLog
from vmap_cli.store.logformat import LogError
from vmap_cli.store.logread import read_log


def frame(seed: int, shape: tuple[int, ...] = (84, 84, 3)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def write_run(folder: Path, evaluations: int = 4, train_per_eval: int = 30, close: bool = True) -> RunLog:
    """A run's log as the runner writes it: training metrics, then frames and a summary per evaluation."""
    log = RunLog.open(folder)
    step = 0
    for e in range(evaluations):
        for _ in range(train_per_eval):
            step += 100
            log.metrics("/train", step, {"loss/policy": 0.5, "loss/value": 1.5, "train/sps": 900, "train/lr": 1e-4})
        for t in range(3):
            log.episode_step(step, 0, t, [t % 5, 4], ["idle", "busy"], reward=10.0)
            log.image("/eval/frame", step, frame(e * 10 + t), frame_id="colour")
        log.evaluation(step, mean=100.0 + e, stderr=2.0, episode_rewards=[99.0, 101.0 + e], agent_means=[50.0, 50.0])
    if close:
        log.close()
    return log


def messages_by_mcap(path: Path) -> list[tuple[str, str, dict]]:
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [(c.topic, s.name, json.loads(m.data)) for s, c, m in reader.iter_messages(log_time_order=False)]


def test_written_log_reads_with_mcap(tmp_path: Path) -> None:
    write_run(tmp_path, evaluations=2, train_per_eval=5)
    path = tmp_path / "log.mcap"
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"vmap.Metrics", "vmap.Evaluation", "vmap.EpisodeStep", "foxglove.CompressedImage"}
    assert {s.encoding for s in schemas.values()} == {"jsonschema"}
    image_schema = json.loads(schemas["foxglove.CompressedImage"].data)
    assert image_schema["properties"]["data"] == {
        "type": "string",
        "contentEncoding": "base64",
        "description": "Compressed image data",
    }
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}

    messages = messages_by_mcap(path)
    counts = Counter(topic for topic, _, _ in messages)
    assert counts == {"/train": 10, "/eval": 2, "/episode": 6, "/eval/frame": 6}
    times = [m.log_time for _, _, m in make_reader(open(path, "rb")).iter_messages(log_time_order=False)]
    assert times == sorted(times) and len(set(times)) == len(times)

    train = next(p for topic, _, p in messages if topic == "/train")
    assert train["step"] == 100 and train["loss"] == {"policy": 0.5, "value": 1.5}  # nested for Foxglove paths

    images = [p for topic, _, p in messages if topic == "/eval/frame"]
    first = images[0]
    assert first["format"] == "png" and first["frame_id"] == "colour" and first["step"] == 500
    assert set(first["timestamp"]) == {"sec", "nsec"}
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(first["data"]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded is not None
    np.testing.assert_array_equal(cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB), frame(0))


def test_read_log_round_trip(tmp_path: Path) -> None:
    write_run(tmp_path, evaluations=2, train_per_eval=5)
    assert read_log(tmp_path).images == []  # frames only when asked for
    data = read_log(tmp_path, images=True)
    assert data.segments == [tmp_path / "log.mcap"] and data.incomplete == {}
    train = data.metrics["/train"]
    assert [r["step"] for r in train] == [100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]
    assert train[0]["loss/policy"] == 0.5 and train[0]["train/lr"] == 1e-4
    evals = data.metrics["/eval"]
    assert [(r["step"], r["mean"], r["episode_rewards"]) for r in evals] == [
        (500, 100.0, [99.0, 101.0]),
        (1000, 101.0, [99.0, 102.0]),
    ]
    assert ([r["step"] for r in evals], [r["mean"] for r in evals]) == ([500, 1000], [100.0, 101.0])
    episode = data.metrics["/episode"][1]
    assert (episode["t"], episode["actions"], episode["statuses"]) == (1, [1, 4], ["idle", "busy"])
    assert len(data.images) == 6
    np.testing.assert_array_equal(data.images[0].decode(), frame(0))
    assert data.images[0].step == 500 and data.images[0].topic == "/eval/frame"


def test_values_and_images_are_normalised(tmp_path: Path) -> None:
    grey = frame(1, (84, 84))
    with RunLog.open(tmp_path / "log.mcap") as log:
        log.metrics("/train", np.int64(7), {"loss/policy": np.float32(0.25), "bad": math.nan, "v": np.arange(3)})
        log.image("/frame", 7, cv2.imencode(".png", grey)[1].tobytes())
        log.image("/frame", 8, grey)
        with pytest.raises(ValueError):
            log.image("/frame", 9, b"not a png")
        with pytest.raises(ValueError):
            log.metrics("/train", 8, {"loss": 1.0, "loss/policy": 2.0})
        with pytest.raises(LogError):
            log.metrics("/frame", 9, {"x": 1})  # an image topic keeps its schema
    data = read_log(tmp_path, images=True)
    assert data.metrics["/train"][0] | {"log_time": 0} == {
        "log_time": 0,
        "step": 7,
        "loss/policy": 0.25,
        "bad": None,
        "v": [0, 1, 2],
    }
    for image in data.images:
        np.testing.assert_array_equal(image.decode(), grey)


def test_open_refuses_to_overwrite(tmp_path: Path) -> None:
    RunLog.open(tmp_path).close()
    with pytest.raises(LogError, match="append"):
        RunLog.open(tmp_path)


def test_truncated_log_yields_messages_before_the_cut(tmp_path: Path) -> None:
    write_run(tmp_path, evaluations=4, train_per_eval=30)
    full = (tmp_path / "log.mcap").read_bytes()
    expected = [(topic, p["step"]) for topic, _, p in messages_by_mcap(tmp_path / "log.mcap")]
    cut_file = tmp_path / "cut" / "log.mcap"
    cut_file.parent.mkdir()
    seen = []
    for cut in sorted({*range(0, len(full), max(1, len(full) // 40)), 1, 7, 8, 9, len(full) - 1}):
        cut_file.write_bytes(full[:cut])
        data = read_log(cut_file.parent, images=True)
        got = [(r["topic"], r["step"]) for r in _in_write_order(data)]
        assert got == expected[: len(got)], f"cut at {cut}: not a prefix"
        if cut < len(full) - 8:  # a cut in the closing magic loses nothing: the footer was read
            assert "log.mcap" in data.incomplete
        seen.append(len(got))
    assert seen == sorted(seen) and seen[0] == 0 and seen[-1] == len(expected)


def _in_write_order(data) -> list[dict]:
    rows = [{"topic": t, **r} for t, records in data.metrics.items() for r in records]
    rows += [{"topic": i.topic, "step": i.step, "log_time": i.log_time} for i in data.images]
    return sorted(rows, key=lambda r: r["log_time"])


def test_killed_writer_keeps_every_flushed_evaluation(tmp_path: Path) -> None:
    log = write_run(tmp_path, evaluations=3, train_per_eval=10, close=False)
    log.metrics("/train", 99_999, {"loss/policy": 0.1})  # in the chunk in progress: lost with the process
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(tmp_path / "log.mcap", killed / "log.mcap")  # the bytes a SIGKILL would leave
    log.close()
    data = read_log(killed, images=True)
    assert [r["step"] for r in data.metrics["/eval"]] == [1000, 2000, 3000]
    assert len(data.metrics["/train"]) == 30 and len(data.images) == 9
    assert data.incomplete["log.mcap"].startswith("truncated")


def test_garbage_and_empty_files(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(LogError, match=r"corrupt log .*garbage\.mcap"):
        read_log(garbage)
    text = tmp_path / "text.mcap"
    text.write_text("hello")
    with pytest.raises(LogError, match="corrupt log"):
        read_log(text)
    empty = tmp_path / "empty" / "log.mcap"
    empty.parent.mkdir()
    empty.write_bytes(b"")
    data = read_log(empty.parent)
    assert data.metrics == {} and "log.mcap" in data.incomplete
    with pytest.raises(LogError, match="no log"):
        read_log(tmp_path / "nowhere")


def test_resumed_segments_read_in_order(tmp_path: Path) -> None:
    log = RunLog.open(tmp_path)
    for step in range(0, 60, 10):
        log.metrics("/train", step, {"loss/policy": 1.0})
    log.evaluation(50, 1.0, 0.1, [1.0])  # flushed; then the process dies without closing
    with RunLog.append(tmp_path, resume_step=30) as resumed:  # resumed from the checkpoint of step 30
        assert resumed.path == tmp_path / "log-1.mcap"
        for step in range(40, 80, 10):
            resumed.metrics("/train", step, {"loss/policy": 2.0})
    with RunLog.append(tmp_path) as again:
        assert again.path == tmp_path / "log-2.mcap"
        again.metrics("/train", 80, {"loss/policy": 3.0})
    log.close()
    data = read_log(tmp_path)
    assert data.segments == [tmp_path / "log.mcap", tmp_path / "log-1.mcap", tmp_path / "log-2.mcap"]
    steps, values = zip(*((r["step"], r["loss/policy"]) for r in data.metrics["/train"]), strict=True)
    steps, values = list(steps), list(values)
    assert steps == [0, 10, 20, 30, 40, 50, 60, 70, 80]
    assert values == [1.0] * 4 + [2.0] * 4 + [3.0]
    assert "/eval" not in data.metrics  # its step 50 was redone by the resumed run
    assert len(read_log(tmp_path / "log-1.mcap").metrics["/train"]) == 4  # one file: that segment only
