"""`aerr-nav record / map / view` on a short recording, and the map folder's products."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from aerrnav.agent.cli import app
from typer.testing import CliRunner


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "house1"
    result = CliRunner().invoke(app, ["record", "--out", str(out), "--seed", "1", "--floors", "2", "--steps", "60",
                                      "--width", "160", "--height", "120"])
    assert result.exit_code == 0, result.output
    return out


def test_map_writes_every_product(recorded: Path, tmp_path: Path) -> None:
    out = tmp_path / "map"
    result = CliRunner().invoke(app, ["map", str(recorded), "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in ("mesh.ply", "cloud.ply", "cloud_floor_ids.npy", "floors.json", "stairs.json", "doors.json",
                 "trajectory.txt", "overview.png", "floor_0.npz", "floor_0.png", "mapper_config.yaml"):
        assert (out / name).exists(), name
    floors = json.loads((out / "floors.json").read_text())
    assert floors and abs(floors[0]["z_m"]) < 0.05
    layers = np.load(out / "floor_0.npz")
    assert layers["explored"].any() and layers["obstacle"].any()
    poses = [line for line in (out / "trajectory.txt").read_text().splitlines() if not line.startswith("#")]
    assert len(poses) == 61
    png = tmp_path / "view.png"
    result = CliRunner().invoke(app, ["view", str(out), "--png", str(png)])
    assert result.exit_code == 0, result.output
    assert png.stat().st_size > 1000


def test_map_reports_a_malformed_sequence(recorded: Path, tmp_path: Path) -> None:
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(recorded, broken)
    lines = (broken / "depth.txt").read_text().splitlines()
    data = [k for k, line in enumerate(lines) if not line.startswith("#")]
    lines[data[1]] = "not-a-line"
    (broken / "depth.txt").write_text("\n".join(lines) + "\n")
    result = CliRunner().invoke(app, ["map", str(broken), "--out", str(tmp_path / "m")])
    assert result.exit_code == 2
    assert f"depth.txt:{data[1] + 1}" in result.output


def test_view_names_a_missing_file(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["view", str(tmp_path), "--png", str(tmp_path / "v.png")])
    assert result.exit_code == 2 and "cloud.ply" in result.output
