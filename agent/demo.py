"""`make demo`: the full AERR agent and a baseline on a generated 2-floor house, with the results
tables, a video of one episode and a report comparing the two, in one folder.

    out/scenes/     the house (mesh + sidecar)       out/episodes/   its episodes (Habitat json.gz)
    out/results/    one run folder per agent         out/report/     report.md, .csv, .json, PNGs
    out/pictures/   top-down trajectories            out/results/aerr/videos/   the filmed episode
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from aerrnav.agent.batch import format_summary, run_batch
from aerrnav.agent.config import RunConfig, WorldConfig, save_config
from aerrnav.agent.report import build_report, load_runs, write_report
from aerrnav.datasets.episode import EpisodeSet
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.furniture import HM3D_CATEGORIES
from aerrnav.datasets.habitat_io import load_episode_set, save_episode_set
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

log = logging.getLogger(__name__)

DEMO_AGENTS = ("aerr", "nearest_frontier")  # the full agent and the frontier baseline
DEMO_CAMERA = SimConfig(width_px=320, height_px=240)  # the benchmarks' camera (docs/BENCHMARKS.md)


def run_demo(out: Path, seed: int = 0, n_episodes: int = 6, videos: int = 1) -> str:
    """Writes the folders above under `out`; returns the results tables and the report's path."""
    from aerrnav.datasets.topdown import render_topdown, save_png

    world = WorldConfig(house=HouseConfig(n_floors=(2, 2)), sim=DEMO_CAMERA,
                        episodes=EpisodeGenConfig(episodes_per_scene=n_episodes, inter_floor_share=0.5))
    save_config(world, out / "world_config.yaml")
    scene = generate_house(seed, world.house)
    scene_path = save_scene(scene, out / "scenes")
    sim = EmbeddedSim(scene, world.sim)
    episodes = generate_episodes(sim, world.episodes, seed, scene_path.name)
    episodes.sort(key=lambda e: not e.inter_floor)  # the filmed (first) episode climbs, where there is one
    categories = {c: i for i, c in enumerate(HM3D_CATEGORIES)}
    split = out / "episodes" / "demo.json.gz"
    save_episode_set(EpisodeSet(episodes, categories, categories), split)
    log.info("%s: %d episodes (%d inter-floor)", split, len(episodes), sum(bool(e.inter_floor) for e in episodes))

    tables, run_dirs = [], []
    for agent in DEMO_AGENTS:
        run_dir = out / "results" / agent
        summary = run_batch(load_episode_set(split).episodes, scene_path.parent, run_dir,
                            RunConfig(agent=agent, sim=world.sim), show_progress=False,
                            videos=videos if agent == "aerr" else 0)
        tables.append(f"{agent}\n{format_summary(summary)}")
        run_dirs.append(run_dir)
        for episode in episodes[:2]:
            trajectory = np.load(run_dir / "trajectories" / f"{episode.episode_id}.npy")
            save_png(out / "pictures" / f"{agent}_{episode.episode_id}_topdown.png",
                     render_topdown(scene, sim.navgraph, trajectory_xyz=trajectory, episode=episode))
    report_md = write_report(build_report(load_runs(run_dirs)), out / "report")
    return "\n\n".join([*tables, f"report: {report_md}"])
