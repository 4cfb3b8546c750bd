"""Torch devices by name, refused with a clear message where they do not exist."""

from __future__ import annotations

import torch

from agents.config import check_device_name
from envs.validation import fail


def resolve_device(name: str) -> torch.device:
    """The torch device ``name`` ('cpu', 'cuda', 'cuda:1', 'mps'); a ConfigError where it is not here."""
    check_device_name("device", name)
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        fail("device", name, "no CUDA GPU is available here (use cpu)")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        fail("device", name, f"this machine has {torch.cuda.device_count()} CUDA device(s)")
    if device.type == "mps" and not torch.backends.mps.is_available():
        fail("device", name, "MPS is not available here (use cpu)")
    return device
