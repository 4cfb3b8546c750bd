"""The golden run: a fixed-seed sync run's evaluations and final weights, pinned per kind of machine.

A sync run is bit-identical run after run on one kind of CPU (vendor, family, vector width:
:func:`vmap_cli.store.provenance.machine_id`); this test keeps that promise across changes
of the code. A refactor that changes no number passes; one that changes any bit of any
evaluation or weight fails here. On a kind of machine with no pinned numbers yet the test is
skipped, saying how to pin them:

    .venv/bin/python tests/experiment/test_golden.py --record
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest
import torch

from agents.checkpoint import load_checkpoint
from vmap_cli.store import provenance

GOLDEN = Path(__file__).with_name("golden.json")
ARGS = (
    "--preset", "two-agent", "--algo", "vma3c", "--observation", "grid", "--seed", "3",
    "--steps", "4000", "--checkpoints", "4", "--eval-steps", "400", "--num-envs", "4",
    "--precision", "fp32", "--threads", "1", "--mode", "sync", "--pipeline", "off",
    "--keep-checkpoints", "last", "--quiet",
)  # fmt: skip
"""A whole run of the default VMA3C learner in a few seconds: 4 checkpoints, 2 episodes an evaluation."""

pytestmark = pytest.mark.slow


def weights_sha256(state: dict) -> str:
    """SHA-256 over the model's tensors, in key order, as raw bytes (names and shapes included)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(state["model"].items()):
        digest.update(f"{name}{tuple(tensor.shape)}{tensor.dtype}".encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def golden_run(runs_dir: Path) -> dict:
    """Train the golden run; its evaluations (step, every episode's total) and its final weights' checksum."""
    from conftest import run_cli, run_dirs

    result = run_cli("train", *ARGS, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output + result.stderr
    (run_dir,) = run_dirs(runs_dir)
    record = json.loads((run_dir / "run.json").read_text())
    latest = max(record["checkpoints"], key=lambda c: c["step"])
    state = load_checkpoint(run_dir / latest["path"])
    return {
        "evaluations": [[e["step"], e["episode_rewards"]] for e in record["evaluations"]],
        "weights_sha256": weights_sha256(state),
        "torch": torch.__version__,
    }


def test_the_golden_run_is_what_it_was(tmp_path: Path) -> None:
    machine = provenance.machine()["id"]
    pinned = json.loads(GOLDEN.read_text()).get(machine)
    if pinned is None:
        pytest.skip(f"no golden numbers for machine {machine}: pin them with python {Path(__file__).name} --record")
    if pinned["torch"] != torch.__version__:
        pytest.skip(f"golden numbers of torch {pinned['torch']}, this is {torch.__version__}")
    assert golden_run(tmp_path / "runs") == pinned


def record() -> None:
    """Pin this machine's numbers (a new kind of machine, or a change that is meant to change them)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, for conftest
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        numbers = golden_run(Path(tmp) / "runs")
    pinned = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    pinned[provenance.machine()["id"]] = numbers
    GOLDEN.write_text(json.dumps(pinned, indent=1, sort_keys=True) + "\n")
    print(f"{GOLDEN}: pinned {provenance.machine()['id']}")


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    record()
