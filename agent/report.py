"""Reports comparing batch runs: figures per method, tables, plots (`aerr-nav report`).

A run folder is what `agent/batch.py` writes (`episodes.jsonl`, `config.yaml`); each run is
one method, named by its config's `agent`. `build_report` computes every figure from the
episode rows with `datasets.metrics.summarize` into one nested mapping,
`tables[table][method][group][metric]`; `write_report` renders it as Markdown (with the
plots), a tidy CSV and JSON. Rates are fractions in [0, 1] in the CSV and JSON, percent in
the Markdown and the plots; distances are metres.
"""

from __future__ import annotations

import bisect
import csv
import itertools
import json
import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from aerrnav.agent.batch import RESULTS_FILE, read_results
from aerrnav.agent.report_markdown import render_markdown
from aerrnav.datasets.metrics import EpisodeResult, summarize

log = logging.getLogger(__name__)

CONFIG_FILE = "config.yaml"
REPORT_DIR = "report"
MARKDOWN_FILE = "report.md"
CSV_FILE = "report.csv"
JSON_FILE = "report.json"
CSV_COLUMNS = ("method", "table", "group", "metric", "value")
DEFAULT_DISTANCE_EDGES_M = (0.0, 3.0, 6.0, 10.0, 15.0)

FLOOR_GROUPS = {False: "intra_floor", True: "inter_floor", None: "unknown"}
# Outcomes every taxonomy lists, even at count 0; other failure modes and `error:<reason>` follow.
OUTCOMES = ("success", "stopped_away_from_goal", "step_budget_exhausted", "agent_error")
ERROR_PREFIX = "error:"
UNKNOWN_DISTANCE = "unknown"  # a start distance that is not finite (no path to the goal)

Figures = dict[str, dict[str, Any]]  # group -> metric -> value


class ReportInputError(ValueError):
    """A run folder the report cannot use (missing, without results, given twice) or a bad option."""


@dataclass(frozen=True)
class Run:
    """One run folder's finished episodes, under the method name the report gives it."""

    method: str
    run_dir: Path
    agent: str
    results: tuple[EpisodeResult, ...]


# --- reading run folders -------------------------------------------------------------------


def read_agent_name(run_dir: Path) -> str:
    """The `agent` of the run's config.yaml; the folder's name where the config is missing or unusable."""
    path = run_dir / CONFIG_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        reason = " ".join(str(err).split())  # a YAML error's message spans lines
        log.warning("%s: unreadable (%s); the method is named after the folder", path, reason)
        return run_dir.name
    agent = data.get("agent") if isinstance(data, dict) else None
    if not isinstance(agent, str) or not agent.strip():
        log.warning("%s: no `agent` name; the method is named after the folder", path)
        return run_dir.name
    return agent.strip()


def read_run_results(run_dir: Path) -> tuple[EpisodeResult, ...]:
    """The run's episode rows (the last row of an episode id wins, as in the batch summary); raises
    ReportInputError naming the path when the folder, its results file or its rows are missing."""
    if not run_dir.is_dir():
        raise ReportInputError(f"{run_dir}: no such run folder (missing, or not a folder)")
    path = run_dir / RESULTS_FILE
    if not path.is_file():
        raise ReportInputError(f"{path}: missing (not a folder written by `aerr-nav run`?)")
    try:
        rows = read_results(path)
    except ValueError as err:  # a JSON line without the fields of an EpisodeResult
        raise ReportInputError(f"{path}: {err}") from err
    if not rows:
        raise ReportInputError(f"{path}: no finished episodes")
    by_id = {row.episode_id: row for row in rows}
    if len(by_id) < len(rows):
        log.warning("%s: %d repeated episode ids; the last row of each counts", path, len(rows) - len(by_id))
    return tuple(by_id.values())


def unique_method_names(agents: Sequence[str], run_dirs: Sequence[Path]) -> list[str]:
    """The agent names, with `(folder name)` added where two runs share one, `(path)` if that still ties."""
    def qualified(names: list[str], suffix: Callable[[Path], str]) -> list[str]:
        counts = {name: names.count(name) for name in names}
        return [name if counts[name] == 1 else f"{agent} ({suffix(run_dir)})"
                for name, agent, run_dir in zip(names, agents, run_dirs, strict=True)]

    return qualified(qualified(list(agents), lambda d: d.name), str)


def load_runs(run_dirs: Sequence[Path]) -> list[Run]:
    """Every run folder's rows and method name, in the order given; a folder given twice raises."""
    if not run_dirs:
        raise ReportInputError("no run folders given")
    resolved = [d.resolve() for d in run_dirs]
    repeated = sorted({str(d) for d in run_dirs if resolved.count(d.resolve()) > 1})
    if repeated:
        raise ReportInputError(f"run folder given more than once: {', '.join(repeated)}")
    results = [read_run_results(d) for d in run_dirs]
    agents = [read_agent_name(d) for d in run_dirs]
    names = unique_method_names(agents, run_dirs)
    return [Run(name, d, agent, rows) for name, d, agent, rows in zip(names, run_dirs, agents, results, strict=True)]


# --- groups ----------------------------------------------------------------------------------


def parse_distance_edges(text: str) -> tuple[float, ...]:
    """`--distance-bins` "0,3,6,10,15" -> the bins' lower edges in metres (non-negative, increasing)."""
    try:
        edges = tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as err:
        raise ReportInputError(f"--distance-bins: expected comma-separated metres, got {text!r}") from err
    increasing = all(a < b for a, b in itertools.pairwise(edges))
    if not edges or not increasing or any(not math.isfinite(e) or e < 0 for e in edges):
        raise ReportInputError(f"--distance-bins: expected increasing non-negative metres, got {text!r}")
    return edges


def distance_bin_labels(edges_m: Sequence[float]) -> list[str]:
    """`0-3 m`, `3-6 m`, …, `15+ m` for the lower edges (each bin holds [lower, next lower))."""
    uppers = [f"{hi:g}" for hi in edges_m[1:]]
    return [f"{lo:g}-{hi} m" for lo, hi in zip(edges_m, uppers, strict=False)] + [f"{edges_m[-1]:g}+ m"]


def distance_bin(distance_m: float, edges_m: Sequence[float]) -> str:
    """The bin label of a start distance; `<lowest m` below the first edge, `unknown` if not finite."""
    if not math.isfinite(distance_m):
        return UNKNOWN_DISTANCE
    index = bisect.bisect_right(edges_m, distance_m) - 1
    return f"<{edges_m[0]:g} m" if index < 0 else distance_bin_labels(edges_m)[index]


def outcome(result: EpisodeResult) -> str:
    """One label per row: success, its failure mode, or `error:<reason>` for an error row."""
    if result.error is not None:
        return ERROR_PREFIX + result.error
    if result.success:
        return "success"
    return result.failure or "unlabelled_failure"


def _present(labels: Iterable[str], order: Sequence[str]) -> list[str]:
    """`order`, then the other labels seen, sorted (error reasons last)."""
    extra = set(labels) - set(order)
    return [*order, *sorted(extra, key=lambda label: (label.startswith(ERROR_PREFIX), label))]


# --- figures ---------------------------------------------------------------------------------


def overall_figures(results: Sequence[EpisodeResult]) -> Figures:
    """The headline block: episodes, error rows, SR, SPL, SoftSPL, DTS (finite only), success distance."""
    summary = summarize(results)
    keys = ("episodes", "sr", "spl", "soft_spl", "dts_m", "mean_steps", "success_distance_m")
    return {"all": {key: summary[key] for key in keys} | {"errors": sum(summary["errors"].values())}}


def split_figures(results: Sequence[EpisodeResult], key: Callable[[EpisodeResult], str],
                  groups: Sequence[str]) -> Figures:
    """Episodes, SR and SPL of the rows in each group (`key` gives a row's group); None in an empty one."""
    figures: Figures = {}
    for group in groups:
        summary = summarize([r for r in results if key(r) == group])
        figures[group] = {"episodes": summary["episodes"], "sr": summary["sr"], "spl": summary["spl"]}
    return figures


def outcome_figures(results: Sequence[EpisodeResult], groups: Sequence[str]) -> Figures:
    """Count and share of every outcome (they add up to all the rows)."""
    labels = [outcome(r) for r in results]
    return {g: {"count": labels.count(g), "share": labels.count(g) / len(labels) if labels else None}
            for g in groups}


def build_report(runs: Sequence[Run], distance_edges_m: Sequence[float] = DEFAULT_DISTANCE_EDGES_M) -> dict[str, Any]:
    """Every figure of the report: `runs` (method, folder, agent), the bins, `tables[table][method][group][metric]`."""
    rows = [r for run in runs for r in run.results]
    bins = distance_bin_labels(distance_edges_m)
    seen_bins = {distance_bin(r.geodesic_distance_m, distance_edges_m) for r in rows}
    below = [label for label in seen_bins if label.startswith("<")]
    groups: dict[str, tuple[Callable[[EpisodeResult], str], list[str]]] = {
        "category": (lambda r: r.object_category, sorted({r.object_category for r in rows})),
        "floors": (lambda r: FLOOR_GROUPS[r.inter_floor],
                   _present((FLOOR_GROUPS[r.inter_floor] for r in rows), list(FLOOR_GROUPS.values())[:2])),
        "distance": (lambda r: distance_bin(r.geodesic_distance_m, distance_edges_m),
                     [*below, *bins] + ([UNKNOWN_DISTANCE] if UNKNOWN_DISTANCE in seen_bins else [])),
    }
    outcomes = _present((outcome(r) for r in rows), OUTCOMES)
    tables: dict[str, dict[str, Figures]] = {name: {} for name in ("overall", *groups, "outcomes")}
    for run in runs:
        tables["overall"][run.method] = overall_figures(run.results)
        for name, (key, names) in groups.items():
            tables[name][run.method] = split_figures(run.results, key, names)
        tables["outcomes"][run.method] = outcome_figures(run.results, outcomes)
    return {
        "units": {"rates": "fraction in [0, 1]", "distances": "m"},
        "runs": [{"method": run.method, "run_dir": str(run.run_dir), "agent": run.agent} for run in runs],
        "distance_bins_m": list(distance_edges_m),
        "tables": tables,
    }


# --- output ----------------------------------------------------------------------------------


def tidy_rows(report: dict[str, Any]) -> list[tuple[str, str, str, str, Any]]:
    """The report's figures as (method, table, group, metric, value) rows, in table order."""
    return [(method, table, group, metric, value)
            for table, methods in report["tables"].items()
            for method, groups in methods.items()
            for group, metrics in groups.items()
            for metric, value in metrics.items()]


def write_csv(report: dict[str, Any], path: Path) -> None:
    """The tidy table; an empty value where a figure has no episodes."""
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        writer.writerows([*row[:4], "" if row[4] is None else row[4]] for row in tidy_rows(report))


def write_report(report: dict[str, Any], out_dir: Path) -> Path:
    """Write a built report as report.md, report.csv, report.json and the plots into `out_dir`;
    returns report.md's path."""
    from aerrnav.agent.report_plots import write_plots

    out_dir.mkdir(parents=True, exist_ok=True)
    plots = write_plots(report, out_dir)
    markdown_path = out_dir / MARKDOWN_FILE
    markdown_path.write_text(render_markdown(report, {k: p.name for k, p in plots.items()}), encoding="utf-8")
    write_csv(report, out_dir / CSV_FILE)
    text = json.dumps(report, indent=1, ensure_ascii=False, allow_nan=False)
    (out_dir / JSON_FILE).write_text(text + "\n", encoding="utf-8")
    log.info("report of %d runs in %s", len(report["runs"]), out_dir)
    return markdown_path
