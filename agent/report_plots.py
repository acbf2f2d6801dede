"""The report's bar charts as PNGs, drawn with matplotlib's Agg canvas (no window, no pyplot state).

Each function reads the nested figures of `report.build_report`; rates are drawn in percent.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

PLOT_FILES = {
    "overall": "sr_spl_per_method.png",
    "category": "sr_per_category.png",
    "floors": "sr_intra_inter_floor.png",
    "distance": "sr_per_distance_bin.png",
    "outcomes": "outcomes_per_method.png",
}
OUTCOME_COLOURS = {"success": "tab:green", "stopped_away_from_goal": "tab:olive",
                   "step_budget_exhausted": "tab:orange", "agent_error": "tab:red"}
OTHER_COLOURS = ("tab:purple", "tab:brown", "tab:gray", "tab:pink", "tab:cyan", "tab:blue")
DPI = 100


def _percent(value: float | None) -> float:
    """A fraction as percent; NaN (no bar) where a group has no episodes."""
    return math.nan if value is None else 100.0 * value


def _save(figure: Figure, path: Path) -> Path:
    figure.tight_layout()
    FigureCanvasAgg(figure).print_png(str(path))
    return path


def grouped_bars(path: Path, groups: Sequence[str], series: Mapping[str, Sequence[float]], title: str,
                 ylabel: str = "percent") -> Path:
    """Side-by-side bars: one cluster per group, one bar per series (NaN: no bar, marked `n/a`)."""
    width_in = max(5.0, 1.0 + 0.45 * len(groups) * max(1, len(series)))
    figure = Figure(figsize=(min(width_in, 24.0), 4.2), dpi=DPI)
    axes = figure.add_subplot()
    bar_width = 0.8 / max(1, len(series))
    for k, (name, values) in enumerate(series.items()):
        xs = [i + (k - (len(series) - 1) / 2) * bar_width for i in range(len(groups))]
        bars = axes.bar(xs, [0.0 if math.isnan(v) else v for v in values], bar_width, label=name)
        axes.bar_label(bars, labels=["n/a" if math.isnan(v) else f"{v:.0f}" for v in values], fontsize=7)
    axes.set_xticks(range(len(groups)), groups, rotation=30 if len(groups) > 4 else 0,
                    ha="right" if len(groups) > 4 else "center")
    axes.set_ylim(0, 110)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.legend(fontsize=8)
    return _save(figure, path)


def stacked_shares(path: Path, methods: Sequence[str], shares: Mapping[str, Sequence[float]], title: str) -> Path:
    """One horizontal bar per method, split into the outcomes' shares (percent)."""
    figure = Figure(figsize=(8.0, 1.6 + 0.5 * len(methods)), dpi=DPI)
    axes = figure.add_subplot()
    left = [0.0] * len(methods)
    others = iter(OTHER_COLOURS * (1 + len(shares) // len(OTHER_COLOURS)))
    for name, values in shares.items():
        colour = OUTCOME_COLOURS.get(name) or next(others)
        axes.barh(list(methods), list(values), left=left, label=name, color=colour)
        left = [a + b for a, b in zip(left, values, strict=True)]
    axes.set_xlim(0, 100)
    axes.invert_yaxis()  # the first method on top, as in the tables
    axes.set_xlabel("share of episodes (percent)")
    axes.set_title(title)
    axes.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(figure, path)


def _metric_series(figures: Mapping[str, Mapping[str, dict[str, Any]]], metric: str) -> dict[str, list[float]]:
    """method -> the metric (percent) in each group, in the groups' order."""
    return {method: [_percent(f[metric]) for f in groups.values()] for method, groups in figures.items()}


def write_plots(report: Mapping[str, Any], out_dir: Path) -> dict[str, Path]:
    """Every plot of the report into `out_dir`; table name -> PNG path."""
    tables = report["tables"]
    methods = list(tables["overall"])
    paths: dict[str, Path] = {}

    def groups_of(table: str) -> list[str]:
        return list(tables[table][methods[0]]) if methods else []

    overall = {"SR": [_percent(tables["overall"][m]["all"]["sr"]) for m in methods],
               "SPL": [_percent(tables["overall"][m]["all"]["spl"]) for m in methods]}
    paths["overall"] = grouped_bars(out_dir / PLOT_FILES["overall"], methods, overall, "SR and SPL per method")
    for table, title in (("category", "SR per object category"), ("floors", "SR intra- vs inter-floor"),
                         ("distance", "SR by geodesic start distance")):
        paths[table] = grouped_bars(out_dir / PLOT_FILES[table], groups_of(table),
                                    _metric_series(tables[table], "sr"), title)
    outcomes = groups_of("outcomes")
    shares = {o: [_percent(tables["outcomes"][m][o]["share"]) for m in methods] for o in outcomes
              if any(tables["outcomes"][m][o]["count"] for m in methods)}  # outcomes nobody had: no legend entry
    paths["outcomes"] = stacked_shares(out_dir / PLOT_FILES["outcomes"], methods,
                                       {o: [0.0 if math.isnan(v) else v for v in vs] for o, vs in shares.items()},
                                       "Outcomes per method")
    return paths


def lines(path: Path, xs: Sequence[float], series: Mapping[str, Sequence[float | None]], title: str,
          xlabel: str, ylabel: str = "percent") -> Path:
    """One line with markers per series over `xs` (rates in percent; None: no point)."""
    figure = Figure(figsize=(6.0, 4.0), dpi=DPI)
    axes = figure.add_subplot()
    for name, values in series.items():
        axes.plot(list(xs), [_percent(v) for v in values], marker="o", label=name)
    axes.set_xticks(list(xs))
    axes.set_ylim(-5, 105)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    return _save(figure, path)
