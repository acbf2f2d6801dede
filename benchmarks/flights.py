"""Whole flights on recorded surveys (issue 18): every staircase with both entries and its treads.

    .venv/bin/python benchmarks/flights.py --seed 4200 --houses 8

Each generated house (2–3 floors) is surveyed by the privileged walker at 320×240 (the frames
`aerr-nav record` writes) and mapped with the true poses frame by frame, as `aerr-nav map` does
(`map_sequence`: `Mapper.step`, then `Mapper.join_flights` on the finished map). Every true
staircase is scored twice in the same run, on the detections before the join (the reference:
the per-frame mapper's own) and after it:

- found: a detection between the right floors has an entry within 0.5 m of a true one;
- both entries: one detection has both, each within 0.5 m of the true ones;
- tread coverage: that detection's treads over the flight's (risers − 1, landings counted as
  the detector counts them: one tread each), capped at 1;
- parts: detections whose cells fall on the flight's footprint.

With `--off-flight-frames` only the frames taken standing on a floor level are mapped (the
frames on the flights and their landings are dropped): each flight is then seen from its two
floors, from below and from above, and never walked, which is what the join is for.

The last printed line is one JSON object with the figures and the after/before ratios.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

ENTRY_MATCH_M = 0.5  # a detected entry within this of the true one matches (m)
ON_FLOOR_M = 0.05  # feet this close to a floor's height stand on that floor (m)


def _true_floor_of(scene, mapper, floor_id: int | None) -> int | None:
    if floor_id is None:
        return None
    z = mapper.floor_registry.get(floor_id).z_m
    return min(scene.floors, key=lambda f: abs(f.z_m - z)).index


def _on_footprint(truth, det, frame) -> bool:
    """Whether any of the detection's cells lies on one of the flight's rectangles (0.1 m margin)."""
    xy = frame.xy_from_ij(det.cells_ij[:, 0], det.cells_ij[:, 1]).reshape(-1, 2)
    for x0, y0, x1, y1 in truth.footprint_rects_xy:
        if ((xy[:, 0] >= x0 - 0.1) & (xy[:, 0] <= x1 + 0.1) & (xy[:, 1] >= y0 - 0.1) & (xy[:, 1] <= y1 + 0.1)).any():
            return True
    return False


def score_flight(scene, mapper, truth, stairs) -> dict[str, Any]:
    """One true staircase against a list of detections (module docstring)."""
    frame = mapper.surfaces.frame
    parts = [d for d in stairs if _on_footprint(truth, d, frame)]
    best: dict[str, Any] = {"found": False, "both_entries": False, "tread_coverage": 0.0, "parts": len(parts)}
    n_true = max(1, truth.n_risers - 1)
    for det in stairs:
        floors = (_true_floor_of(scene, mapper, det.lower_floor_id), _true_floor_of(scene, mapper, det.upper_floor_id))
        if floors[0] not in (None, truth.floors[0]) or floors[1] not in (None, truth.floors[1]):
            continue
        near = [e is not None and float(np.linalg.norm(np.subtract(e[:2], t[:2]))) <= ENTRY_MATCH_M
                for e, t in ((det.bottom_entry_xyz_m, truth.bottom_entry_xyz), (det.top_entry_xyz_m, truth.top_entry_xyz))]
        if not any(near):
            continue
        coverage = min(1.0, det.n_treads / n_true)
        both = all(near) and floors == tuple(truth.floors)
        if (both, coverage) > (best["both_entries"], best["tread_coverage"]):
            best |= {"found": True, "both_entries": both, "tread_coverage": coverage}
    return best


def on_a_floor(scene, foot_z_m: float) -> bool:
    """Whether feet at `foot_z_m` stand on one of the scene's floor levels (not on a flight or landing)."""
    return any(abs(foot_z_m - f.z_m) <= ON_FLOOR_M for f in scene.floors)


def survey_and_map(seed: int, survey_steps: int, off_flight_frames: bool = False,
                   axis_from_tread_edges: bool = False) -> dict[str, Any]:
    """Survey one house, map it (with `off_flight_frames`, only the frames standing on a floor), and
    score its staircases before and after joining flights."""
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import SimConfig
    from aerrnav.datasets.survey import SurveyConfig, record_survey
    from aerrnav.mapping3d.mapper import Mapper, MapperConfig
    from aerrnav.mapping3d.stairs import StairConfig

    logging.getLogger("aerrnav").setLevel(logging.WARNING)
    scene = generate_house(seed, HouseConfig(n_floors=(2, 3)))
    mapper = Mapper(MapperConfig(stairs=StairConfig(axis_from_tread_edges=axis_from_tread_edges)))
    t0, frames, dropped = time.perf_counter(), 0, 0
    for obs in record_survey(scene, SimConfig(width_px=320, height_px=240), SurveyConfig(max_steps=survey_steps, seed=seed),
                             seed):
        if off_flight_frames and not on_a_floor(scene, float(obs.pose.xyz_array()[2])):
            dropped += 1
            continue
        mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
        frames += 1
    before = list(mapper.stairs)
    joined = mapper.join_flights()
    flights = []
    for truth in scene.stairs:
        flights.append({"kind": truth.kind, "floors": list(truth.floors), "risers": truth.n_risers,
                        "before": score_flight(scene, mapper, truth, before),
                        "after": score_flight(scene, mapper, truth, mapper.stairs)})
    return {"seed": seed, "frames": frames, "frames_off_floor_dropped": dropped, "floors_true": len(scene.floors), "floors_found": len(mapper.floors),
            "detections_before": len(before), "detections_after": len(mapper.stairs), "parts_joined": joined,
            "flights": flights, "wall_s": round(time.perf_counter() - t0, 1)}


def summarise(houses: list[dict[str, Any]], stage: str) -> dict[str, float]:
    """Shares over every true staircase of the houses, for `stage` 'before' or 'after' the join."""
    flights = [f[stage] for h in houses for f in h["flights"]]
    n = max(1, len(flights))
    return {"found": sum(bool(f["found"]) for f in flights) / n,
            "both_entries": sum(bool(f["both_entries"]) for f in flights) / n,
            "tread_coverage": float(np.mean([f["tread_coverage"] for f in flights])) if flights else 0.0,
            "one_part": sum(f["parts"] == 1 for f in flights) / n}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=4200, help="Seed of the first house.")
    parser.add_argument("--houses", type=int, default=8, help="Houses surveyed.")
    parser.add_argument("--survey-steps", type=int, default=2000, help="Step budget of each survey.")
    parser.add_argument("--workers", type=int, default=2, help="Processes.")
    parser.add_argument("--axis-from-tread-edges", action="store_true",
                        help="StairConfig.axis_from_tread_edges: entries on the line square to the treads' long sides.")
    parser.add_argument("--off-flight-frames", action="store_true",
                        help="Map only the frames standing on a floor level: flights seen from both floors, never walked.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    seeds = [args.seed + k for k in range(args.houses)]
    with ProcessPoolExecutor(args.workers) as pool:
        houses = list(pool.map(survey_and_map, seeds, [args.survey_steps] * len(seeds),
                               [args.off_flight_frames] * len(seeds), [args.axis_from_tread_edges] * len(seeds)))
    for h in houses:
        for f in h["flights"]:
            b, a = f["before"], f["after"]
            print(f"house {h['seed']} {f['kind']:8s} floors {f['floors']} {f['risers']} risers: "
                  f"before found {b['found']} both {b['both_entries']} treads {b['tread_coverage']:.2f} parts {b['parts']}; "
                  f"after found {a['found']} both {a['both_entries']} treads {a['tread_coverage']:.2f} parts {a['parts']}")
        print(f"house {h['seed']}: {h['frames']} frames ({h['frames_off_floor_dropped']} off a floor dropped), floors {h['floors_found']}/{h['floors_true']}, "
              f"{h['detections_before']} -> {h['detections_after']} detections ({h['parts_joined']} joined), {h['wall_s']} s")
    before, after = summarise(houses, "before"), summarise(houses, "after")
    figures: dict[str, Any] = {
        "houses": len(houses), "off_flight_frames": args.off_flight_frames,
        "axis_from_tread_edges": args.axis_from_tread_edges, "staircases": sum(len(h["flights"]) for h in houses),
        "floor_count_accuracy": float(np.mean([h["floors_found"] == h["floors_true"] for h in houses])),
        "parts_joined": sum(int(h["parts_joined"]) for h in houses),
        "before": before, "after": after,
        "both_entries_ratio": after["both_entries"] / before["both_entries"] if before["both_entries"] else None,
        "tread_coverage_ratio": after["tread_coverage"] / before["tread_coverage"] if before["tread_coverage"] else None,
    }
    print(f"{figures['staircases']} staircases: found {before['found']:.2f} -> {after['found']:.2f}, both entries "
          f"{before['both_entries']:.2f} -> {after['both_entries']:.2f}, tread coverage {before['tread_coverage']:.2f} -> "
          f"{after['tread_coverage']:.2f}, one detection {before['one_part']:.2f} -> {after['one_part']:.2f} "
          f"(before -> after joining flights)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
