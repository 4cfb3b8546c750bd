"""Give the committed runs that predate the machine record their machine, inferred and said so.

    python scripts/infer_machines.py      (once; a run that records its machine is left as it is)

Runs since the record of machines carry ``machine_source = recorded``. For the older ones the
machine is inferred from the run's creation time (its id starts with it, UTC) and what the
session notes of that time say: until 2026-12-16 every session ran on an Intel Xeon with
AMX (bf16 native; the notes of those stops name "the Intel machine"), from 2026-12-17 on the
2-core AMD EPYC without AVX-512 or bf16 (stops 19-24). Each row says which rule it came from.
"""

from __future__ import annotations

from pathlib import Path

from vmap_cli.store.results import read_results, write_results

ROOT = Path(__file__).resolve().parent.parent
SWITCH = "20261217"
"""The first day of the AMD EPYC sessions (UTC, as run ids start)."""
INTEL = ("intel-xeon-amx", "inferred: created before 2026-12-17, when the sessions ran on an Intel Xeon with AMX")
AMD = ("amd-epyc-avx2", "inferred: created from 2026-12-17, when the sessions ran on the 2-core AMD EPYC (AVX2)")


def inferred(run_id: str) -> tuple[str, str]:
    return INTEL if run_id[:8] < SWITCH else AMD


def main() -> None:
    for runs_csv in sorted((ROOT / "results").glob("*/runs.csv")):
        folder = runs_csv.parent
        results = read_results(folder)
        changed = [r for r in results if not r.row.get("machine")]
        for r in changed:
            r.row["machine"], r.row["machine_source"] = inferred(r.id)
        if changed:
            write_results(folder, changed)
        print(f"{folder.relative_to(ROOT)}: {len(changed)} of {len(results)} runs given an inferred machine")


if __name__ == "__main__":
    main()
