"""docs/reproduction.md is what `vmap report` makes of the committed results/, and every interval the
README and docs/findings.md quote is one of its numbers."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from build_docs import GREEDY, INTRO, TITLE, committed_results, greedy_appendix, source_names  # noqa: E402

from vmap_cli.analysis.report import build_report, method_of, to_markdown  # noqa: E402
from vmap_cli.store.results import read_results  # noqa: E402

INTERVAL = re.compile(r"[+-]?\d+\.\d \[[+-]?\d+\.\d, [+-]?\d+\.\d\]")
"""A mean and its bracket, signed or not: a level (``99.3 [99.0, 99.6]``) or a difference (``+5.9 [-3.4, +15.1]``)."""


def without_figures(markdown: str) -> str:
    text = "\n".join(line for line in markdown.splitlines() if not line.startswith("!["))
    return re.sub(r"\n{3,}", "\n\n", text).strip()


@pytest.mark.slow  # builds the report of every committed run
def test_docs_reproduction_is_the_report_of_the_committed_results() -> None:
    report = build_report(committed_results())
    docs = ROOT / "docs"
    expected = to_markdown(report, {}, source_names(), TITLE, INTRO, greedy_appendix())
    assert without_figures((docs / "reproduction.md").read_text()) == without_figures(expected), (
        "docs/reproduction.md is out of date: run `make results-report`"
    )
    assert json.loads((docs / "reproduction.json").read_text()) == json.loads(json.dumps(report))


def test_the_greedy_replays_are_of_committed_runs_and_the_sampled_ones_what_they_logged() -> None:
    """results/greedy-vs-sampled holds each replayed run's config but its eval_greedy, at steps the run logged;
    a sampled replay's every mean and stderr is the run's, as docs/reproduction.md says."""
    runs = {r.id: r for r in committed_results()}
    replays = read_results(GREEDY)
    assert {(r.row["replay_of"], r.config.run.eval_greedy) for r in replays} == {
        (source, greedy) for source in {r.row["replay_of"] for r in replays} for greedy in (False, True)
    }
    for replay in replays:
        run = runs[replay.row["replay_of"]]
        greedy = replay.config.run.eval_greedy
        played = dataclasses.replace(run.config.run, eval_greedy=greedy)
        assert replay.config == dataclasses.replace(run.config, run=played), replay.id
        assert method_of(replay) == method_of(run) + (" (greedy)" if greedy else ""), replay.id
        assert replay.steps == run.steps[-5:], replay.id
        if not greedy:
            logged = [(e["mean"], e["stderr"]) for e in run.evaluations[-5:]]
            assert [(e["mean"], e["stderr"]) for e in replay.evaluations] == logged, replay.id


@pytest.mark.parametrize("page", ["README.md", "docs/findings.md"])
def test_every_interval_a_page_quotes_is_a_committed_one(page: str) -> None:
    """Prose is typed by hand: each "mean [low, high]" in it, a level or a signed difference, must come from the
    committed results."""
    text = " ".join((ROOT / page).read_text().split())
    quoted = INTERVAL.findall(text)
    assert len(quoted) >= 8
    generated = (ROOT / "docs" / "reproduction.md").read_text()
    unknown = [q for q in quoted if q not in generated]
    assert not unknown, f"intervals in {page} that no committed result gives: {unknown}"
