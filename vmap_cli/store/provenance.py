"""Where a run comes from and who runs it: code version, library versions, machine, host, and process probing.

A run record keeps the git commit (and whether the tree had changes), the versions of the
libraries a result depends on, the machine that trained it (:func:`machine`: a sync run is
bit-identical only on one kind of CPU, and bf16 is native on some and emulated on others),
and the host, process id and process start time of the process that trains it, so that a
later command can tell a run whose process died (SIGKILL, a lost machine) from one still
training, even after the pid was reused.
"""

from __future__ import annotations

import os
import platform
import re
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import psutil

PROJECT_DIR = Path(__file__).resolve().parent.parent
LIBRARIES = ("torch", "numpy", "gymnasium")
CPU_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")
"""The CPU flags that change a run's numbers or speed: the vector width, and native bf16 (AVX-512 BF16, AMX)."""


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


def _cpuinfo(path: Path = Path("/proc/cpuinfo")) -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (empty where there is none: not Linux)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


def machine_id(vendor: str, model: str, flags: list[str]) -> str:
    """A short, stable name of a kind of machine, e.g. ``amd-epyc-avx2`` or ``intel-xeon-amx``.

    Vendor, CPU family and the widest of the flags that matter: machines with one name run a
    sync run to the same bits and bf16 at the same speed.
    """
    known = {"GenuineIntel": "intel", "AuthenticAMD": "amd"}
    vendor_name = known.get(vendor, re.sub(r"[^a-z0-9]+", "", vendor.lower()))
    family = next(
        (f for f in ("xeon", "epyc", "ryzen", "core", "threadripper") if f in model.lower()),
        platform.machine().lower() or "cpu",
    )
    if "amx_bf16" in flags:
        width = "amx"
    elif "avx512_bf16" in flags:
        width = "avx512bf16"
    elif "avx512f" in flags:
        width = "avx512"
    elif "avx2" in flags:
        width = "avx2"
    else:
        width = platform.machine().lower() or "cpu"
    return "-".join(part for part in (vendor_name or "unknown", family, width) if part)


def bf16_native(flags: list[str]) -> bool:
    """Whether the CPU computes bf16 in hardware (AVX-512 BF16 or AMX); elsewhere torch emulates it, about 5x slower."""
    return "avx512_bf16" in flags or "amx_bf16" in flags


def machine(cpuinfo: dict[str, str] | None = None) -> dict[str, Any]:
    """The machine that trains a run: CPU model, vendor, the flags that matter, cores, and its short id."""
    info = _cpuinfo() if cpuinfo is None else cpuinfo
    model = info.get("model name", platform.processor() or platform.machine())
    vendor = info.get("vendor_id", "")
    present = set(info.get("flags", "").split())
    flags = [f for f in CPU_FLAGS if f in present]
    return {
        "id": machine_id(vendor, model, flags),
        "cpu": model,
        "vendor": vendor or None,
        "flags": flags,
        "cores": os.cpu_count(),
        "bf16_native": bf16_native(flags),
    }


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
