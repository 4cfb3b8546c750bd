"""A report as files: NAME.md, NAME.json and figures/, from the numbers of :mod:`.report` and the figures of
:mod:`.report_figures`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vmap_cli.analysis.report import build_report, experiments_of, to_markdown
from vmap_cli.analysis.report_figures import draw_figures
from vmap_cli.store.results import RunResult


def write_report(
    results: list[RunResult],
    out: Path,
    sources: list[str],
    name: str = "report",
    title: str = "vmap report",
    intro: str = "",
    appendix: str = "",
) -> dict[str, Any]:
    """NAME.md, NAME.json and figures/ under ``out`` (``intro``, ``appendix``: see to_markdown); returns the numbers."""
    report = build_report(results)
    out.mkdir(parents=True, exist_ok=True)
    figures = draw_figures(results, experiments_of(results), report, out / "figures")
    relative = {name: [str(Path(p).relative_to(out)) for p in paths] for name, paths in figures.items()}
    (out / f"{name}.md").write_text(to_markdown(report, relative, sources, title, intro, appendix) + "\n")
    (out / f"{name}.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    return report
