"""An evaluation episode's colour frames written as a video file.

* ``.mp4``: H.264 (libx264), yuv420p, ``+faststart``: plays in browsers, QuickTime, VLC and
  phones. Encoded by the ffmpeg binary that the ``imageio-ffmpeg`` wheel bundles (raw RGB
  frames piped to it), so no system ffmpeg is needed. 4:2:0 needs even dimensions: an odd frame gets one more row or
  column, a copy of its edge (no rescaling, so no blur).
* ``.gif``: with Pillow, one palette for the whole episode (no flicker), looping; frames
  whose shorter side is under :data:`GIF_MIN_SIDE` pixels are scaled up by a whole factor,
  nearest neighbour, so a tiny picture stays crisp and watchable in a README.
* ``.avi``: MJPEG with OpenCV, as before (padded to even sizes too: OpenCV would crop).
"""

from __future__ import annotations

import errno
import math
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from envs.validation import fail
from vmap_cli.store.config import VIDEO_SUFFIXES

FPS = 8.0
"""The suffixes :func:`write_video` writes (``--video`` of ``vmap eval``)."""
H264_CRF = 20
"""x264 constant rate factor: 0 lossless .. 51 worst; 20 keeps the text and edges clean."""
GIF_MIN_SIDE = 240
"""A GIF frame's shorter side is scaled up (by a whole factor) to at least this many pixels."""
GIF_PALETTE_SAMPLES = 16
"""Frames, evenly spread over the episode, that the GIF's one palette is computed from."""
MACHINE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS, errno.EACCES)
"""What ffmpeg may report that is the machine's refusal (a full disk, a quota, a read-only disk), not --video's."""


def write_video(path: Path, frames: list[np.ndarray]) -> None:
    """Write RGB uint8 ``frames`` (all of one size) to ``path``; the suffix picks the format."""
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        fail("--video", str(path), f"the file must end in {', '.join(VIDEO_SUFFIXES)}")
    if not frames:
        fail("--video", str(path), "there are no frames to write")
    shapes = {frame.shape for frame in frames}
    if len(shapes) != 1 or len(next(iter(shapes))) != 3 or next(iter(shapes))[2] != 3:
        raise ValueError(f"video frames must be RGB pictures of one size, not {sorted(shapes)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = {".mp4": _write_mp4, ".gif": _write_gif, ".avi": _write_avi}[suffix]
    try:
        writer(path, [np.ascontiguousarray(frame, dtype=np.uint8) for frame in frames])
    except OSError as exc:  # a full disk: no half-written video is left, and the error names the file
        path.unlink(missing_ok=True)
        if exc.errno is not None and exc.filename is None:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


def even_frame(frame: np.ndarray) -> np.ndarray:
    """``frame`` with its height and width made even by repeating the last row / column."""
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def h264_command(path: Path, width: int, height: int) -> list[str]:
    """The bundled ffmpeg reading raw RGB frames on stdin and writing a browser-ready H.264 ``path``."""
    import imageio_ffmpeg

    raw = ["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{FPS:g}", "-i", "-"]
    h264 = ["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", str(H264_CRF), "-preset", "medium"]
    h264 += ["-tune", "animation", "-movflags", "+faststart", "-an"]
    return [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y", *raw, *h264, str(path)]


def _write_mp4(path: Path, frames: list[np.ndarray]) -> None:
    try:
        h, w = even_frame(frames[0]).shape[:2]
        command = h264_command(path, w, h)
    except (ImportError, RuntimeError) as error:  # no wheel for this platform and no ffmpeg found
        fail("--video", str(path), f"no H.264 encoder here ({error}); pip install imageio-ffmpeg")
    with tempfile.TemporaryFile() as log:  # a file, not a pipe: ffmpeg never blocks on it
        try:
            process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log)
        except OSError as error:
            fail("--video", str(path), f"cannot run ffmpeg {command[0]}: {error.strerror or error}")
        try:
            for frame in frames:
                process.stdin.write(even_frame(frame).tobytes())
        except BrokenPipeError:
            pass  # ffmpeg quit early: its exit status and log say why
        finally:
            process.stdin.close()
        code = process.wait()
        log.seek(0)
        lines = log.read().decode(errors="replace").strip().splitlines()
    if code != 0:
        path.unlink(missing_ok=True)
        for number in MACHINE_ERRORS:  # ffmpeg's last line is its summary; the cause is said before it
            if any(os.strerror(number) in line for line in lines):
                raise OSError(number, f"{os.strerror(number)}: ffmpeg could not write the video", str(path))
        fail("--video", str(path), f"ffmpeg exited with {code}: {lines[-1] if lines else 'no message'}")


def gif_scale(height: int, width: int) -> int:
    """The whole factor that brings the shorter side to at least :data:`GIF_MIN_SIDE` pixels."""
    return max(1, math.ceil(GIF_MIN_SIDE / max(1, min(height, width))))


def gif_durations(count: int) -> list[int]:
    """Per-frame milliseconds that keep :data:`FPS`: a GIF counts in hundredths, so 125 ms is 120, 130, ..."""
    return [round((i + 1) * 100 / FPS) * 10 - round(i * 100 / FPS) * 10 for i in range(count)]


def _write_gif(path: Path, frames: list[np.ndarray]) -> None:
    from PIL import Image

    scale = gif_scale(*frames[0].shape[:2])
    if scale > 1:
        frames = [frame.repeat(scale, axis=0).repeat(scale, axis=1) for frame in frames]
    # One palette for the episode, from a strip of frames spread over it: the colours do not flicker.
    picks = np.linspace(0, len(frames) - 1, min(len(frames), GIF_PALETTE_SAMPLES)).round().astype(int)
    strip = Image.fromarray(np.concatenate([frames[i] for i in picks], axis=0))
    palette = strip.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    images = [Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames]
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=gif_durations(len(images)),
        loop=0,
        disposal=1,
        optimize=False,
    )


def _write_avi(path: Path, frames: list[np.ndarray]) -> None:
    import cv2

    h, w = even_frame(frames[0]).shape[:2]  # OpenCV's MJPEG would crop an odd row / column away
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (w, h))
    if not writer.isOpened():
        fail("--video", str(path), "OpenCV cannot write this file here")
    for frame in frames:
        writer.write(np.ascontiguousarray(even_frame(frame)[:, :, ::-1]))
    writer.release()
    written = cv2.VideoCapture(str(path))  # OpenCV says nothing of a failed write (a full disk): count the frames
    count = int(written.get(cv2.CAP_PROP_FRAME_COUNT)) if written.isOpened() else 0
    written.release()
    if count != len(frames):
        raise OSError(errno.EIO, f"OpenCV wrote {count} of {len(frames)} frames (is the disk full?)", str(path))
