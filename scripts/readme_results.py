"""Regenerate docs/reproduction.md (+ .json, docs/figures/) and the README's across-seed tables from results/.

    python scripts/readme_results.py      (make results-report)

tests/test_readme_results.py fails when the README's block and the committed results disagree.
"""

from __future__ import annotations

from pathlib import Path

from vmap_cli.report import splice_readme, write_report
from vmap_cli.results import read_results

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(p.parent for p in (ROOT / "results").glob("*/runs.csv"))


def committed_results() -> list:
    results = {}
    for folder in SOURCES:
        for r in read_results(folder):
            results.setdefault(r.id, r)
    return list(results.values())


def main() -> None:
    results = committed_results()
    sources = [str(p.relative_to(ROOT)) for p in SOURCES]
    title = "Reproducing VMA3C: the committed results, judged against the paper's claims"
    report = write_report(results, ROOT / "docs", sources, name="reproduction", title=title)
    readme = ROOT / "README.md"
    readme.write_text(splice_readme(readme.read_text(), report))
    print(f"docs/reproduction.md and README.md: {report['runs']} runs from {', '.join(sources)}")


if __name__ == "__main__":
    main()
