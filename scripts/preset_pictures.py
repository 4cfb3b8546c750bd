"""Draw every preset's colour render at the start of an episode into docs/presets/PRESET.png.

The pictures of docs/game.md's preset table: what a video of each layout looks like (the
agents see the grey 84 x 84 frames, never this).

    python scripts/preset_pictures.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import gymnasium

import envs  # noqa: F401  (registers MilkFactory-v0)
from envs.config import PRESETS

OUT = Path(__file__).resolve().parents[1] / "docs" / "presets"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for preset in PRESETS:
        env = gymnasium.make("MilkFactory-v0", preset=preset, render_mode="rgb_array")
        env.reset(seed=0)
        path = OUT / f"{preset}.png"
        cv2.imwrite(str(path), cv2.cvtColor(env.render(), cv2.COLOR_RGB2BGR))
        print(path)


if __name__ == "__main__":
    main()
