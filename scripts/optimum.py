"""Print the exact best expected score at ER 0 of the presets (envs.optimum): upper and lower bounds.

python scripts/optimum.py                      # every preset (three-agent's lower bound: ~2 min; the bigger
                                               # presets are not tractable, and say so)
python scripts/optimum.py --preset two-agent
"""

from __future__ import annotations

import argparse
import time

from envs.config import PRESETS, make_config
from envs.optimum import optimum


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), action="append", help="default: every preset")
    args = parser.parse_args()
    print("| preset | mechanics | expected best total reward | over starts: min - max | starts | seconds |")
    print("| --- | --- | --- | --- | --- | --- |")
    for preset in args.preset or sorted(PRESETS, key=len):
        for mechanics in ("removed", "parked"):
            started = time.perf_counter()
            try:
                best = optimum(make_config(preset, error_rate=0.0), mechanics)
            except ValueError as exc:  # the tables would take gigabytes: say so, and go on
                print(f"| {preset} | {mechanics} | not tractable ({exc}) | - | - | - |")
                continue
            took = time.perf_counter() - started
            row = f"{best.mean:.1f} | {best.low:g} - {best.high:g} | {best.starts} | {took:.1f}"
            print(f"| {preset} | {mechanics} ({'upper' if mechanics == 'removed' else 'lower'} bound) | {row} |")


if __name__ == "__main__":
    main()
