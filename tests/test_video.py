"""`run --video N`: the first N episodes run are filmed, one frame a step, RGB beside the map (issue 16)."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from aerrnav.agent import batch
from aerrnav.agent.batch import run_batch
from aerrnav.agent.config import RunConfig
from aerrnav.agent.video_frame import frame_image
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

SIM = SimConfig(width_px=80, height_px=60, max_steps=40)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenes")
    scene = generate_house(3, HouseConfig(n_floors=(1, 1)))
    path = save_scene(scene, d)
    episodes = generate_episodes(EmbeddedSim(scene, SIM), EpisodeGenConfig(episodes_per_scene=2), 0, path.name)
    return d, episodes


def _frames(path: Path) -> list[np.ndarray]:
    with imageio.get_reader(str(path)) as reader:
        return [np.asarray(frame) for frame in reader]


def test_the_first_episodes_are_filmed_with_the_map(world, tmp_path: Path) -> None:
    scenes_dir, episodes = world
    run_batch(episodes, scenes_dir, tmp_path, RunConfig(agent="aerr", sim=SIM), show_progress=False, videos=1)
    videos = sorted((tmp_path / batch.VIDEOS_DIR).glob("*.mp4"))
    assert [v.stem for v in videos] == [sorted(episodes, key=lambda e: e.scene_id)[0].episode_id]
    steps = next(r.steps for r in batch.read_results(tmp_path / batch.RESULTS_FILE) if r.episode_id == videos[0].stem)
    frames = _frames(videos[0])
    assert len(frames) == steps
    height, width = frames[0].shape[:2]
    assert width > 1.8 * height  # the map panel beside the view
    late = frames[-1].astype(int)
    assert late[40:, width // 2 :].std() > 10  # the panel shows a map, not a blank


def test_an_agent_without_a_map_is_filmed_with_its_view_only(world, tmp_path: Path) -> None:
    scenes_dir, episodes = world
    run_batch(episodes[:1], scenes_dir, tmp_path, RunConfig(sim=SIM), show_progress=False, videos=3)
    (video,) = (tmp_path / batch.VIDEOS_DIR).glob("*.mp4")
    frames = _frames(video)
    assert frames and frames[0].shape[1] < 1.8 * frames[0].shape[0]


def test_frames_have_even_sides(world) -> None:
    _, episodes = world
    sim = EmbeddedSim(generate_house(3, HouseConfig(n_floors=(1, 1))), SimConfig(width_px=81, height_px=61))
    image = frame_image(sim.reset(episodes[0]), "caption", None, height_px=101)
    assert image.shape[0] % 2 == 0 and image.shape[1] % 2 == 0 and image.dtype == np.uint8
