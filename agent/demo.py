"""`make demo`: a 2-floor house, episodes, the oracle, results and pictures in one folder."""

from __future__ import annotations

import logging
from pathlib import Path

from aerrnav.agent.batch import format_summary, run_batch
from aerrnav.agent.config import RunConfig, WorldConfig, save_config
from aerrnav.agent.pictures import save_observation
from aerrnav.datasets.episode import EpisodeSet
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.furniture import HM3D_CATEGORIES
from aerrnav.datasets.habitat_io import load_episode_set, save_episode_set
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim

log = logging.getLogger(__name__)


def run_demo(out: Path, seed: int = 0, n_episodes: int = 8) -> str:
    """Writes scenes/, episodes/, results/ and pictures/ under `out`; returns the summary table."""
    from aerrnav.datasets.topdown import render_topdown, save_png

    world = WorldConfig(house=HouseConfig(n_floors=(2, 2)),
                        episodes=EpisodeGenConfig(episodes_per_scene=n_episodes, inter_floor_share=0.5))
    save_config(world, out / "world_config.yaml")
    scene = generate_house(seed, world.house)
    scene_path = save_scene(scene, out / "scenes")
    sim = EmbeddedSim(scene, world.sim)
    episodes = generate_episodes(sim, world.episodes, seed, scene_path.name)
    categories = {c: i for i, c in enumerate(HM3D_CATEGORIES)}
    split = out / "episodes" / "demo.json.gz"
    save_episode_set(EpisodeSet(episodes, categories, categories), split)
    log.info("%s: %d episodes (%d inter-floor)", split, len(episodes), sum(bool(e.inter_floor) for e in episodes))

    results = out / "results"
    summary = run_batch(load_episode_set(split).episodes, scene_path.parent, results, RunConfig(), show_progress=False)
    pictures = out / "pictures"
    for episode in episodes[:4]:
        import numpy as np

        trajectory = np.load(results / "trajectories" / f"{episode.episode_id}.npy")
        save_png(pictures / f"{episode.episode_id}_topdown.png",
                 render_topdown(scene, sim.navgraph, trajectory_xyz=trajectory, episode=episode))
        save_observation(sim.reset(episode), pictures, f"{episode.episode_id}_start")
    return format_summary(summary)
