"""The report as Markdown: one table per figure table of `report.build_report`, plots linked beside.

Rates are shown in percent (the report's data holds fractions); `—` marks a group without episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

MISSING = "—"

Cell = Callable[[dict[str, Any]], str]  # one group's metrics -> a table cell


def _percent(value: float | None) -> str:
    return MISSING if value is None else f"{100.0 * value:.1f}"


def _metres(value: float | None) -> str:
    return MISSING if value is None else f"{value:.2f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table, the first column left-aligned and the others right-aligned."""
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def method_table(report: Mapping[str, Any]) -> str:
    """One row per method: episodes, error rows, SR, SPL, SoftSPL (percent), DTS (m), success distance."""
    header = ("method", "episodes", "errors", "SR", "SPL", "SoftSPL", "DTS (m)", "success dist. (m)")
    rows = []
    for method, groups in report["tables"]["overall"].items():
        f = groups["all"]
        rows.append([f"`{method}`", str(f["episodes"]), str(f["errors"]), _percent(f["sr"]), _percent(f["spl"]),
                     _percent(f["soft_spl"]), _metres(f["dts_m"]),
                     MISSING if f["success_distance_m"] is None else f"{f['success_distance_m']:g}"])
    return "\n".join(_table(header, rows))


def _group_table(figures: Mapping[str, Mapping[str, dict[str, Any]]], first: str,
                 columns: Sequence[tuple[str, Cell]]) -> list[str]:
    """Rows = groups, columns = each method × `columns` (a title and how to fill the cell)."""
    methods = list(figures)
    groups = list(figures[methods[0]]) if methods else []
    header = [first] + [f"{method} {title}".rstrip() for method in methods for title, _ in columns]
    rows = [[group] + [cell(figures[method][group]) for method in methods for _, cell in columns]
            for group in groups]
    return _table(header, rows)


_SR_SPL_N: list[tuple[str, Cell]] = [("SR", lambda f: _percent(f["sr"])), ("SPL", lambda f: _percent(f["spl"])),
                                    ("n", lambda f: str(f["episodes"]))]
_SR_N: list[tuple[str, Cell]] = [("SR", lambda f: _percent(f["sr"])), ("n", lambda f: str(f["episodes"]))]
_COUNT_SHARE: list[tuple[str, Cell]] = [
    ("", lambda f: f"{f['count']} ({_percent(f['share'])}%)" if f["share"] is not None else str(f["count"]))]


def _image(plots: Mapping[str, str], key: str, alt: str) -> list[str]:
    return [f"![{alt}]({plots[key]})", ""] if key in plots else []


def _runs_section(report: Mapping[str, Any]) -> list[str]:
    lines = ["## Runs", ""]
    lines += [f"- `{run['method']}`: `{run['run_dir']}` (agent `{run['agent']}`)" for run in report["runs"]]
    distances = {f["all"]["success_distance_m"] for f in report["tables"]["overall"].values()}
    if len(distances) > 1:
        lines += ["", "**The runs differ in success distance (or mix several): their figures are not comparable.**"]
    return [*lines, ""]


def render_markdown(report: Mapping[str, Any], plots: Mapping[str, str]) -> str:
    """The whole report; `plots` maps a table name to its PNG's path relative to the Markdown file."""
    tables = report["tables"]
    edges = ", ".join(f"{e:g}" for e in report["distance_bins_m"])
    sections: list[tuple[str, list[str], str, str]] = [
        ("Per category", _group_table(tables["category"], "category", _SR_SPL_N), "category", "SR per category"),
        ("Intra- vs inter-floor", _group_table(tables["floors"], "episodes", _SR_SPL_N), "floors",
         "SR intra- vs inter-floor"),
        (f"By start distance (geodesic, bins from {edges} m)", _group_table(tables["distance"], "distance", _SR_N),
         "distance", "SR by start distance"),
        ("Outcomes (count, share)", _group_table(tables["outcomes"], "outcome", _COUNT_SHARE), "outcomes",
         "Outcomes per method"),
    ]
    lines = ["# Run report", "", "SR, SPL, SoftSPL in percent; DTS in metres (mean of the finite distances: "
             "error rows have none). Error rows count as failures everywhere; `—`: no episodes.", ""]
    lines += _runs_section(report)
    lines += ["## Per method", "", method_table(report), "", *_image(plots, "overall", "SR and SPL per method")]
    for title, table, key, alt in sections:
        lines += [f"## {title}", "", *table, "", *_image(plots, key, alt)]
    return "\n".join(lines).rstrip() + "\n"
