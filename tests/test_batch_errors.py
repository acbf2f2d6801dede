"""Every requested episode ends as a row: error rows for a missing scene, an unreachable start
and a run that raises, counted as failures (issue 16)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from aerrnav.agent import batch, scene_group
from aerrnav.agent.batch import format_summary, read_results, run_batch
from aerrnav.agent.config import RunConfig
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.metrics import EpisodeResult
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenes")
    scene = generate_house(3, HouseConfig(n_floors=(1, 1)))
    path = save_scene(scene, d)
    sim = EmbeddedSim(scene, SimConfig(width_px=80, height_px=60))
    episodes = generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=2), 0, path.name)
    return d, path.name, episodes


def _config() -> RunConfig:
    return RunConfig(sim=SimConfig(width_px=80, height_px=60))


def test_every_episode_ends_as_a_row(world, tmp_path: Path) -> None:
    scenes_dir, _, episodes = world
    good, far = episodes[:2]
    missing = dataclasses.replace(good, episode_id="missing", scene_id="nowhere.ply")
    outside = dataclasses.replace(far, episode_id="outside", start_xyz_world=(500.0, 500.0, 0.0))
    nan_start = dataclasses.replace(far, episode_id="nan_start", start_xyz_world=(float("nan"), 0.0, 0.0))
    summary = run_batch([good, missing, outside, nan_start], scenes_dir, tmp_path, _config(), show_progress=False)
    rows = {r.episode_id: r for r in read_results(tmp_path / batch.RESULTS_FILE)}
    assert set(rows) == {good.episode_id, "missing", "outside", "nan_start"}
    assert rows["missing"].error == "scene_missing" and rows["outside"].error == "unreachable_start"
    assert rows["nan_start"].error == "unreachable_start"
    assert rows[good.episode_id].error is None
    assert summary["episodes"] == 4 and summary["errors"] == {"scene_missing": 1, "unreachable_start": 2}
    assert summary["sr"] == pytest.approx(float(rows[good.episode_id].success) / 4)
    assert "error rows" in format_summary(summary)
    again = run_batch([good, missing, outside, nan_start], scenes_dir, tmp_path, _config(), show_progress=False)
    assert again["episodes"] == 4  # resumed: error rows are finished rows, none duplicated
    assert len((tmp_path / batch.RESULTS_FILE).read_text().splitlines()) == 4
    skipped = run_batch([good, missing, outside, nan_start], scenes_dir, tmp_path, _config(), show_progress=False,
                        skip_errors=True)
    assert skipped["episodes"] == 1 and skipped["errors_skipped"] == 3


def test_a_run_that_raises_is_an_error_row(world, tmp_path: Path, monkeypatch) -> None:
    scenes_dir, _, episodes = world

    def broken(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(scene_group, "run_episode", broken)
    summary = run_batch(episodes[:1], scenes_dir, tmp_path, _config(), show_progress=False)
    assert summary["errors"] == {"evaluation_exception": 1} and summary["sr"] == 0.0


def test_an_error_row_survives_the_round_trip() -> None:
    row = EpisodeResult.error_row("e", "s.ply", "bed", "scene_missing", 3.0, 0.1, True)
    back = EpisodeResult.from_dict(json.loads(batch._json_line(row)))
    assert back.error == "scene_missing" and back.inter_floor is True and np.isnan(back.distance_to_goal_m)


def test_a_torn_last_line_is_dropped_before_appending(world, tmp_path: Path) -> None:
    scenes_dir, _, episodes = world
    first = run_batch(episodes[:1], scenes_dir, tmp_path, _config(), show_progress=False)
    results = tmp_path / batch.RESULTS_FILE
    whole = results.read_text()
    results.write_text(whole + whole[: len(whole) // 2])  # a second row cut by a kill mid-write
    summary = run_batch(episodes[:2], scenes_dir, tmp_path, _config(), show_progress=False)
    lines = results.read_text().splitlines()
    assert len(lines) == 2 and all(json.loads(line) for line in lines)
    assert summary["episodes"] == 2 and first["episodes"] == 1
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 2


def test_a_corrupt_scene_file_is_an_error_row(world, tmp_path: Path) -> None:
    _, _, episodes = world
    corrupt = tmp_path / "scenes" / "corrupt.ply"
    corrupt.parent.mkdir()
    corrupt.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")  # cut short
    broken = [dataclasses.replace(e, scene_id=corrupt.name) for e in episodes]
    summary = run_batch(broken, corrupt.parent, tmp_path / "run", _config(), show_progress=False)
    assert summary["episodes"] == len(episodes) and summary["errors"] == {"scene_unreadable": len(episodes)}
