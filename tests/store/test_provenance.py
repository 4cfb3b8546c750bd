"""The machine a run records: a short, stable id from the CPU's vendor, family and widest vector unit."""

from __future__ import annotations

import pytest

from vmap_cli.store import provenance

EPYC = {"vendor_id": "AuthenticAMD", "model name": "AMD EPYC 7B13", "flags": "fpu sse2 avx avx2 fma"}
SAPPHIRE = {
    "vendor_id": "GenuineIntel",
    "model name": "Intel(R) Xeon(R) Platinum 8481C",
    "flags": "avx2 avx512f avx512_bf16 amx_bf16 amx_tile",
}


@pytest.mark.parametrize(
    ("cpuinfo", "machine_id", "native"),
    [
        (EPYC, "amd-epyc-avx2", False),
        (SAPPHIRE, "intel-xeon-amx", True),
        ({**SAPPHIRE, "flags": "avx2 avx512f"}, "intel-xeon-avx512", False),
        ({**SAPPHIRE, "flags": "avx2 avx512f avx512_bf16"}, "intel-xeon-avx512bf16", True),
    ],
)
def test_the_machine_id_names_vendor_family_and_the_widest_unit(cpuinfo: dict, machine_id: str, native: bool) -> None:
    found = provenance.machine(cpuinfo)
    assert (found["id"], found["bf16_native"]) == (machine_id, native)
    assert set(found["flags"]) <= set(provenance.CPU_FLAGS) and found["cpu"] == cpuinfo["model name"]


def test_this_machine_is_described() -> None:
    found = provenance.machine()
    assert found["id"] and found["cores"] >= 1 and isinstance(found["bf16_native"], bool)
