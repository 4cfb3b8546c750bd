"""The README's across-seed tables are what `vmap report` makes of the committed results/."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

from readme_results import committed_results  # noqa: E402

from vmap_cli.report import README_BEGIN, README_END, build_report, summary_markdown  # noqa: E402


def test_the_readme_block_is_the_report_of_the_committed_results() -> None:
    text = (ROOT / "README.md").read_text()
    block = text.split(README_BEGIN, 1)[1].split(README_END, 1)[0].strip()
    expected = summary_markdown(build_report(committed_results()))
    assert expected, "no committed results under results/"
    assert block == expected, "README.md is out of date: run `make results-report`"
