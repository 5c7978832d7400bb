"""``results/index.md``: one page linking every report, with its headline figures.

:func:`write_index` looks for the reports under a results folder - every folder holding a
``report.md``, and every folder a study's summary names - and writes one section per
report: a link to its document and a few figures read from the files the study wrote, never
typed in.

The index knows no study's files: each study describes its own report as a
:class:`ReportSummary` (the folder it writes, the document to link, a function giving the
headline lines from its own ``report.json``), and the caller passes them in
(``wievle all``: ``wievle_ocp.studies.main_job.INDEX_SUMMARIES``), so the harness imports no
study. A report no summary claims gets one line: what its ``report.json`` holds at the top
level. The index names the toolkit's version that wrote it (:mod:`wievle_ocp.provenance`).

A missing or malformed file costs its section one line saying so; it never stops the index.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.progress import format_duration
from wievle_ocp.provenance import VERSION_KEY, version_line


@dataclass(frozen=True)
class ReportSummary:
    """How one study's report appears in the index.

    Attributes
    ----------
    folder : str
        The name of the folder the study writes (``"control"``).
    headlines : callable
        ``headlines(folder) -> list of str``: the section's markdown lines, read from the
        files in ``folder``. A missing file (``FileNotFoundError``) or malformed content
        (``ValueError``, ``KeyError``, ``TypeError``, ``AttributeError``, ``IndexError``)
        makes the section say so instead.
    variants : bool
        Also claim the folders ``FOLDER-*`` (one per vehicle preset: ``control-physical``).
    document : str
        The file the section links to and takes its title from.
    """

    folder: str
    headlines: Callable[[Path], list[str]]
    variants: bool = False
    document: str = "report.md"

    def claims(self, folder: Path) -> bool:
        """Whether ``folder`` (by its name) holds this study's report."""
        name = folder.name
        return name == self.folder or (self.variants and name.startswith(f"{self.folder}-"))


def write_index(results_dir: Path, summaries: Sequence[ReportSummary] = (),
                wall_time_s: float | None = None) -> Path:
    """Write ``results_dir/index.md`` (atomically) and return its path.

    Parameters
    ----------
    results_dir : Path
        The folder the reports were written to (``results`` for ``wievle all``).
    summaries : sequence of ReportSummary
        The studies' descriptions of their reports; their sections come in this order,
        the reports none of them claims after them.
    wall_time_s : float, optional
        Total wall time of the job that wrote them [s]; a line of the index when given.

    Returns
    -------
    Path
    """
    results_dir = Path(results_dir)
    lines = ["# Results", "",
             f"Every report under `{results_dir.name or results_dir}/`; the figures are read "
             "from each report's `report.json` (the scenarios' `metrics.json`) when this "
             f"index was written, by {version_line()}.", ""]
    if wall_time_s is not None:
        lines += [f"Total wall time: {format_duration(wall_time_s)} ({wall_time_s:.0f} s).", ""]
    found = _report_folders(results_dir, summaries)
    if not found:
        lines += ["No reports found.", ""]
    for folder, summary in found:
        lines += _section(results_dir, folder, summary)
    return atomic_write_text(results_dir / "index.md", "\n".join(lines))


def _claimant(folder: Path, summaries: Sequence[ReportSummary]) -> int | None:
    """Index of the first summary that claims ``folder``; None if none does."""
    return next((i for i, s in enumerate(summaries) if s.claims(folder)), None)


def _report_folders(root: Path, summaries: Sequence[ReportSummary]
                    ) -> list[tuple[Path, ReportSummary | None]]:
    """Folders below ``root`` holding a report.md, and the top-level folders a summary
    claims (with or without their document); each with the summary that claims it, in the
    order of ``summaries`` and then by path."""
    folders = {path.parent for path in root.rglob("report.md") if path.parent != root}
    if root.is_dir():
        folders |= {child for child in root.iterdir()
                    if child.is_dir() and _claimant(child, summaries) is not None}
    unclaimed = len(summaries)
    keyed = []
    for folder in folders:
        i = _claimant(folder, summaries)
        keyed.append((unclaimed if i is None else i, folder.relative_to(root).as_posix(),
                      folder))
    return [(f, summaries[i] if i < unclaimed else None) for i, _, f in sorted(keyed)]


def _title(doc: Path) -> str | None:
    """The first ``# `` heading of a markdown file, if it has one and can be read."""
    try:
        text = doc.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    return next((line[2:].strip() for line in text.splitlines() if line.startswith("# ")),
                None)


def _section(root: Path, folder: Path, summary: ReportSummary | None) -> list[str]:
    rel = folder.relative_to(root).as_posix()
    doc = folder / (summary.document if summary is not None else "report.md")
    title = _title(doc)
    lines = [f"## {rel}" + (f": {title}" if title else ""), ""]
    lines.append(f"[{rel}/{doc.name}]({rel}/{doc.name})" if doc.is_file()
                 else f"No `{rel}/{doc.name}`.")
    lines.append("")
    try:
        body = (summary.headlines if summary is not None else _top_level_entries)(folder)
    except FileNotFoundError as exc:
        missing = Path(exc.filename).relative_to(root).as_posix()
        body = [f"No headline figures: `{missing}` is missing."]
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as exc:
        detail = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        body = [f"No headline figures: the files of `{rel}/` are malformed ({detail})."]
    return lines + body + [""]


def _top_level_entries(folder: Path) -> list[str]:
    """The line of a report no summary claims: the top-level entries of its report.json
    (the ``"version"`` field aside)."""
    data = load_json(folder / "report.json")
    keys = [str(k) for k in data if k != VERSION_KEY]
    return [f"- report.json: {len(keys)} top-level entries ({', '.join(keys)})."]


# --------------------------------------------------------------------------- for summaries

def load_json(path: Path) -> Any:
    """Parse a JSON file; a syntax error names the file (ValueError)."""
    with path.open(encoding="utf-8") as handle:
        try:
            return json.load(handle)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path.name} is not valid JSON ({exc})") from exc


def prose_number(v: float) -> str:
    """A figure for prose: 3 significant digits, thousands whole (1,051)."""
    return f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.3g}"


def percent(fraction: float) -> str:
    """A fraction as a whole percentage (0.97 -> "97 %")."""
    return f"{100 * fraction:.0f} %"
