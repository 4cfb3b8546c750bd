"""Where a run comes from and who runs it: code version, library versions, host, and process probing.

A run record keeps the git commit (and whether the tree had changes), the versions of the
libraries a result depends on, and the host, process id and process start time of the
process that trains it, so that a later command can tell a run whose process died
(SIGKILL, a lost machine) from one still training, even after the pid was reused.
"""

from __future__ import annotations

import platform
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import psutil

PROJECT_DIR = Path(__file__).resolve().parent.parent
LIBRARIES = ("torch", "numpy", "gymnasium")


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def code_version(project_dir: Path = PROJECT_DIR) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the project's git tree; never raises."""
    commit = _git(["rev-parse", "HEAD"], project_dir)
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git(["status", "--porcelain"], project_dir)
    return {"commit": commit.strip(), "dirty": None if status is None else bool(status.strip())}


def library_versions() -> dict[str, str | None]:
    """Versions of Python and the libraries a result depends on (None: not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def hostname() -> str:
    return socket.gethostname()


def process_start(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), or None if it is gone."""
    try:
        return psutil.Process(pid).create_time()
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return None


def pid_alive(pid: int, start: float | None = None) -> bool:
    """Whether process ``pid`` runs on this host (and, if ``start`` is known, is the same process)."""
    try:
        process = psutil.Process(pid)
        if process.status() == psutil.STATUS_ZOMBIE:
            return False
        return start is None or process.create_time() == start
    except psutil.NoSuchProcess:
        return False
    except psutil.AccessDenied:
        return True  # alive, owned by someone else
