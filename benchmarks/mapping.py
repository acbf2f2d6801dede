"""Benchmark of mapping3d on generated houses explored by the survey walker.

    .venv/bin/python benchmarks/mapping.py --seed 100 --houses 20

Speed (one 3-floor house at 640×480, 5 cm voxels): the full mapping step, TSDF integration
against bare Open3D `VoxelBlockGrid` calls on the same frames in the same run, the last 100
against the first 100 steps of a 500-step run, peak memory. Quality (every house, 320×240
frames of a whole-house survey): stair detection precision/recall, floor count, obstacle-layer
IoU against the true mesh on the observed area, TSDF reconstruction error. The last printed
line is one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import statistics
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

STAIR_MATCH_M = 0.5  # a detected entry within this of the true one matches (m)


def _survey(scene, width_px: int, height_px: int, max_steps: int, seed: int):
    from aerrnav.datasets.simulator import SimConfig
    from aerrnav.datasets.survey import SurveyConfig, record_survey

    return record_survey(scene, SimConfig(width_px=width_px, height_px=height_px),
                         SurveyConfig(max_steps=max_steps, seed=seed), seed)


def speed(seed: int, steps: int) -> dict[str, float]:
    """Mapping-step time, integrate vs bare Open3D, late/early, on a 3-floor house at 640×480."""
    import open3d as o3d
    import open3d.core as o3c
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.mapping3d.mapper import Mapper

    scene = generate_house(seed, HouseConfig(n_floors=(3, 3)))
    mapper = Mapper()
    step_s, ours_s, frames = [], [], []
    for k, obs in enumerate(_survey(scene, 640, 480, steps, seed)):
        if k >= steps:
            break
        t0 = time.perf_counter()
        mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
        step_s.append(time.perf_counter() - t0)
        if k % 5 == 0:
            frames.append((obs.depth_m, obs.K, obs.T_world_cam, obs.rgb))
    # TSDF integration alone: our wrapper vs the bare Open3D calls (tensors made beforehand).
    from aerrnav.mapping3d.tsdf import TsdfFusion

    ours = TsdfFusion(mapper.config.tsdf)
    c = mapper.config.tsdf
    bare = o3d.t.geometry.VoxelBlockGrid(("tsdf", "weight", "color"), (o3c.float32,) * 3, (1, 1, 3), c.voxel_size_m,
                                         c.block_resolution, c.initial_block_count, o3c.Device(c.device))
    bare_s = []
    for depth, K, T, rgb in frames:
        t0 = time.perf_counter()
        ours.integrate(depth, K, T, rgb)
        ours_s.append(time.perf_counter() - t0)
        depth_mm = o3d.t.geometry.Image(o3c.Tensor(np.round(np.clip(depth, 0, c.depth_max_m) * 1000).astype(np.uint16)))
        color = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(rgb)))
        intrinsic, extrinsic = o3c.Tensor(K), o3c.Tensor(np.linalg.inv(T))
        t0 = time.perf_counter()
        blocks = bare.compute_unique_block_coordinates(depth_mm, intrinsic, extrinsic, 1000.0, c.depth_max_m,
                                                       c.trunc_voxel_multiplier)
        bare.integrate(blocks, depth_mm, color, intrinsic, intrinsic, extrinsic, 1000.0, c.depth_max_m,
                       c.trunc_voxel_multiplier)
        bare_s.append(time.perf_counter() - t0)
    n = len(step_s)
    early, late = float(np.mean(step_s[:100])), float(np.mean(step_s[n - 100 :]))
    return {"mapping_step_ms": 1000 * statistics.median(step_s), "mapping_step_p90_ms": 1000 * float(np.percentile(step_s, 90)),
            "integrate_ms": 1000 * statistics.median(ours_s), "open3d_integrate_ms": 1000 * statistics.median(bare_s),
            "integrate_over_open3d": statistics.median(ours_s) / statistics.median(bare_s),
            "late_over_early": late / early, "speed_steps": n,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _true_obstacles(scene, layers, band_m: tuple[float, float], floor_z_m: float) -> np.ndarray:
    """Cells of a floor's grid holding true mesh geometry in the obstacle band above `floor_z_m`."""
    from aerrnav.datasets.mesh_sampling import sample_surface_points
    from aerrnav.mapping3d.grid import accumulate_cells

    z = scene.vertices_world[scene.triangles][:, :, 2]
    near = (z.max(axis=1) >= floor_z_m + band_m[0]) & (z.min(axis=1) <= floor_z_m + band_m[1])
    triangles = scene.triangles[near]
    tri = scene.vertices_world[triangles]
    area = float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    points, _ = sample_surface_points(scene.vertices_world, triangles, int(min(4e6, area * 2500)), seed=0)
    h = points[:, 2] - floor_z_m
    points = points[(h >= band_m[0]) & (h <= band_m[1])]
    i, j, inside = layers.frame.ij_from_xy(points[:, :2])
    counts = np.zeros(layers.frame.shape, np.int32)
    accumulate_cells(counts, i[inside], j[inside])
    return counts > 0


def _match_stairs(scene, mapper) -> tuple[int, int, int]:
    """(true positives among detections, detections, true staircases found)."""
    def true_floor(floor_id):
        if floor_id is None:
            return None
        z = mapper.floor_registry.get(floor_id).z_m
        return min(scene.floors, key=lambda f: abs(f.z_m - z)).index

    matched_truth, tp = set(), 0
    for det in mapper.stairs:
        hit = None
        for k, truth in enumerate(scene.stairs):
            floors = (true_floor(det.lower_floor_id), true_floor(det.upper_floor_id))
            if floors[0] not in (None, truth.floors[0]) or floors[1] not in (None, truth.floors[1]) or floors == (None, None):
                continue
            ends = [(det.bottom_entry_xyz_m, truth.bottom_entry_xyz), (det.top_entry_xyz_m, truth.top_entry_xyz)]
            if any(e is not None and np.linalg.norm(np.subtract(e[:2], t[:2])) <= STAIR_MATCH_M for e, t in ends):
                hit = k
        if hit is not None:
            tp += 1
            matched_truth.add(hit)
    return tp, len(mapper.stairs), len(matched_truth)


def quality_of_house(seed: int, max_steps: int) -> dict[str, float]:
    """Survey one house at 320×240 and score its map."""
    import open3d as o3d
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.mapping3d.mapper import Mapper, MapperConfig

    logging.getLogger("aerrnav").setLevel(logging.WARNING)
    scene = generate_house(seed, HouseConfig(n_floors=(2, 3)))
    mapper = Mapper(MapperConfig(stride_px=2))
    n_frames = 0
    for obs in _survey(scene, 320, 240, max_steps, seed):
        mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
        n_frames += 1
    tp, n_det, found = _match_stairs(scene, mapper)
    inter = union = 0
    for layers in mapper.map:
        true_floor = min(scene.floors, key=lambda f: abs(f.z_m - layers.z_m))
        truth = _true_obstacles(scene, layers, mapper.config.layers.obstacle_band_m, true_floor.z_m)
        mapped = layers.obstacle
        observed = layers.explored | mapped
        inter += int((mapped & truth & observed).sum())
        union += int(((mapped | truth) & observed).sum())
    points, _ = mapper.tsdf.point_cloud()
    raycasting = o3d.t.geometry.RaycastingScene()
    raycasting.add_triangles(o3d.core.Tensor(scene.vertices_world.astype(np.float32)),
                             o3d.core.Tensor(scene.triangles.astype(np.uint32)))
    error = raycasting.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    return {"seed": seed, "frames": n_frames, "floors_true": len(scene.floors), "floors_found": len(mapper.floors),
            "stairs_true": len(scene.stairs), "stairs_detected": n_det, "stairs_tp": tp, "stairs_found": found,
            "obstacle_inter": inter, "obstacle_union": union, "recon_error_m": float(error.mean()),
            "skipped_frames": mapper.frames_skipped}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=100, help="Seed of the first house.")
    parser.add_argument("--houses", type=int, default=20, help="Houses surveyed for the quality figures.")
    parser.add_argument("--episodes", type=int, default=1, help="Surveys per house (one: a survey covers the house).")
    parser.add_argument("--survey-steps", type=int, default=2000, help="Step budget of each survey.")
    parser.add_argument("--speed-steps", type=int, default=500, help="Steps of the timed 640×480 run.")
    parser.add_argument("--workers", type=int, default=2, help="Processes for the quality houses.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")

    figures: dict[str, float] = speed(args.seed, args.speed_steps)
    print(f"mapping step {figures['mapping_step_ms']:.1f} ms median (p90 {figures['mapping_step_p90_ms']:.1f}), "
          f"target <= 25; integrate {figures['integrate_ms']:.1f} ms vs bare Open3D {figures['open3d_integrate_ms']:.1f} ms "
          f"(ratio {figures['integrate_over_open3d']:.2f}, target <= 1.3); late/early {figures['late_over_early']:.2f} "
          f"(target <= 1.3); peak RSS {figures['peak_rss_mb']:.0f} MB (target <= 1536)")
    seeds = [args.seed + k for k in range(args.houses) for _ in range(args.episodes)]
    with ProcessPoolExecutor(args.workers) as pool:
        houses = list(pool.map(quality_of_house, seeds, [args.survey_steps] * len(seeds)))
    for h in houses:
        print(f"house {h['seed']}: {h['frames']} frames, floors {h['floors_found']}/{h['floors_true']}, stairs "
              f"{h['stairs_tp']}/{h['stairs_detected']} correct, {h['stairs_found']}/{h['stairs_true']} found, "
              f"obstacle IoU {h['obstacle_inter'] / max(1, h['obstacle_union']):.3f}, recon {100 * h['recon_error_m']:.2f} cm")
    figures |= {
        "houses": len(houses),
        "stair_precision": sum(h["stairs_tp"] for h in houses) / max(1, sum(h["stairs_detected"] for h in houses)),
        "stair_recall": sum(h["stairs_found"] for h in houses) / max(1, sum(h["stairs_true"] for h in houses)),
        "floor_count_accuracy": float(np.mean([h["floors_found"] == h["floors_true"] for h in houses])),
        "obstacle_iou": sum(h["obstacle_inter"] for h in houses) / max(1, sum(h["obstacle_union"] for h in houses)),
        "recon_error_m": float(np.mean([h["recon_error_m"] for h in houses])),
        "stairs_true": sum(h["stairs_true"] for h in houses),
    }
    print(f"stairs: precision {figures['stair_precision']:.3f}, recall {figures['stair_recall']:.3f} "
          f"({figures['stairs_true']} staircases); floor count right on {figures['floor_count_accuracy']:.0%} of houses; "
          f"obstacle IoU {figures['obstacle_iou']:.3f}; reconstruction error {100 * figures['recon_error_m']:.2f} cm")
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()}))


if __name__ == "__main__":
    main()
