"""The paper's claims judged against a report's numbers: reproduced, partly, or not, and why.

Why rules rather than prose: a verdict written by hand goes stale the moment a new seed is
exported; these are recomputed with every report, from the across-seed means of the
paper-faithful methods (``A3C`` and ``VMA3C`` with every setting at its default). A verdict
on fewer than :data:`SEEDS_FOR_A_CLAIM` seeds says so ("provisional"). Variants of a method
that do better in the same cell (e.g. a curriculum) are named in the reason, never in place
of the paper's own setting.

Precision is the one setting judged apart rather than as a variant: ``A3C precision=fp32`` is
the paper's A3C computed in fp32 (what ``--precision auto`` gives on a CPU without bf16), so
its cells get their own verdicts, labelled ``E1 (fp32)``, beside the default's. Pooling the two
precisions' seeds would hide a difference the reader may want to see; judging only the
default would leave a machine without bf16 unable to test a claim.

Thresholds, as fractions of the scripted ceiling of the same preset and ER (the paper's own
figures, 500 and ~900, are not reachable under the SPEC's rules, see ``envs/optimum.py``):
"high" is at least :data:`HIGH`, "poor" at most :data:`POOR`.
"""

from __future__ import annotations

import math
from typing import Any

from vmap_cli.analysis.markdown import table_head, table_row

HIGH = 0.9
"""A mean final performance of at least this share of the scripted ceiling is "high" (about the optimum)."""
POOR = 0.2
"""At most this share of the scripted ceiling is "poor" (the random policy is at 5-7 %)."""
SEEDS_FOR_A_CLAIM = 3
"""Seeds a verdict needs before it is more than provisional."""
STUCK = 20.0
"""A pick-up robot whose final mean is at most this an episode is stuck: one pick (+10), then never a drop."""
E2_A3C_BEST = 300.0
"""The paper's three-agent A3C: "at most ~300" (Figs. 10, 11)."""
OPTIMUM_AT_ER_0 = {"two-agent": 441.5, "three-agent": 888.1}
"""The most any policy can average at ER 0 (``envs.optimum``, mechanics removed; 5 s to recompute,
so quoted here, and tests/analysis/test_verdicts.py recomputes them)."""
E1_E2 = {
    "two-agent": ("E1", "~500, about the optimum", "poor, stuck after picking"),
    "three-agent": ("E2", "up to ~900", "at most ~300"),
}
"""Per preset: the experiment, the paper's VMA3C claim and its A3C claim at ER 0.01."""


def _share(cell: dict[str, Any]) -> float | None:
    return cell["fraction_of_ceiling"]


def percent(share: float) -> str:
    """A share of the ceiling as the verdicts print it: rounded down, so 89.99 % never reads as the 90 % it misses."""
    return f"{math.floor(1000 * share + 1e-9) / 10:.1f} %"


def _final(cell: dict[str, Any]) -> str:
    f = cell["final"]
    interval = f" [{f['low']:.1f}, {f['high']:.1f}]" if f["low"] is not None else ""
    seeds = len(cell["seeds"])
    share = f"{percent(_share(cell))} of the scripted {cell['ceiling']:.1f}"
    return f"{f['mean']:.1f}{interval} ({seeds} seed{'s' if seeds > 1 else ''}, {share})"


def _settle(verdict: str, cells: list[dict[str, Any]]) -> str:
    fewest = min(len(c["seeds"]) for c in cells)
    return (
        verdict if fewest >= SEEDS_FOR_A_CLAIM else f"{verdict} (provisional: {fewest} seed{'s' if fewest > 1 else ''})"
    )


def _named_precision(method: str) -> str:
    """The precision a method's name gives (``"... precision=fp32 ..."``: ``"fp32"``), "" for the default."""
    named = [c.removeprefix("precision=") for c in method.split()[1:] if c.startswith("precision=")]
    return named[0] if named else ""


def precision_of(method: str) -> str | None:
    """The precision a paper-faithful method names (``"VMA3C precision=fp32"``: ``"fp32"``; ``"VMA3C"``: ``""``,
    the default), or None for any other method (a variant or an ablation)."""
    algo, *changes = method.split()
    if algo not in ("A3C", "VMA3C") or len(changes) > 1 or (changes and not changes[0].startswith("precision=")):
        return None
    return changes[0].removeprefix("precision=") if changes else ""


def _better_variants(cells: list[dict[str, Any]], paper: dict[str, Any]) -> str:
    """Variants of the paper's method in the same cell and precision whose mean is higher: named, with their
    number (the paper's method in another precision is not a variant: it has verdicts of its own). Only a
    variant with as many seeds as a claim needs is named: one lucky seed is not a better method."""
    better = [
        c
        for c in cells
        if c["algo"] == paper["algo"]
        and precision_of(c["method"]) is None
        and _named_precision(c["method"]) == _named_precision(paper["method"])
        and c["error_rate"] == paper["error_rate"]
        and c["final"]
        and c["final"]["mean"] > paper["final"]["mean"]
        and _share(c) is not None
        and _share(c) >= HIGH
        and len(c["seeds"]) >= SEEDS_FOR_A_CLAIM
    ]
    return "".join(f"; at ER {c['error_rate']:g} `{c['method']}` reaches {_final(c)}" for c in better)


def _find(cells: list[dict[str, Any]], method: str, error_rate: float) -> dict[str, Any] | None:
    for c in cells:
        if c["method"] == method and abs(c["error_rate"] - error_rate) < 1e-9 and c["final"] and _share(c) is not None:
            return c
    return None


def _level(share: float) -> str:
    return "high" if share >= HIGH else "poor" if share <= POOR else "in between"


def judge(experiment: dict[str, Any]) -> list[dict[str, str]]:
    """The verdicts one experiment (a preset at one protocol) allows: E1/E2 at ER 0.01, E3 across ERs,
    for the paper's methods in each precision they ran in (the default first)."""
    preset, cells = experiment["preset"], experiment["cells"]
    if preset not in E1_E2:
        return []
    precisions = {p for c in cells if (p := precision_of(c["method"])) is not None}
    return [v for precision in sorted(precisions) for v in _judge_in(preset, cells, precision)]


def _judge_in(preset: str, cells: list[dict[str, Any]], precision: str) -> list[dict[str, str]]:
    """The verdicts on the paper's methods computed in ``precision`` ("" the default)."""
    suffix = f" precision={precision}" if precision else ""
    label = f" ({precision})" if precision else ""
    name, vma3c_claim, a3c_claim = E1_E2[preset]
    name += label
    out = []
    vma3c, a3c = _find(cells, "VMA3C" + suffix, 0.01), _find(cells, "A3C" + suffix, 0.01)
    if vma3c is not None:
        share = _share(vma3c)
        verdict = "reproduced" if share >= HIGH else "partly" if share > POOR else "not reproduced"
        reason = f"final {_final(vma3c)}"
        best = OPTIMUM_AT_ER_0[preset]
        if preset == "three-agent":
            reason += (
                f"; the best mean any policy can reach at ER 0 is {best} (envs/optimum.py), so ~900 is a best episode"
            )
        else:
            reason += f"; the optimum under the SPEC's rules is {best} at ER 0, not 500"
        claim = f"VMA3C, ER 0.01: {vma3c_claim}"
        out.append(_verdict(name, claim, _settle(verdict, [vma3c]), reason + _better_variants(cells, vma3c)))
    if a3c is not None:
        share = _share(a3c)
        pickups = [v for k, v in a3c["robots"].items() if k.startswith("pickup")]
        stuck = all(v <= STUCK for v in pickups)
        detail = f"final {_final(a3c)}; its pick-up robots earn {', '.join(f'{v:.1f}' for v in pickups)} an episode"
        if preset == "three-agent":
            best = a3c["final"]["mean"]
            verdict = "reproduced" if best <= E2_A3C_BEST * 1.2 and best >= E2_A3C_BEST * 0.5 else "not reproduced"
            if best < E2_A3C_BEST * 0.5:
                detail += f": far below the paper's ~300 (the random policy scores {a3c['random']:.1f})"
            elif best > E2_A3C_BEST * 1.2:
                detail += ": far above the paper's ~300, without the map"
        else:
            verdict = "reproduced" if share <= POOR and stuck else "not reproduced"
            detail += " (one pick, no drop: stuck after picking)" if stuck else ""
        out.append(_verdict(name, f"A3C, ER 0.01: {a3c_claim}", _settle(verdict, [a3c]), detail))
    if vma3c is not None and a3c is not None and preset == "three-agent":
        ratio = vma3c["final"]["mean"] / a3c["final"]["mean"]
        verdict = "reproduced" if ratio >= 3 else "not reproduced"
        reason = f"VMA3C / A3C = {ratio:.1f} (the paper: about 3, i.e. ~200 % higher)"
        out.append(_verdict(name, "VMA3C ~200 % higher than A3C", _settle(verdict, [vma3c, a3c]), reason))
    out += _judge_e3(preset, cells, suffix, label)
    return out


def _judge_e3(preset: str, cells: list[dict[str, Any]], suffix: str, label: str) -> list[dict[str, str]]:
    ers = sorted({c["error_rate"] for c in cells if c["error_rate"] > 0.01 + 1e-9})
    out = []
    vma3c = [c for er in ers if (c := _find(cells, "VMA3C" + suffix, er)) is not None]
    if vma3c:
        high = [c for c in vma3c if _share(c) >= HIGH]
        verdict = "reproduced" if len(high) == len(vma3c) else "partly" if high else "not reproduced"
        parts = [
            f"ER {c['error_rate']:g}: {c['final']['mean']:.1f} ({percent(_share(c))}, {_level(_share(c))})"
            for c in vma3c
        ]
        variants = "".join(_better_variants(cells, c) for c in vma3c if _share(c) < HIGH)
        claim = "VMA3C stays high whatever the ER"
        out.append(_verdict("E3" + label, f"{preset}: {claim}", _settle(verdict, vma3c), "; ".join(parts) + variants))
    a3c = [c for er in ers if (c := _find(cells, "A3C" + suffix, er)) is not None]
    low = _find(cells, "A3C" + suffix, 0.01)
    if a3c:
        series = ([low] if low is not None else []) + a3c
        means = [c["final"]["mean"] for c in series]
        rising = all(b > a for a, b in zip(means, means[1:], strict=False))
        poor = all(_share(c) <= POOR for c in a3c)
        verdict = "reproduced" if rising and poor else "partly" if rising or poor else "not reproduced"
        parts = ", ".join(f"{c['final']['mean']:.1f} at {c['error_rate']:g}" for c in series)
        reason = (
            f"{parts}: {'rising' if rising else 'not rising'} with the ER, {'poor' if poor else 'not poor'} throughout"
        )
        claim = f"{preset}: A3C stays poor, its mean rising with the ER"
        out.append(_verdict("E3" + label, claim, _settle(verdict, a3c), reason))
    return out


def _verdict(experiment: str, claim: str, verdict: str, reason: str) -> dict[str, str]:
    return {"experiment": experiment, "claim": claim, "verdict": verdict, "reason": reason}


def by_budget(experiments: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every claim's verdicts side by side, one per training budget it was judged at (1 M, 4 M, ...).

    A claim is its experiment label (``E1``, ``E3 (fp32)``) and wording; its verdict at a budget
    is that experiment's (its preset at that budget). A claim a budget did not judge has none
    there: nothing was run for it.
    """
    claims: dict[tuple[str, str], dict[str, Any]] = {}
    for exp in experiments:
        for v in exp.get("verdicts", []):
            entry = claims.setdefault(
                (v["experiment"], v["claim"]), {"experiment": v["experiment"], "claim": v["claim"], "budgets": {}}
            )
            entry["budgets"][str(exp["total_steps"])] = {"verdict": v["verdict"], "reason": v["reason"]}
    return [claims[key] for key in sorted(claims)]


def by_budget_markdown(claims: list[dict[str, Any]]) -> list[str]:
    """The claims x budgets table: each cell a verdict, its reason in the experiment's own section."""
    if not claims:
        return []
    budgets = sorted({int(b) for c in claims for b in c["budgets"]})
    head = ["#", "the paper's claim", *(f"at {b / 1e6:g} M steps" for b in budgets)]
    lines = [
        "## The paper's claims at each budget",
        "",
        "Each claim judged at every training budget that ran its cells (the reasons, with their numbers, "
        "are in each experiment's section below); - : not run at that budget.",
        "",
        *table_head(head),
    ]
    for c in claims:
        cells = [f"**{c['budgets'][str(b)]['verdict']}**" if str(b) in c["budgets"] else "-" for b in budgets]
        lines.append(table_row([c["experiment"], c["claim"], *cells]))
    return [*lines, ""]


def verdicts_markdown(experiment: dict[str, Any]) -> list[str]:
    """The verdict table of one experiment (empty when it judges no claim)."""
    found = experiment.get("verdicts", [])
    if not found:
        return []
    lines = ["| # | the paper's claim | verdict | why |", "| --- | --- | --- | --- |"]
    lines += [f"| {v['experiment']} | {v['claim']} | **{v['verdict']}** | {v['reason']} |" for v in found]
    return [*lines, ""]
