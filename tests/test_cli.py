"""The console script: fast --help, and one reduced end-to-end run (slow)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from aerrnav.agent.cli import app
from typer.testing import CliRunner

FIXTURE = Path(__file__).parent / "data" / "hm3d_v2_val_mini" / "val_mini" / "val_mini.json.gz"


def test_help_does_not_import_heavy_modules() -> None:
    code = ("import sys; from aerrnav.agent.cli import app\n"
            "from typer.testing import CliRunner\n"
            "r = CliRunner().invoke(app, ['--help']); assert r.exit_code == 0, r.output\n"
            "print(sorted(m for m in ('open3d', 'torch', 'ompl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_episodes_info_on_real_hm3d_files() -> None:
    result = CliRunner().invoke(app, ["episodes", "info", str(FIXTURE)])
    assert result.exit_code == 0, result.output
    assert "tv_monitor" in result.output and "30" in result.output


def test_episodes_info_names_a_missing_file(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["episodes", "info", str(tmp_path / "nope.json.gz")])
    assert result.exit_code == 2
    assert "nope.json.gz" in result.output


@pytest.mark.slow
def test_generate_episodes_run_oracle_end_to_end(tmp_path: Path) -> None:
    runner = CliRunner()
    scenes, split, out = tmp_path / "scenes", tmp_path / "ep" / "val.json.gz", tmp_path / "run"
    assert runner.invoke(app, ["scenes", "generate", "--out", str(scenes), "--seed", "4", "--floors", "2"]).exit_code == 0
    r = runner.invoke(app, ["episodes", "generate", "--scenes", str(scenes), "--out", str(split), "--per-scene", "4"])
    assert r.exit_code == 0, r.output
    config = tmp_path / "small.yaml"
    config.write_text("sim:\n  width_px: 80\n  height_px: 60\n")
    r = runner.invoke(app, ["run", "--episodes", str(split), "--scenes", str(scenes), "--out", str(out),
                            "--config", str(config)])
    assert r.exit_code == 0, r.output
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(line)["success"] for line in lines)
    assert "width_px: 80" in (out / "config.yaml").read_text()
    # A second run resumes: nothing is run twice.
    r = runner.invoke(app, ["run", "--episodes", str(split), "--scenes", str(scenes), "--out", str(out),
                            "--config", str(config)])
    assert r.exit_code == 0 and len((out / "episodes.jsonl").read_text().splitlines()) == 4
