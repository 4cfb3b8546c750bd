"""An evaluation episode's colour frames written as a video file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envs.validation import fail

FPS = 8.0


def write_video(path: Path, frames: list[np.ndarray]) -> None:
    """Write RGB ``frames`` to ``path`` (.mp4: MPEG-4, .avi: MJPEG) with OpenCV."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix.lower() == ".mp4" else "MJPG"))
    writer = cv2.VideoWriter(str(path), fourcc, FPS, (w, h))
    if not writer.isOpened():
        fail("video", str(path), "OpenCV cannot write this file here")
    for frame in frames:
        writer.write(frame[:, :, ::-1].copy())
    writer.release()
