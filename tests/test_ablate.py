"""`aerr-nav ablate`: the table beside the paper's figures, preset names, one reduced end-to-end run (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from aerrnav.agent.ablate import (
    MISSING,
    PAPER_ROWS,
    UnknownPresetError,
    ablation_json,
    ablation_rows,
    parse_presets,
    render_markdown,
)
from aerrnav.agent.aerr_config import PRESETS
from aerrnav.agent.cli import app
from typer.testing import CliRunner


def _summary(sr: float, spl: float, inter_sr: float | None, intra_sr: float | None) -> dict[str, object]:
    return {"episodes": 4, "sr": sr, "spl": spl, "inter_floor_episodes": 0 if inter_sr is None else 2,
            "inter_floor_sr": inter_sr, "intra_floor_episodes": 2, "intra_floor_sr": intra_sr,
            "success_distance_m": 0.1}


def _table_lines(markdown: str) -> dict[str, list[str]]:
    """Preset -> its table row's cells."""
    rows = [line.strip("|").split("|") for line in markdown.splitlines() if line.startswith("| `")]
    return {cells[0].strip().strip("`"): [c.strip() for c in cells[1:]] for cells in rows}


def test_every_paper_row_names_a_preset() -> None:
    assert set(PAPER_ROWS) <= set(PRESETS)
    assert set(PRESETS) - set(PAPER_ROWS) == {"nearest_frontier", "greedy_value"}


def test_markdown_places_the_paper_numbers_on_their_rows() -> None:
    summaries = {"aerr": _summary(0.5, 0.25, 0.125, 0.75), "exp_rem": _summary(1.0, 0.6016, None, 1.0),
                 "semantic_only": _summary(0.0, 0.0, 0.0, 0.0), "greedy_value": _summary(0.25, 0.1, None, None)}
    rows = _table_lines(render_markdown(ablation_rows(summaries), 0.1))
    assert list(rows) == ["aerr", "exp_rem", "semantic_only", "greedy_value"]
    # paper row, episodes, SR, SPL, inter SR, intra SR, HM3D SR, HM3D SPL, MP3D SR, MP3D SPL
    assert rows["aerr"][1:] == ["4", "50.0", "25.0", "12.5", "75.0", "72.3", "35.6", "47.9", "18.7"]
    assert "EXP+REC+REM" in rows["aerr"][0] and "(f)" in rows["aerr"][0]
    assert rows["exp_rem"][1:] == ["4", "100.0", "60.2", MISSING, "100.0", "70.5", "34.9", "45.9", "16.8"]
    assert rows["semantic_only"][0].endswith("(a) α=1, β=0")
    assert rows["semantic_only"][6:] == ["67.2", "29.3", "41.1", "14.8"]
    assert rows["greedy_value"] == [MISSING, "4", "25.0", "10.0", MISSING, MISSING, MISSING, MISSING, MISSING, MISSING]


def test_json_holds_ours_and_the_paper_in_percent() -> None:
    rows = ablation_rows({"exp": _summary(0.5, 0.2, None, 0.5), "nearest_frontier": _summary(0.25, 0.1, 0.0, 0.5)})
    data = json.loads(json.dumps(ablation_json(rows, 0.2)))
    assert data["units"] == "percent" and data["success_distance_m"] == 0.2
    exp, nearest = data["rows"]
    assert (exp["preset"], exp["sr"], exp["spl"], exp["inter_floor_sr"]) == ("exp", 50.0, 20.0, None)
    assert (exp["paper_hm3d_sr"], exp["paper_hm3d_spl"], exp["paper_mp3d_sr"], exp["paper_mp3d_spl"]) == (68.9, 34.5, 45.1, 17.2)
    assert nearest["paper_row"] is None and nearest["paper_hm3d_sr"] is None and nearest["inter_floor_sr"] == 0.0


def test_parse_presets_keeps_order_and_names_the_valid_ones() -> None:
    assert parse_presets(" exp_rec, aerr ,exp_rec,", PRESETS) == ["exp_rec", "aerr"]
    with pytest.raises(UnknownPresetError, match=r"bogus.*valid presets: aerr, exp"):
        parse_presets("aerr,bogus", PRESETS)
    with pytest.raises(UnknownPresetError):
        parse_presets(" , ", PRESETS)


def test_unknown_preset_is_a_one_line_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["ablate", "--episodes", str(tmp_path / "none.json.gz"), "--scenes", str(tmp_path),
                                      "--out", str(tmp_path / "out"), "--presets", "aerr,bogus"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "bogus" in lines[0] and "greedy_value" in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_ablate_two_presets_end_to_end_with_records(tmp_path: Path) -> None:
    runner = CliRunner()
    scenes, split, out = tmp_path / "scenes", tmp_path / "ep" / "val.json.gz", tmp_path / "ablate"
    assert runner.invoke(app, ["scenes", "generate", "--out", str(scenes), "--seed", "4", "--floors", "1"]).exit_code == 0
    r = runner.invoke(app, ["episodes", "generate", "--scenes", str(scenes), "--out", str(split), "--per-scene", "2",
                            "--inter-floor-share", "0"])
    assert r.exit_code == 0, r.output
    config = tmp_path / "small.yaml"
    config.write_text("sim:\n  width_px: 80\n  height_px: 60\n")
    args = ["--episodes", str(split), "--scenes", str(scenes), "--limit", "1", "--records", "--config", str(config)]
    r = runner.invoke(app, ["ablate", *args, "--out", str(out), "--presets", "exp,greedy_value"])
    assert r.exit_code == 0, r.output
    assert (out / "ablation.md").read_text(encoding="utf-8") in r.output
    rows = _table_lines((out / "ablation.md").read_text(encoding="utf-8"))
    assert list(rows) == ["exp", "greedy_value"] and rows["exp"][6] == "68.9" and rows["greedy_value"][6] == MISSING
    data = json.loads((out / "ablation.json").read_text(encoding="utf-8"))
    assert [row["preset"] for row in data["rows"]] == ["exp", "greedy_value"]
    assert all(row["episodes"] == 1 for row in data["rows"])
    for preset in ("exp", "greedy_value"):
        assert f"agent: {preset}" in (out / preset / "config.yaml").read_text()
        (records,) = (out / preset / "records").glob("*.jsonl")
        steps = [json.loads(line) for line in records.read_text().splitlines()]
        assert steps and all("mode" in step for step in steps)
    # The oracle keeps no step records: `run --records` writes none for it.
    r = runner.invoke(app, ["run", *args, "--out", str(tmp_path / "oracle"), "--agent", "oracle"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "oracle" / "episodes.jsonl").exists() and not (tmp_path / "oracle" / "records").exists()
