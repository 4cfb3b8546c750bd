"""What auto means on this machine: the precision by the hardware, the threads by argument, env and cores."""

from __future__ import annotations

import pytest
import torch

import agents.precision as precision
from agents.precision import autocast, compute_dtype, resolve_precision, resolve_threads

CPU = torch.device("cpu")


@pytest.mark.parametrize(("hardware", "auto"), [(True, "bf16"), (False, "fp32")])
def test_auto_is_bf16_exactly_where_the_hardware_has_it(monkeypatch, hardware: bool, auto: str) -> None:
    monkeypatch.setattr(precision, "hardware_bf16", lambda device: hardware)
    assert resolve_precision("auto", CPU) == auto
    assert resolve_precision("fp32", CPU) == "fp32" and resolve_precision("bf16", CPU) == "bf16"  # as given


@pytest.mark.parametrize(("amx", "avx512_bf16"), [(False, False), (True, False), (False, True)])
def test_the_cpu_answer_is_the_cpus_own_flags(monkeypatch, amx: bool, avx512_bf16: bool) -> None:
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    assert precision.hardware_bf16(CPU) is (amx or avx512_bf16)
    assert precision.hardware_bf16(torch.device("meta")) is False  # neither CPU nor CUDA: never assumed


def test_threads_come_from_the_argument_then_the_environment_then_the_cores(monkeypatch) -> None:
    monkeypatch.setattr(precision.os, "sched_getaffinity", lambda pid: {0, 1, 2})
    monkeypatch.setenv("VMAP_THREADS", "2")
    assert resolve_threads(1) == 1
    assert resolve_threads(0) == 2
    monkeypatch.delenv("VMAP_THREADS")
    assert resolve_threads(0) == 3  # the cores this process may run on, not the machine's


def test_autocast_computes_in_the_precisions_dtype() -> None:
    layer = torch.nn.Linear(4, 4)
    for name in ("fp32", "bf16"):
        with autocast(name, CPU):
            out = layer(torch.ones(1, 4))
        assert out.dtype == compute_dtype(name) == (torch.bfloat16 if name == "bf16" else torch.float32)
