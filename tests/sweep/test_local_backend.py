"""The local backend's share of the cores: what this process may use, not what the node has."""

from __future__ import annotations

import pytest

from vmap_cli.sweep import local_backend
from vmap_cli.sweep.grid import Job


class FakeRun:
    """A ``vmap train`` subprocess that records its environment and succeeds at once."""

    envs: list[dict[str, str]] = []

    def __init__(self, command: list[str], env: dict[str, str], **kwargs: object) -> None:
        self.envs.append(env)
        self.returncode = 0

    def communicate(self) -> tuple[str, str]:
        return "", ""


def test_runs_share_the_cores_the_job_was_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VMAP_THREADS", raising=False)
    monkeypatch.setattr(local_backend.os, "cpu_count", lambda: 64)  # the node
    monkeypatch.setattr(local_backend.os, "sched_getaffinity", lambda pid: set(range(8)))  # the Slurm job's cpus
    monkeypatch.setattr(local_backend.subprocess, "Popen", FakeRun)
    FakeRun.envs = []
    jobs = [Job("two-agent", "a3c", 0.01, seed, ()) for seed in (1, 2)]
    codes = local_backend.LocalBackend(4, "runs", "sweep").run(jobs, lambda job, code: None)
    assert codes == [0, 0]
    assert [(env["VMAP_THREADS"], env["OMP_NUM_THREADS"]) for env in FakeRun.envs] == [("2", "2")] * 2
