"""Precision, threads and pipelining of a run: what ``auto`` means on this machine; the autocast context.

bf16 autocast runs the convolutions and matrix products in bfloat16 where the hardware has
it (AMX or AVX-512 BF16 on x86 CPUs, bf16 on CUDA): about twice the speed of fp32 on these
CPUs for this network, with the loss, the returns and the optimiser kept in fp32; the copy
of the network that plays holds its weights in bf16 (``network.make_acting_model``). Where the
hardware lacks it, ``auto`` is fp32 (bf16 then still works, emulated and slow). ``auto`` is
resolved when a run starts and the run records the result, so that its config reproduces it.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import torch


def hardware_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bf16 natively."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """``auto`` -> bf16 where the hardware has it, else fp32; fp32 and bf16 as given."""
    if precision == "auto":
        return "bf16" if hardware_bf16(device) else "fp32"
    return precision


def resolve_threads(threads: int) -> int:
    """Torch threads: ``threads``, else $VMAP_THREADS, else the cores this process may run on."""
    return threads or int(os.environ.get("VMAP_THREADS", "0")) or len(os.sched_getaffinity(0))


def resolve_pipeline(
    pipeline: str, device: torch.device, mode: str, threads: int, learner: str = "a2c", memory: str = "none"
) -> str:
    """``auto`` -> on for an A2C sync run on the CPU with 2+ threads (acting on one, learning on the other), else off.

    On one thread the two halves would only take turns; on CUDA the overlap is untested here;
    PPO learns from the policy that played, never one update old; a recurrent network's
    rollout is unrolled from the state it was played with.
    """
    if pipeline == "auto":
        plain = learner == "a2c" and memory == "none"
        return "on" if plain and mode == "sync" and device.type == "cpu" and threads >= 2 else "off"
    return pipeline


def compute_dtype(precision: str) -> torch.dtype:
    """The dtype the network's layers compute in at ``precision`` (what :func:`autocast` sets)."""
    return torch.bfloat16 if precision == "bf16" else torch.float32


@contextlib.contextmanager
def autocast(precision: str, device: torch.device) -> Iterator[None]:
    """Forward passes inside run in ``precision`` (bf16: autocast; fp32: as they are)."""
    if precision == "bf16":
        with torch.autocast(device.type, dtype=compute_dtype(precision)):
            yield
    else:
        yield
