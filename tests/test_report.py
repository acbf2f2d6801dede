"""`aerr-nav report`: figures per method from hand-made run folders, the output files, bad input."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from aerrnav.agent.cli import app
from aerrnav.agent.report import (
    CSV_COLUMNS,
    CSV_FILE,
    JSON_FILE,
    MARKDOWN_FILE,
    REPORT_DIR,
    ReportInputError,
    build_report,
    distance_bin,
    load_runs,
    parse_distance_edges,
    tidy_rows,
    unique_method_names,
)
from aerrnav.agent.report_plots import PLOT_FILES
from aerrnav.datasets.metrics import EpisodeResult
from PIL import Image
from typer.testing import CliRunner

EDGES_M = (0.0, 3.0, 6.0, 10.0, 15.0)


def _row(episode_id: str, category: str, inter_floor: bool | None, geodesic_m: float, success: bool = False,
         spl: float = 0.0, dts_m: float = 1.0, failure: str | None = None) -> EpisodeResult:
    return EpisodeResult(episode_id, "house.ply", category, success, spl, spl, dts_m, 5.0, 40, 1, inter_floor,
                         geodesic_m, 0.1, success or failure == "stopped_away_from_goal", failure)


def _error(episode_id: str, category: str, reason: str, geodesic_m: float) -> EpisodeResult:
    return EpisodeResult.error_row(episode_id, "house.ply", category, reason, geodesic_m, 0.1)


def _write_run(run_dir: Path, config_text: str | None, rows: list[EpisodeResult]) -> Path:
    """A run folder as `run_batch` writes it (non-finite floats as JSON null)."""
    run_dir.mkdir(parents=True)
    if config_text is not None:
        (run_dir / "config.yaml").write_text(config_text)
    lines = [json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v
                         for k, v in row.to_dict().items()}) for row in rows]
    (run_dir / "episodes.jsonl").write_text("".join(line + "\n" for line in lines))
    return run_dir


RUN_A = [  # aerr: SR 2/5, SPL (0.8 + 0.5) / 5, DTS over the 4 finite distances
    _row("a1", "chair", False, 2.0, success=True, spl=0.8, dts_m=0.05),
    _row("a2", "chair", True, 4.0, dts_m=2.0, failure="stopped_away_from_goal"),
    _row("a3", "bed", True, 7.0, success=True, spl=0.5, dts_m=0.0),
    _row("a4", "bed", False, 20.0, dts_m=5.0, failure="step_budget_exhausted"),
    _error("a5", "toilet", "scene_missing", 12.0),
]
RUN_B = [  # corrupt config: named after its folder; SR 2/4, SPL (1.0 + 0.6) / 4
    _row("b1", "chair", False, 1.0, success=True, spl=1.0, dts_m=0.0),
    _row("b2", "chair", False, 1.5, failure="agent_error"),
    _error("b3", "sofa", "unreachable_start", math.inf),
    _row("b4", "sofa", True, 3.0, success=True, spl=0.6, dts_m=0.05),
]


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("runs")
    return [_write_run(root / "run_aerr", "agent: aerr\nseed: 0\n", RUN_A), _write_run(root / "run_b", "{{{", RUN_B)]


@pytest.fixture(scope="module")
def report(run_dirs: list[Path]) -> dict:
    return build_report(load_runs(run_dirs), EDGES_M)


@pytest.fixture(scope="module")
def written(run_dirs: list[Path], tmp_path_factory: pytest.TempPathFactory):
    """The report folder `aerr-nav report RUN_A RUN_B --out …` writes, and the command's result."""
    out = tmp_path_factory.mktemp("report")
    return out, CliRunner().invoke(app, ["report", *map(str, run_dirs), "--out", str(out)])


def _metric(report: dict, table: str, method: str, group: str, metric: str):
    return report["tables"][table][method][group][metric]


def test_methods_are_named_by_config_agent_or_folder(report: dict) -> None:
    assert [run["method"] for run in report["runs"]] == ["aerr", "run_b"]
    assert unique_method_names(["oracle", "oracle", "aerr"], [Path("x/r1"), Path("y/r2"), Path("z/r3")]) == \
        ["oracle (r1)", "oracle (r2)", "aerr"]
    assert unique_method_names(["oracle", "oracle"], [Path("x/r"), Path("y/r")]) == ["oracle (x/r)", "oracle (y/r)"]


def test_overall_figures_count_error_rows_as_failures(report: dict) -> None:
    a = report["tables"]["overall"]["aerr"]["all"]
    assert (a["episodes"], a["errors"], a["success_distance_m"]) == (5, 1, 0.1)
    assert a["sr"] == pytest.approx(0.4) and a["spl"] == pytest.approx(0.26)
    assert a["soft_spl"] == pytest.approx(0.26) and a["dts_m"] == pytest.approx(7.05 / 4)
    b = report["tables"]["overall"]["run_b"]["all"]
    assert (b["episodes"], b["errors"]) == (4, 1)
    assert b["sr"] == pytest.approx(0.5) and b["spl"] == pytest.approx(0.4) and b["dts_m"] == pytest.approx(1.05 / 3)


@pytest.mark.parametrize(("table", "method", "group", "episodes", "sr"), [
    ("category", "aerr", "bed", 2, 0.5), ("category", "aerr", "chair", 2, 0.5), ("category", "aerr", "toilet", 1, 0.0),
    ("category", "aerr", "sofa", 0, None), ("category", "run_b", "chair", 2, 0.5), ("category", "run_b", "sofa", 2, 0.5),
    ("category", "run_b", "bed", 0, None),
    ("floors", "aerr", "intra_floor", 2, 0.5), ("floors", "aerr", "inter_floor", 2, 0.5),
    ("floors", "aerr", "unknown", 1, 0.0), ("floors", "run_b", "intra_floor", 2, 0.5),
    ("floors", "run_b", "inter_floor", 1, 1.0), ("floors", "run_b", "unknown", 1, 0.0),
    ("distance", "aerr", "0-3 m", 1, 1.0), ("distance", "aerr", "3-6 m", 1, 0.0), ("distance", "aerr", "6-10 m", 1, 1.0),
    ("distance", "aerr", "10-15 m", 1, 0.0), ("distance", "aerr", "15+ m", 1, 0.0), ("distance", "aerr", "unknown", 0, None),
    ("distance", "run_b", "0-3 m", 2, 0.5), ("distance", "run_b", "3-6 m", 1, 1.0), ("distance", "run_b", "15+ m", 0, None),
    ("distance", "run_b", "unknown", 1, 0.0),
])  # fmt: skip
def test_split_figures(report: dict, table: str, method: str, group: str, episodes: int, sr: float | None) -> None:
    assert _metric(report, table, method, group, "episodes") == episodes
    assert _metric(report, table, method, group, "sr") == (None if sr is None else pytest.approx(sr))


def test_groups_are_listed_in_order(report: dict) -> None:
    tables = report["tables"]
    assert list(tables["category"]["run_b"]) == ["bed", "chair", "sofa", "toilet"]
    assert list(tables["floors"]["aerr"]) == ["intra_floor", "inter_floor", "unknown"]
    assert list(tables["distance"]["aerr"]) == ["0-3 m", "3-6 m", "6-10 m", "10-15 m", "15+ m", "unknown"]
    assert _metric(report, "category", "aerr", "bed", "spl") == pytest.approx(0.25)


def test_outcome_taxonomy_counts_every_row_once(report: dict) -> None:
    counts = {m: {g: f["count"] for g, f in groups.items()} for m, groups in report["tables"]["outcomes"].items()}
    assert counts["aerr"] == {"success": 2, "stopped_away_from_goal": 1, "step_budget_exhausted": 1, "agent_error": 0,
                              "error:scene_missing": 1, "error:unreachable_start": 0}
    assert counts["run_b"] == {"success": 2, "stopped_away_from_goal": 0, "step_budget_exhausted": 0,
                               "agent_error": 1, "error:scene_missing": 0, "error:unreachable_start": 1}
    assert _metric(report, "outcomes", "aerr", "success", "share") == pytest.approx(0.4)
    assert _metric(report, "outcomes", "run_b", "agent_error", "share") == pytest.approx(0.25)


def test_distance_bins_parse_and_place() -> None:
    assert parse_distance_edges("0, 3,6,10,15") == EDGES_M
    assert distance_bin(3.0, EDGES_M) == "3-6 m" and distance_bin(2.999, EDGES_M) == "0-3 m"
    assert distance_bin(99.0, EDGES_M) == "15+ m" and distance_bin(math.nan, EDGES_M) == "unknown"
    assert distance_bin(1.0, (2.0, 5.0)) == "<2 m"
    for bad in ("", "3,1", "0,0", "-1,2", "a,b", "0,inf"):
        with pytest.raises(ReportInputError, match="--distance-bins"):
            parse_distance_edges(bad)


def test_outputs_are_written_and_read_back(report: dict, written) -> None:
    out, result = written
    assert result.exit_code == 0, result.output
    assert str(out / MARKDOWN_FILE) in result.output and "| `run_b` | 4 | 1 | 50.0 | 40.0 |" in result.output
    markdown = (out / MARKDOWN_FILE).read_text(encoding="utf-8")
    for name in PLOT_FILES.values():
        assert f"]({name})" in markdown
        with Image.open(out / name) as image:
            assert image.format == "PNG" and image.width > 0 and image.height > 0
            image.verify()
    assert "| `aerr` | 5 | 1 | 40.0 | 26.0 | 26.0 | 1.76 | 0.1 |" in markdown
    with (out / CSV_FILE).open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == len(tidy_rows(report))
    by_key = {(r["method"], r["table"], r["group"], r["metric"]): r["value"] for r in rows}
    assert float(by_key[("aerr", "overall", "all", "sr")]) == pytest.approx(0.4)
    assert by_key[("run_b", "category", "bed", "sr")] == ""
    assert by_key[("run_b", "outcomes", "error:unreachable_start", "count")] == "1"
    assert json.loads((out / JSON_FILE).read_text(encoding="utf-8")) == report


def test_duplicate_names_and_torn_lines(tmp_path: Path) -> None:
    first = _write_run(tmp_path / "x" / "run", "agent: oracle\n", RUN_A[:2])
    second = _write_run(tmp_path / "y" / "run", None, RUN_A[2:3])  # no config: the folder's name
    with (second / "episodes.jsonl").open("a") as handle:
        handle.write('{"episode_id": "torn", "sce')
    runs = load_runs([first, second])
    assert [run.method for run in runs] == ["oracle", "run"] and len(runs[1].results) == 1
    with pytest.raises(ReportInputError, match="more than once"):
        load_runs([first, first.parent / "." / "run"])


def _invoke(args: list[str]):
    return CliRunner().invoke(app, ["report", *args])


def test_cli_writes_into_the_first_run_folder_by_default(run_dirs: list[Path]) -> None:
    result = _invoke([str(run_dirs[1]), "--distance-bins", "0,5"])
    assert result.exit_code == 0, result.output
    markdown_path = run_dirs[1] / REPORT_DIR / MARKDOWN_FILE
    assert result.output.strip().endswith(str(markdown_path))
    assert "| 5+ m |" in markdown_path.read_text(encoding="utf-8")
    assert (markdown_path.parent / CSV_FILE).exists() and (markdown_path.parent / PLOT_FILES["outcomes"]).exists()


@pytest.mark.parametrize("case", ["missing folder", "no episodes.jsonl", "empty episodes.jsonl", "only a torn line",
                                  "bad bins"])
def test_cli_bad_input_is_one_error_line(tmp_path: Path, case: str) -> None:
    run_dir = tmp_path / "run"
    if case != "missing folder":
        run_dir.mkdir()
    if case in ("empty episodes.jsonl", "only a torn line"):
        (run_dir / "episodes.jsonl").write_text('{"episode_id": "x", "sc' if case == "only a torn line" else "")
    if case == "bad bins":
        _write_run(run_dir / "ok", "agent: aerr\n", RUN_A)
        run_dir = run_dir / "ok"
    result = _invoke([str(run_dir)] + (["--distance-bins", "5,2"] if case == "bad bins" else []))
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, result.output
    assert ("--distance-bins" if case == "bad bins" else str(run_dir)) in lines[0]
