"""The README's across-seed tables and docs/reproduction.md are what `vmap report` makes of the committed
results/, and every interval the README's summary quotes is one of them."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

from greedy_vs_sampled import read_rows  # noqa: E402
from readme_results import GREEDY, INTRO, TITLE, committed_results, greedy_appendix, source_names  # noqa: E402

from vmap_cli.report import README_BEGIN, README_END, build_report, method_of, summary_markdown, to_markdown  # noqa: E402

INTERVAL = re.compile(r"\d+\.\d \[\d+\.\d, \d+\.\d\]")


def test_the_readme_block_is_the_report_of_the_committed_results() -> None:
    text = (ROOT / "README.md").read_text()
    block = text.split(README_BEGIN, 1)[1].split(README_END, 1)[0].strip()
    expected = summary_markdown(build_report(committed_results()))
    assert expected, "no committed results under results/"
    assert block == expected, "README.md is out of date: run `make results-report`"


def without_figures(markdown: str) -> str:
    text = "\n".join(line for line in markdown.splitlines() if not line.startswith("!["))
    return re.sub(r"\n{3,}", "\n\n", text).strip()


def test_docs_reproduction_is_the_report_of_the_committed_results() -> None:
    report = build_report(committed_results())
    docs = ROOT / "docs"
    expected = to_markdown(report, {}, source_names(), TITLE, INTRO, greedy_appendix())
    assert without_figures((docs / "reproduction.md").read_text()) == without_figures(expected), (
        "docs/reproduction.md is out of date: run `make results-report`"
    )
    assert json.loads((docs / "reproduction.json").read_text()) == json.loads(json.dumps(report))


def test_the_greedy_replays_name_committed_runs_as_the_report_does() -> None:
    """results/greedy-vs-sampled carries each run's preset, method and ER: they must be its committed run's."""
    runs = {r.id: r for r in committed_results()}
    rows = read_rows(GREEDY)
    assert rows and {r["mode"] for r in rows} == {"sampled", "greedy"}
    for row in rows:
        run = runs[row["run_id"]]
        named = (row["preset"], row["method"], float(row["error_rate"]))
        assert named == (run.row["preset"], method_of(run), float(run.row["error_rate"])), row["run_id"]


def test_every_interval_the_readme_summary_quotes_is_a_committed_one() -> None:
    """The summary's prose is typed by hand: each "mean [low, high]" in it must come from the results."""
    readme = (ROOT / "README.md").read_text()
    summary = " ".join(readme.split("### Where the reproduction stands", 1)[1].split("### Across seeds", 1)[0].split())
    quoted = INTERVAL.findall(summary)
    assert len(quoted) >= 10
    generated = (ROOT / "docs" / "reproduction.md").read_text()
    unknown = [q for q in quoted if q not in generated]
    assert not unknown, f"intervals in the README's summary that no committed result gives: {unknown}"
