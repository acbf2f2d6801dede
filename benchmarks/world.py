"""Benchmark of the embedded world: simulator step vs bare Open3D cast_rays, generation and
navigation-graph build time for 3-floor houses, and the oracle's SR/SPL on generated episodes.

    .venv/bin/python benchmarks/world.py --seed 0 --houses 3 --episodes 12

The last printed line is one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time

import numpy as np


def _polygon_area(polygon_xy) -> float:
    xy = np.asarray(polygon_xy, float)
    return 0.5 * abs(float(np.dot(xy[:, 0], np.roll(xy[:, 1], -1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], -1))))


def _step_vs_cast(seed: int, steps: int) -> dict[str, float]:
    import open3d as o3d
    from aerrnav.datasets.env import Action
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim

    scene = generate_house(seed, HouseConfig(n_floors=(2, 2)))
    sim = EmbeddedSim(scene)
    graph = sim.navgraph
    # Start inside, on the ground floor (the roof is walkable too): the walkable node nearest
    # the centre of the largest ground-floor room.
    room = max((r for r in scene.rooms if r.floor == 0), key=lambda r: _polygon_area(r.polygon_xy))
    centre = np.mean(np.array(room.polygon_xy), axis=0)
    on_floor = np.flatnonzero(np.abs(graph.node_xyz[:, 2] - scene.floors[0].z_m) < 0.05)
    start = graph.node_xyz[on_floor[np.argmin(np.linalg.norm(graph.node_xyz[on_floor, :2] - centre, axis=1))]]
    sim.reset(Episode("bench", scene.name, tuple(start), 0.0, "chair", (), 0.0, 0.0))
    rng = np.random.default_rng(seed)
    step_s, cast_s = [], []
    for _ in range(steps):
        if sim.episode_over:
            break
        action = Action.MOVE_FORWARD if rng.random() < 0.6 else Action(int(rng.choice([2, 3])))
        t0 = time.perf_counter()
        observation = sim.step(action)
        step_s.append(time.perf_counter() - t0)
        rays = sim.raycaster.rays_world(sim.K, observation.T_world_cam, sim.config.width_px, sim.config.height_px)
        tensor = o3d.core.Tensor(rays)
        t0 = time.perf_counter()
        hits = sim.raycaster.raycasting.cast_rays(tensor)
        cast_s.append(time.perf_counter() - t0)
        del hits
    step_ms, cast_ms = 1000 * statistics.median(step_s), 1000 * statistics.median(cast_s)
    return {"sim_step_ms": step_ms, "cast_rays_ms": cast_ms, "sim_step_over_cast_rays": step_ms / cast_ms}


def _build_times(seed: int, repeats: int) -> dict[str, float]:
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.navgraph import build_navgraph

    gen, nav = [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        scene = generate_house(seed + 1000 + k, HouseConfig(n_floors=(3, 3)))
        gen.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        build_navgraph(scene)
        nav.append(time.perf_counter() - t0)
    return {"scene_generation_s": statistics.median(gen), "navgraph_build_s": statistics.median(nav)}


def _oracle(seed: int, houses: int, per_house: int, inter_share: float) -> dict[str, float]:
    from aerrnav.agent.evaluation import run_episode
    from aerrnav.agent.oracle import OracleAgent
    from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.metrics import summarize
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    # The oracle never looks at images: render small ones to keep the run short.
    sim_config = SimConfig(width_px=160, height_px=120)
    results = []
    for k in range(houses):
        scene = generate_house(seed + k, HouseConfig(n_floors=(2, 3)))
        sim = EmbeddedSim(scene, sim_config)
        # Ask each house for what keeps the running share on target: some houses have every
        # goal category on every floor, so none of their episodes can be inter-floor.
        n_inter = sum(bool(r.inter_floor) for r in results)
        share = min(1.0, max(0.0, (inter_share * (len(results) + per_house) - n_inter) / per_house))
        episodes = generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=per_house, inter_floor_share=share),
                                     seed + k, f"{scene.name}.ply")
        agent = OracleAgent(sim.navgraph, sim_config.body, success_distance_m=0.1)
        results += [run_episode(sim, agent, e, 0.1).result for e in episodes]
        logging.info("house %d: %d episodes, running SR %.3f", k, len(results), summarize(results)["sr"])
    summary = summarize(results)
    return {"oracle_sr": summary["sr"], "oracle_spl": summary["spl"], "episodes": summary["episodes"],
            "inter_floor_share": summary["inter_floor_episodes"] / max(1, summary["episodes"]),
            "oracle_inter_floor_sr": summary["inter_floor_sr"], "success_distance_m": 0.1}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="Seed of the first house.")
    parser.add_argument("--houses", type=int, default=3, help="Houses for the oracle run.")
    parser.add_argument("--episodes", type=int, default=12, help="Episodes per house.")
    parser.add_argument("--inter-floor-share", type=float, default=0.5, help="Wanted inter-floor share.")
    parser.add_argument("--steps", type=int, default=60, help="Simulator steps timed against cast_rays.")
    parser.add_argument("--build-repeats", type=int, default=2, help="3-floor houses generated and graphed.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    figures: dict[str, float] = {}
    figures |= _step_vs_cast(args.seed, args.steps)
    print(f"sim step {figures['sim_step_ms']:.1f} ms, bare cast_rays {figures['cast_rays_ms']:.1f} ms "
          f"(ratio {figures['sim_step_over_cast_rays']:.2f}, target <= 1.5)")
    figures |= _build_times(args.seed, args.build_repeats)
    print(f"3-floor house: generation {figures['scene_generation_s']:.2f} s, navgraph {figures['navgraph_build_s']:.2f} s")
    figures |= _oracle(args.seed, args.houses, args.episodes, args.inter_floor_share)
    print(f"oracle: SR {figures['oracle_sr']:.3f}, SPL {figures['oracle_spl']:.3f} on {figures['episodes']} episodes "
          f"({figures['inter_floor_share']:.0%} inter-floor)")
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()}))


if __name__ == "__main__":
    main()
