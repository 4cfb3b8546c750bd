"""docs/reproduction.md is what `vmap report` makes of the committed results/, and every interval the
README and docs/findings.md quote is one of its numbers."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from build_docs import GREEDY, INTRO, TITLE, committed_results, greedy_appendix, source_names  # noqa: E402
from greedy_vs_sampled import read_rows  # noqa: E402

from vmap_cli.analysis.report import build_report, method_of, to_markdown  # noqa: E402

INTERVAL = re.compile(r"\d+\.\d \[\d+\.\d, \d+\.\d\]")


def without_figures(markdown: str) -> str:
    text = "\n".join(line for line in markdown.splitlines() if not line.startswith("!["))
    return re.sub(r"\n{3,}", "\n\n", text).strip()


@pytest.mark.slow  # builds the report of all 153 committed runs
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


@pytest.mark.parametrize("page", ["README.md", "docs/findings.md"])
def test_every_interval_a_page_quotes_is_a_committed_one(page: str) -> None:
    """Prose is typed by hand: each "mean [low, high]" in it must come from the committed results."""
    text = " ".join((ROOT / page).read_text().split())
    quoted = INTERVAL.findall(text)
    assert len(quoted) >= 8
    generated = (ROOT / "docs" / "reproduction.md").read_text()
    unknown = [q for q in quoted if q not in generated]
    assert not unknown, f"intervals in {page} that no committed result gives: {unknown}"
