"""One-off: results/greedy-vs-sampled/evaluations.csv, the old replay script's own table, as a results folder.

    python scripts/convert_greedy_vs_sampled.py

The replayed runs' folders are gone; their committed results (results/*/) give each replay's
row and config (:func:`vmap_cli.analysis.replay.replayed`, as `vmap eval --run` makes them).
The table kept a mean and a stderr per checkpoint and nothing else, so the episode count,
each robot's mean and the episode totals stay empty. Each row's preset, method and ER must be
its committed run's, and each step one the run logged.
"""

from __future__ import annotations

import csv
from pathlib import Path

from build_docs import committed_results

from vmap_cli.analysis.replay import replayed
from vmap_cli.analysis.report import method_of
from vmap_cli.store.results import read_results, write_results

FOLDER = Path(__file__).resolve().parent.parent / "results" / "greedy-vs-sampled"


def main() -> None:
    sources = {r.id: r for r in committed_results()}
    with open(FOLDER / "evaluations.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    played: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        source = sources[row["run_id"]]
        named = (source.row["preset"], method_of(source), float(source.row["error_rate"]))
        assert (row["preset"], row["method"], float(row["error_rate"])) == named, row
        assert int(row["step"]) in source.steps, row
        evaluation = {"step": int(row["step"]), "mean": float(row["mean"]), "stderr": float(row["stderr"])}
        evaluation |= {"episodes": None, "agent_means": [], "episode_rewards": []}
        played.setdefault((row["run_id"], row["mode"]), []).append(evaluation)
    results = [
        replayed(sources[run_id], sorted(evaluations, key=lambda e: e["step"]), greedy=mode == "greedy")
        for (run_id, mode), evaluations in played.items()
    ]
    (FOLDER / "evaluations.csv").unlink()
    write_results(FOLDER, results)
    back = {(r.row["replay_of"], r.config.run.eval_greedy): r for r in read_results(FOLDER)}
    for row in rows:  # every number as the table had it
        (e,) = [e for e in back[(row["run_id"], row["mode"] == "greedy")].evaluations if e["step"] == int(row["step"])]
        assert (e["mean"], e["stderr"]) == (float(row["mean"]), float(row["stderr"])), row
    print(f"{FOLDER}: {len(results)} replays of {len({r.row['replay_of'] for r in results})} runs, {len(rows)} rows")


if __name__ == "__main__":
    main()
