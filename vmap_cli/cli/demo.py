"""``make run``: the embedded default job, a short two-agent VMA3C training, its evaluation and plots.

It is the same as typing::

    vmap train --preset two-agent --algo vma3c --error-rate 0.01 --steps 300000 --checkpoints 10
    vmap eval --checkpoint RUN --video runs/RUN/episode.mp4
    vmap eval --policy scripted
    vmap plot RUN --out runs/RUN/figures

and takes a few minutes on two CPU cores. ``DEMO_STEPS`` in the environment changes the budget.
"""

from __future__ import annotations

import os

from vmap_cli.cli.entry import configure_process

configure_process()  # before torch loads, as the `vmap` command does

from vmap_cli.cli.main import cli  # noqa: E402
from vmap_cli.store.registry import Registry  # noqa: E402


def run(args: list[str]) -> None:
    """One ``vmap`` command, as typed; a failure stops the demo with its exit status."""
    print(f"\n$ vmap {' '.join(args)}", flush=True)
    code = cli.main(args, prog_name="vmap", standalone_mode=False)
    if code:
        raise SystemExit(code)


def main() -> None:
    steps = os.environ.get("DEMO_STEPS", "300000")
    runs_dir = os.environ.get("DEMO_RUNS_DIR", "runs")
    before = {row.id for row in Registry(runs_dir).list()}
    run(
        [
            "train",
            "--preset",
            "two-agent",
            "--algo",
            "vma3c",
            "--error-rate",
            "0.01",
            "--steps",
            steps,
            "--checkpoints",
            "10",
            "--runs-dir",
            runs_dir,
        ]
    )
    (run_id,) = {row.id for row in Registry(runs_dir).list()} - before  # the run this demo made
    run(["eval", "--checkpoint", run_id, "--video", f"{runs_dir}/{run_id}/episode.mp4", "--runs-dir", runs_dir])
    run(["eval", "--policy", "scripted"])
    run(["plot", run_id, "--out", f"{runs_dir}/{run_id}/figures", "--runs-dir", runs_dir])


if __name__ == "__main__":
    main()
