"""HM3D layout vs generated houses (issue 18): the AERR agent on the same episodes, both ways.

    nice -n 19 .venv/bin/python benchmarks/hm3d_layout.py --seed 4100 --houses 4 --episodes 8

For `--houses` generated houses from `--seed` (2–3 floors, as benchmarks/agent.py builds them)
and `--episodes` per house (`--inter-floor-share` of them inter-floor, the share kept across
houses as there):

1. each house is exported in HM3D layout (`datasets/hm3d_export.py`) under `<out>/data`:
   `scene_datasets/hm3d/val/<NNNNN>-<name>/<name>.glb`, `.semantic.glb`, `.semantic.txt`;
2. the same episodes go to one official-format split file
   (`<out>/data/datasets/objectnav/hm3d/v1/val/val.json.gz`: Habitat v1 schema, y up, `scene_id`
   `hm3d/val/.../<name>.basis.glb` resolved under the data root as Habitat does, no floor fields);
3. path `hm3d`: the AERR agent runs them through `run_batch`, the function
   `aerr-nav run --agent aerr --episodes <split> --scenes <out>/data --config <out>/hm3d/config.yaml`
   calls: the scene is loaded from the mesh files, its floors, instance floors and the episodes'
   floor relations found from the walkable surfaces;
4. path `generated`: the same agent on the same episodes on the generated houses themselves, as
   benchmarks/agent.py runs them (`run_episode` on an `EmbeddedSim` of the house).

Before the runs each exported scene is compared with its house (`world_check`): triangles,
per-triangle instance ids, categories, floor heights, walkable cells and every episode's start
distance and floor relation, so a difference in the results can be told from a difference in the
world. One process, no workers. Figures per path: SR, SPL, inter/intra-floor SR; then the SR
difference (hm3d − generated, in points), the SR ratio, how many episodes succeed on one path only,
and, as the last line, one JSON object. The issue's target: the hm3d SR within 10 points.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SPLIT = "val"
SUCCESS_DISTANCE_M = 0.1  # benchmarks/agent.py's and RunConfig's
SUMMARY_KEYS = ("sr", "spl", "inter_floor_sr", "intra_floor_sr", "episodes", "inter_floor_episodes",
                "intra_floor_episodes", "unknown_floor_episodes")


@dataclass
class House:
    """One generated house, its episodes (our frame, with floors) and where its export went."""

    seed: int
    scene: Any  # datasets.scene.Scene
    episodes: list  # datasets.episode.Episode, as generated
    scene_id: str  # the exported scene's id in the official file


@dataclass
class World:
    """The houses and the official-format split file that names their exports."""

    root: Path  # the data root (`--scenes`)
    houses: list[House]
    split_file: Path


def make_world(root: Path, seed: int, houses: int, per_house: int, share: float, sim_config,
               house_config=None) -> World:
    """Houses `seed`.. (`house_config`, default 2–3 floors), episodes drawn as benchmarks/agent.py
    draws them, exported in HM3D layout under `root`, episodes in one split file."""
    from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
    from aerrnav.datasets.hm3d_export import export_hm3d_episodes, export_hm3d_scene, official_episode
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim

    house_config = house_config or HouseConfig(n_floors=(2, 3))
    out: list[House] = []
    n_done = n_inter = 0
    for k in range(houses):
        house_seed = seed + k
        scene = generate_house(house_seed, house_config)
        want = min(1.0, max(0.0, (share * (n_done + per_house) - n_inter) / per_house))
        gen = EpisodeGenConfig(episodes_per_scene=per_house, inter_floor_share=want)
        episodes = generate_episodes(EmbeddedSim(scene, sim_config), gen, house_seed, f"{scene.name}.ply")
        n_done += len(episodes)
        n_inter += sum(bool(e.inter_floor) for e in episodes)
        layout = export_hm3d_scene(scene, root, SPLIT, k)
        out.append(House(house_seed, scene, episodes, layout.scene_id))
    official = [official_episode(e, h.scene_id) for h in out for e in h.episodes]
    return World(root, out, export_hm3d_episodes(official, root, SPLIT))


def world_check(world: World, sim_config) -> list[dict[str, Any]]:
    """Per house: how its HM3D-layout export, loaded as a user's scene, differs from the house."""
    import numpy as np
    from aerrnav.agent.scene_group import resolve_scene_path
    from aerrnav.datasets.floor_levels import with_floor_relation
    from aerrnav.datasets.goal_distance import GoalDistance
    from aerrnav.datasets.habitat_io import load_episode_set
    from aerrnav.datasets.mesh_scene import load_scene
    from aerrnav.datasets.simulator import EmbeddedSim

    official = {e.episode_id: e for e in load_episode_set(world.split_file).episodes}
    checks = []
    for house in world.houses:
        loaded = load_scene(resolve_scene_path(house.scene_id, world.root))
        mine, true = EmbeddedSim(loaded, sim_config), EmbeddedSim(house.scene, sim_config)
        start_diff, relation_mismatch, start_shift = [], [], []
        for episode in house.episodes:
            read = official[episode.episode_id]
            related = with_floor_relation(read, loaded, mine.navgraph, sim_config.start_snap_m)
            if (related.start_floor, related.goal_floor, related.inter_floor) != (
                    episode.start_floor, episode.goal_floor, episode.inter_floor):
                relation_mismatch.append(episode.episode_id)
            start_shift.append(float(np.linalg.norm(np.subtract(read.start_xyz_world, episode.start_xyz_world))))
            d_true = GoalDistance(true.navgraph, episode).at(np.array(true.reset(episode).extras["true_pose"].xyz_world))
            d_mine = GoalDistance(mine.navgraph, read).at(np.array(mine.reset(read).extras["true_pose"].xyz_world))
            start_diff.append(abs(d_mine - d_true) if math.isfinite(d_mine) and math.isfinite(d_true) else math.inf)
        categories = {k: v.category for k, v in loaded.instances.items()}
        checks.append({
            "house": house.seed,
            "triangles_equal": loaded.triangles.shape == house.scene.triangles.shape,
            "instance_ids_equal": bool(np.array_equal(loaded.triangle_instance_ids, house.scene.triangle_instance_ids)),
            "categories_equal": categories == {k: v.category for k, v in house.scene.instances.items()},
            "floors_m": [round(f.z_m, 3) + 0.0 for f in loaded.floors],
            "true_floors_m": [round(f.z_m, 3) for f in house.scene.floors],
            "walkable_cells": mine.navgraph.n_nodes, "true_walkable_cells": true.navgraph.n_nodes,
            "max_start_shift_m": round(max(start_shift, default=0.0), 4),
            "max_start_distance_diff_m": round(max(start_diff, default=0.0), 4),
            "floor_relation_mismatches": relation_mismatch,
        })  # fmt: skip
    return checks


def run_hm3d(world: World, out_dir: Path, config) -> list[dict[str, Any]]:
    """Path `hm3d`: the split file through `run_batch` (what `aerr-nav run` calls), one process;
    its rows, in the split file's order. A previous run's rows in `out_dir` are discarded."""
    from aerrnav.agent.batch import RESULTS_FILE, run_batch
    from aerrnav.datasets.habitat_io import load_episode_set

    (out_dir / RESULTS_FILE).unlink(missing_ok=True)
    episodes = load_episode_set(world.split_file).episodes
    run_batch(episodes, world.root, out_dir, config, show_progress=False, records=True, workers=1)
    rows = {r["episode_id"]: r for r in map(json.loads, (out_dir / RESULTS_FILE).read_text().splitlines())}
    house_of = {e.episode_id: h.seed for h in world.houses for e in h.episodes}
    return [rows[e.episode_id] | {"path": "hm3d", "house": house_of[e.episode_id]} for e in episodes]


def run_generated(world: World, config) -> list[dict[str, Any]]:
    """Path `generated`: each house's episodes on the house itself, as benchmarks/agent.py's
    `run_house` runs them (a fresh agent per episode, seeded with the house's seed)."""
    from aerrnav.agent.evaluation import run_episode
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.simulator import EmbeddedSim

    rows = []
    for house in world.houses:
        sim = EmbeddedSim(house.scene, config.sim)
        for episode in house.episodes:
            agent = make_aerr_agent(house.scene, config.agent, False, house.seed)
            run = run_episode(sim, agent, episode, config.success_distance_m)
            rows.append(run.result.to_dict() | {"path": "generated", "house": house.seed,
                                                "errors": agent.errors})
    return rows


def summary_of(rows: list[dict[str, Any]]) -> dict[str, Any]:
    from aerrnav.datasets.metrics import EpisodeResult, summarize

    fields = EpisodeResult.__dataclass_fields__
    s = summarize([EpisodeResult.from_dict({k: v for k, v in r.items() if k in fields}) for r in rows])
    return {k: s[k] for k in SUMMARY_KEYS}


def compare(generated: list[dict[str, Any]], hm3d: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-path summaries, the SR difference (points) and ratio, and the episodes that differ."""
    by_id = {r["episode_id"]: r for r in hm3d}
    pairs = [(g, by_id[g["episode_id"]]) for g in generated if g["episode_id"] in by_id]
    s_gen, s_hm3d = summary_of(generated), summary_of(hm3d)
    diff = None if s_gen["sr"] is None or s_hm3d["sr"] is None else 100.0 * (s_hm3d["sr"] - s_gen["sr"])
    return {
        "generated": s_gen, "hm3d": s_hm3d,
        "sr_diff_points": diff,
        "sr_ratio": s_hm3d["sr"] / s_gen["sr"] if s_gen["sr"] else None,
        "within_10_points": diff is not None and abs(diff) <= 10.0,
        "success_generated_only": sorted(g["episode_id"] for g, h in pairs if g["success"] and not h["success"]),
        "success_hm3d_only": sorted(g["episode_id"] for g, h in pairs if h["success"] and not g["success"]),
        "same_steps_and_outcome": sum(g["steps"] == h["steps"] and g["success"] == h["success"] for g, h in pairs),
        "floor_relation_agreement": sum(g["inter_floor"] == h["inter_floor"] for g, h in pairs) / max(1, len(pairs)),
        "floors_visited_agreement": sum(g["floors_visited"] == h["floors_visited"] for g, h in pairs) / max(1, len(pairs)),
    }  # fmt: skip


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def report(figures: dict[str, Any], checks: list[dict[str, Any]]) -> None:
    """The world checks, one line per path, the difference; last, the figures as one JSON object."""
    for check in checks:
        print(f"house {check['house']}: " + ", ".join(f"{k} {v}" for k, v in check.items() if k != "house"))
    for path in ("generated", "hm3d"):
        s = figures[path]
        print(f"{path:9s} SR {_fmt(s['sr'])} SPL {_fmt(s['spl'])} inter-floor SR {_fmt(s['inter_floor_sr'])} "
              f"({s['inter_floor_episodes']}) intra-floor SR {_fmt(s['intra_floor_sr'])} ({s['intra_floor_episodes']}), "
              f"{s['episodes']} episodes, {s['unknown_floor_episodes']} of unknown floor relation")
    diff = figures["sr_diff_points"]
    print(f"SR hm3d - generated: {'—' if diff is None else f'{diff:+.1f}'} points, ratio {_fmt(figures['sr_ratio'])} "
          f"(target: within 10 points: {'yes' if figures['within_10_points'] else 'no'}); success on one path only: "
          f"generated {figures['success_generated_only']}, hm3d {figures['success_hm3d_only']}")
    print(json.dumps(_rounded(figures)))


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def run_benchmark(out: Path, seed: int, houses: int, per_house: int, share: float, width: int, height: int,
                  house_config=None) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Export, check, run both paths: (figures, world checks, rows of both paths). Per-episode rows
    also go to `<out>/episodes.jsonl`."""
    from aerrnav.agent.config import RunConfig
    from aerrnav.datasets.simulator import SimConfig

    t0 = time.time()
    config = RunConfig(agent="aerr", success_distance_m=SUCCESS_DISTANCE_M,
                       sim=SimConfig(width_px=width, height_px=height))
    world = make_world(out / "data", seed, houses, per_house, share, config.sim, house_config)
    checks = world_check(world, config.sim)
    t1 = time.time()
    hm3d = run_hm3d(world, out / "hm3d", config)
    t2 = time.time()
    generated = run_generated(world, config)
    t3 = time.time()
    rows = generated + hm3d
    (out / "episodes.jsonl").write_text("".join(json.dumps(r, default=str) + "\n" for r in rows))
    figures = {"first_house_seed": seed, "houses": houses, "episodes_per_house": per_house,
               "image_px": [width, height], **compare(generated, hm3d),
               "world_checks_ok": all(_check_ok(c) for c in checks),
               "split_file": str(world.split_file), "scenes_root": str(world.root),
               "wall_s": {"export_and_check": round(t1 - t0, 1), "hm3d": round(t2 - t1, 1),
                          "generated": round(t3 - t2, 1)}}  # fmt: skip
    return figures, checks, rows


def _check_ok(check: dict[str, Any]) -> bool:
    return (check["triangles_equal"] and check["instance_ids_equal"] and check["categories_equal"]
            and len(check["floors_m"]) == len(check["true_floors_m"])
            and check["max_start_distance_diff_m"] <= 0.05 and not check["floor_relation_mismatches"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=4100, help="Seed of the first house.")
    parser.add_argument("--houses", type=int, default=4, help="Houses, 2–3 floors.")
    parser.add_argument("--episodes", type=int, default=8, help="Episodes per house.")
    parser.add_argument("--inter-floor-share", type=float, default=0.5, help="Wanted share of inter-floor episodes.")
    parser.add_argument("--width", type=int, default=320, help="Image width (px) of the agent's camera.")
    parser.add_argument("--height", type=int, default=240, help="Image height (px).")
    parser.add_argument("--out", type=Path, default=Path("out/bench_hm3d_layout"),
                        help="Folder: data/ (the HM3D-layout export), hm3d/ (the batch run), episodes.jsonl.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    logging.getLogger("aerrnav").setLevel(logging.ERROR)
    figures, checks, _ = run_benchmark(args.out, args.seed, args.houses, args.episodes, args.inter_floor_share,
                                       args.width, args.height)
    report(figures, checks)


if __name__ == "__main__":
    main()
