"""A real `aerr-nav run` killed with SIGKILL midway and started again ends with the same rows as
an uninterrupted run: none lost, none duplicated (issue 16)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from aerrnav.datasets.episode import EpisodeSet
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.furniture import HM3D_CATEGORIES
from aerrnav.datasets.habitat_io import save_episode_set
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

CLI = "from aerrnav.agent.cli import app; app()"


def _run(split: Path, scenes: Path, out: Path, config: Path) -> subprocess.Popen[bytes]:
    args = ["run", "--episodes", str(split), "--scenes", str(scenes), "--out", str(out), "--config", str(config)]
    return subprocess.Popen([sys.executable, "-c", CLI, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _rows(out: Path) -> list[tuple[str, bool, int]]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return sorted((r["episode_id"], r["success"], r["steps"]) for r in map(json.loads, lines))


@pytest.mark.slow
def test_a_killed_run_resumes_without_losing_or_repeating_a_row(tmp_path: Path) -> None:
    scenes = tmp_path / "scenes"
    scene = generate_house(3, HouseConfig(n_floors=(1, 1)))
    path = save_scene(scene, scenes)
    sim = EmbeddedSim(scene, SimConfig(width_px=80, height_px=60))
    episodes = generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=6), 0, path.name)
    categories = {c: i for i, c in enumerate(HM3D_CATEGORIES)}
    split = tmp_path / "episodes" / "val.json.gz"
    save_episode_set(EpisodeSet(episodes, categories, categories), split)
    config = tmp_path / "run.yaml"
    config.write_text("sim: {width_px: 80, height_px: 60}\n")

    whole = _run(split, scenes, tmp_path / "whole", config)
    assert whole.wait(timeout=600) == 0

    killed_out = tmp_path / "killed"
    killed = _run(split, scenes, killed_out, config)
    results = killed_out / "episodes.jsonl"
    deadline = time.monotonic() + 600
    while not (results.exists() and results.read_text().count("\n") >= 2) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(killed.pid, signal.SIGKILL)
    killed.wait()
    assert 2 <= results.read_text().count("\n") < len(episodes)
    resumed = _run(split, scenes, killed_out, config)
    assert resumed.wait(timeout=600) == 0
    assert _rows(killed_out) == _rows(tmp_path / "whole")
    assert len(_rows(killed_out)) == len(episodes)
    assert json.loads((killed_out / "summary.json").read_text())["episodes"] == len(episodes)
