"""``vmap eval --video``: .mp4 is H.264 a browser plays, .gif loops, .avi is MJPEG; odd sizes; bad suffixes."""

from __future__ import annotations

import errno
import os
import re
import subprocess
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np
import pytest
from conftest import assert_machine_error, run_cli
from PIL import Image, ImageSequence

from envs.validation import ConfigError
from vmap_cli.analysis import video as video_module
from vmap_cli.analysis.video import FPS, GIF_MIN_SIDE, VIDEO_SUFFIXES, gif_durations, gif_scale, write_video
from vmap_cli.store import config as cli_config

pytestmark = pytest.mark.slow  # trains, or starts processes

COLOURS = np.array([[238, 238, 232], [41, 112, 230], [240, 146, 27], [30, 30, 36], [255, 255, 255]], np.uint8)


def episode(count: int, height: int, width: int) -> list[np.ndarray]:
    """``count`` distinct frames of a few flat colours: a block that moves over a striped floor."""
    frames = []
    for i in range(count):
        frame = np.empty((height, width, 3), np.uint8)
        frame[:] = COLOURS[0]
        frame[: height // 4] = COLOURS[3]
        y, x = (3 * i) % max(1, height - 8), (5 * i) % max(1, width - 8)
        frame[y : y + 8, x : x + 8] = COLOURS[1 + i % 3]
        frame[-1, i % width] = COLOURS[4]  # every frame differs from the one before
        frames.append(frame)
    return frames


def stream_line(path: Path) -> str:
    """The ``Stream #0:0 ... Video: ...`` line that the bundled ffmpeg prints for ``path``."""
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True)
    lines = [line for line in probe.stderr.decode(errors="replace").splitlines() if "Video:" in line]
    assert len(lines) == 1, probe.stderr
    return lines[0]


def decode(path: Path) -> list[np.ndarray]:
    """Every frame of ``path`` as RGB, through OpenCV (its own decoder, not the encoder's)."""
    capture = cv2.VideoCapture(str(path))
    assert capture.isOpened(), path
    frames = []
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                return frames
            frames.append(frame[:, :, ::-1])
    finally:
        capture.release()


def top_level_boxes(path: Path) -> list[bytes]:
    """The ISO-BMFF boxes at the top of an .mp4, in file order."""
    data, boxes, at = path.read_bytes(), [], 0
    while at + 8 <= len(data):
        size, kind = int.from_bytes(data[at : at + 4], "big"), data[at + 4 : at + 8]
        size = int.from_bytes(data[at + 8 : at + 16], "big") if size == 1 else size or len(data) - at
        boxes.append(kind)
        at += size
    return boxes


def test_mp4_is_h264_yuv420p_with_faststart_and_decodes_back(tmp_path: Path) -> None:
    frames = episode(201, 396, 300)  # an evaluation episode: the reset frame and 200 steps, 396 x 300
    video = tmp_path / "deep" / "episode.mp4"
    write_video(video, frames)
    line = stream_line(video)
    assert re.search(r"Video: h264\b", line) and "avc1" in line and "yuv420p" in line, line
    assert "300x396" in line and f"{FPS:g} fps" in line, line
    data = video.read_bytes()
    assert b"avc1" in data and b"avcC" in data  # the H.264 sample entry and its decoder configuration
    boxes = top_level_boxes(video)
    assert boxes[0] == b"ftyp" and boxes.index(b"moov") < boxes.index(b"mdat"), boxes  # +faststart
    decoded = decode(video)
    assert len(decoded) == 201 and decoded[0].shape == (396, 300, 3)
    errors = [np.abs(got.astype(int) - want).mean() for got, want in zip(decoded, frames, strict=True)]
    assert max(errors) < 4, max(errors)  # lossy, but the picture is the picture


def test_odd_sized_frames_are_padded_to_even_for_h264(tmp_path: Path) -> None:
    frames = episode(12, 47, 33)
    video = tmp_path / "odd.mp4"
    write_video(video, frames)
    assert "yuv420p" in stream_line(video) and "34x48" in stream_line(video)
    decoded = decode(video)
    assert len(decoded) == 12 and decoded[0].shape == (48, 34, 3)
    # padded with a copy of the edge, not scaled: the original pixels sit where they were
    assert np.abs(decoded[5][:47, :33].astype(int) - frames[5]).mean() < 6


def test_gif_has_every_frame_loops_and_keeps_the_frame_rate(tmp_path: Path) -> None:
    frames = episode(40, 396, 300)
    video = tmp_path / "episode.gif"
    write_video(video, frames)
    with Image.open(video) as gif:
        assert gif.format == "GIF" and gif.n_frames == 40 and gif.size == (300, 396)  # not scaled: big enough
        assert gif.info["loop"] == 0  # forever
        durations = [frame.info["duration"] for frame in ImageSequence.Iterator(gif)]
        pictures = [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(gif)]
    assert sum(durations) == pytest.approx(40 * 1000 / FPS, abs=10) and set(durations) <= {120, 130}
    for got, want in zip(pictures, frames, strict=True):  # few colours: the one palette holds them exactly
        assert np.array_equal(got, want)


def test_tiny_gif_frames_are_scaled_up_nearest_neighbour(tmp_path: Path) -> None:
    frames = episode(6, 31, 25)  # odd and tiny
    scale = gif_scale(31, 25)
    assert scale == -(-GIF_MIN_SIDE // 25) and 25 * scale >= GIF_MIN_SIDE
    video = tmp_path / "tiny.gif"
    write_video(video, frames)
    with Image.open(video) as gif:
        assert gif.n_frames == 6 and gif.size == (25 * scale, 31 * scale)
        gif.seek(3)
        picture = np.asarray(gif.convert("RGB"))
    assert np.array_equal(picture, frames[3].repeat(scale, axis=0).repeat(scale, axis=1))  # crisp blocks


def test_gif_durations_average_the_frame_rate() -> None:
    durations = gif_durations(201)
    assert all(d % 10 == 0 for d in durations) and abs(sum(durations) - 201 * 1000 / FPS) <= 10


def test_avi_is_mjpeg_and_odd_sizes_work(tmp_path: Path) -> None:
    video = tmp_path / "episode.avi"
    write_video(video, episode(10, 47, 33))
    assert "mjpeg" in stream_line(video)
    decoded = decode(video)
    assert len(decoded) == 10 and decoded[0].shape == (48, 34, 3)  # padded, as OpenCV alone would crop to 46 x 32


def test_write_video_refuses_another_suffix(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"invalid --video .*episode\.webm.*\.mp4, \.gif, \.avi"):
        write_video(tmp_path / "episode.webm", episode(2, 8, 8))
    assert not (tmp_path / "episode.webm").exists()


def assert_one_line_error(result, *needles: str) -> str:
    assert result.exit_code == 2, f"exit {result.exit_code}: {result.output}"
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.strip()]
    assert len(errors) == 1 and errors[0].startswith("Error"), result.output
    for needle in needles:
        assert needle in errors[0], f"{needle!r} not in {errors[0]!r}"
    return errors[0]


@pytest.mark.parametrize("name", ["episode.webm", "episode.mov", "episode"])
def test_eval_refuses_a_bad_video_suffix_before_it_plays(tmp_path: Path, monkeypatch, name: str) -> None:
    def no_evaluation(*args, **kwargs):
        raise AssertionError("the evaluation ran before --video was checked")

    monkeypatch.setattr("vmap_cli.cli.commands.evaluate.evaluate", no_evaluation)
    video = tmp_path / name
    result = run_cli("eval", "--policy", "scripted", "--steps", "200", "--video", video, "--runs-dir", tmp_path)
    assert_one_line_error(result, "--video", name, *cli_config.VIDEO_SUFFIXES)
    assert not video.exists()


def test_eval_writes_an_h264_mp4(tmp_path: Path) -> None:
    video = tmp_path / "episode.mp4"
    result = run_cli("eval", "--policy", "scripted", "--steps", "200", "--video", video, "--runs-dir", tmp_path)
    assert result.exit_code == 0, result.output
    assert f"video: {video} (201 frames)" in result.output
    assert "Video: h264" in stream_line(video)
    assert len(decode(video)) == 201


def test_eval_writes_a_looping_gif(tmp_path: Path) -> None:
    video = tmp_path / "episode.gif"
    result = run_cli("eval", "--policy", "scripted", "--steps", "200", "--video", video, "--runs-dir", tmp_path)
    assert result.exit_code == 0, result.output
    with Image.open(video) as gif:
        assert gif.n_frames == 201 and gif.info["loop"] == 0


@pytest.mark.parametrize("suffix", VIDEO_SUFFIXES)
def test_the_cli_accepts_every_suffix_the_writer_writes(tmp_path: Path, suffix: str) -> None:
    assert set(VIDEO_SUFFIXES) >= {".mp4", ".gif", ".avi"}
    video = str(tmp_path / f"episode{suffix}")
    assert cli_config.EvalConfig(policy="scripted", video=video).video == video  # accepted, not refused


FULL = Path("/dev/full")
"""Linux's device whose every write fails with ENOSPC, as on a full disk."""


@pytest.mark.skipif(not FULL.exists(), reason="needs /dev/full")
@pytest.mark.parametrize("suffix", VIDEO_SUFFIXES)
def test_a_video_on_a_full_disk_says_so(tmp_path: Path, suffix: str) -> None:
    """The video is a link to /dev/full: the real encoders meet ENOSPC. An .mp4 said "invalid --video"
    (ffmpeg's exit, exit 2); an .avi was reported written (OpenCV says nothing of a failed write)."""
    video = tmp_path / f"episode{suffix}"
    video.symlink_to(FULL)
    result = run_cli("eval", "--policy", "scripted", "--steps", "200", "--video", video, "--runs-dir", tmp_path)
    line = assert_machine_error(result, str(video), "No space left on device" if suffix != ".avi" else "disk full")
    assert "invalid --video" not in line and not video.is_symlink()  # nothing half-written left


def test_a_writer_that_meets_a_full_disk_leaves_no_file_and_names_it(tmp_path: Path, monkeypatch) -> None:
    def half_written(path: Path, frames: list) -> None:
        path.write_bytes(b"GIF89a")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as Pillow raises it: no file name

    monkeypatch.setattr(video_module, "_write_gif", half_written)
    video = tmp_path / "episode.gif"
    result = run_cli("eval", "--policy", "scripted", "--steps", "200", "--video", video, "--runs-dir", tmp_path)
    assert_machine_error(result, "No space left on device", str(video))
    assert not video.exists()
