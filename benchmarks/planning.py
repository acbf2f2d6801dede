"""Speed of the planning primitives on an 800 × 800 floor (40 m at 5 cm), the agent's grid size.

    .venv/bin/python benchmarks/planning.py --seed 0

The floor is an office of 4 m rooms whose doors (1 m, one per wall) sit at offsets drawn from
`--seed`. Timed (median of `--repeat` calls, after a warm-up):

    distance_field        full grid, and within 5 m of the source
    shortest_path         1.6 m (same room), across the office (through doors), unreachable
    information_gains     I(f | F) per frontier, a view swept from two poses
    detect_doors          doorways with lintels on the same floor's count layers
    ompl_grid_path        recovery path around a 2 m pillar (RRTConnect, 200 × 200 window)

Reference, measured in the same run: one `cv2.distanceTransform` of the whole grid (a single
C pass over every cell); each figure is also given as a ratio to it. The last printed line is
one JSON object with the figures (ms). Speed was checked by timed assertions in the tests until
a loaded machine failed them; the tests now check only what these calls return.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

N_CELLS = 800
CELL_M = 0.05
ROOM_CELLS = 80  # 4 m rooms
WALL_HALF = 2  # walls 4 cells (0.2 m) thick
DOOR_HALF = 10  # 1 m doors


def median_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def office(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(wall, door) masks [i, j] of the office: wall cells, and the door openings cut in them."""
    rng = np.random.default_rng(seed)
    wall = np.zeros((N_CELLS, N_CELLS), bool)
    door = np.zeros_like(wall)
    for k in range(ROOM_CELLS, N_CELLS, ROOM_CELLS):
        wall[k - WALL_HALF: k + WALL_HALF, :] = True
        wall[:, k - WALL_HALF: k + WALL_HALF] = True
    for k in range(ROOM_CELLS, N_CELLS, ROOM_CELLS):
        for m in range(0, N_CELLS, ROOM_CELLS):
            for rows_first in (True, False):
                c = m + int(rng.integers(DOOR_HALF + WALL_HALF + 2, ROOM_CELLS - DOOR_HALF - WALL_HALF - 2))
                opening = (slice(k - WALL_HALF, k + WALL_HALF), slice(c - DOOR_HALF, c + DOOR_HALF))
                door[opening if rows_first else opening[::-1]] = True
    wall &= ~door
    return wall, door


def main() -> None:
    from aerrnav.mapping3d.doors import DoorConfig, detect_doors
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
    from aerrnav.planning.frontiers import floor_frontiers
    from aerrnav.planning.information import information_gains
    from aerrnav.planning.paths import distance_field, shortest_path
    from aerrnav.planning.recovery import ompl_grid_path

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="Door offsets of the office.")
    parser.add_argument("--repeat", type=int, default=5, help="Timed calls per figure (the median is reported).")
    args = parser.parse_args()

    wall, door = office(args.seed)
    frame = GridFrame((0.0, 0.0), CELL_M, (N_CELLS, N_CELLS))
    inflate = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))  # the 0.18 m body radius, in cells
    traversable = ~cv2.dilate(wall.astype(np.uint8), inflate).astype(bool)
    source = np.array([2.1, 2.1])  # a room's centre
    same_room = np.array([2.1, 3.7])
    far = np.array([37.9, 37.9])  # the opposite corner room
    sealed = traversable.copy()
    sealed[ROOM_CELLS * 5 - WALL_HALF: ROOM_CELLS * 5 + WALL_HALF, :] = False  # a wall across with no door

    reference = median_ms(lambda: cv2.distanceTransform((~wall).astype(np.uint8), cv2.DIST_L2, 5), args.repeat)
    figures = {
        "distance_field_full_ms": median_ms(lambda: distance_field(traversable, frame, source), max(1, args.repeat // 2)),
        "distance_field_5m_ms": median_ms(lambda: distance_field(traversable, frame, source, max_m=5.0), args.repeat),
        "shortest_path_same_room_ms": median_ms(lambda: shortest_path(traversable, frame, source, same_room), args.repeat),
        "shortest_path_across_ms": median_ms(lambda: shortest_path(traversable, frame, source, far), args.repeat),
        "shortest_path_unreachable_ms": median_ms(lambda: shortest_path(sealed, frame, source, far), args.repeat),
    }
    assert shortest_path(sealed, frame, source, far) is None and shortest_path(traversable, frame, source, far) is not None

    layers = FloorLayers(0, 0.0, frame, LayerConfig(), DoorConfig())
    layers.obstacle_counts[wall] = 5
    for yaw in np.arange(0.0, 2 * math.pi, math.pi / 6):  # a look round in one room, one glance from the next
        layers.sweep_view(np.array([14.0, 14.0]), yaw, math.radians(79.0))
    layers.sweep_view(np.array([18.0, 14.0]), 0.0, math.radians(79.0))
    layers.confidence[layers.explored] = 1.0
    layers.value[layers.explored] = 0.3
    frontiers = floor_frontiers(layers)
    gains_ms = median_ms(lambda: information_gains(frontiers, layers), args.repeat)
    figures["information_gain_per_frontier_ms"] = gains_ms / max(1, len(frontiers))

    wall_counts = np.where(wall, 20, 0).astype(np.uint16)
    lintel_counts = np.where(door, 20, 0).astype(np.uint16)
    explored = np.ones_like(wall)
    doors = detect_doors(wall_counts, lintel_counts, explored, frame, floor_id=0)
    figures["detect_doors_ms"] = median_ms(lambda: detect_doors(wall_counts, lintel_counts, explored, frame, 0), args.repeat)

    pillar = np.zeros((200, 200), bool)
    pillar[0, :] = pillar[-1, :] = pillar[:, 0] = pillar[:, -1] = True
    pillar[80:120, 80:120] = True
    room = FloorLayers(0, 0.0, GridFrame((0.0, 0.0), CELL_M, (200, 200)), LayerConfig(), DoorConfig())
    room.obstacle_counts[pillar] = 5
    room.explored[:] = True
    figures["ompl_path_ms"] = median_ms(lambda: ompl_grid_path(room, np.array([3.0, 5.0]), np.array([7.0, 5.0])), args.repeat)

    print(f"office {N_CELLS}×{N_CELLS} cells at {CELL_M} m, seed {args.seed}: {len(frontiers)} frontiers, "
          f"{len(doors)} doors found of {int(door.sum() // (2 * WALL_HALF * 2 * DOOR_HALF))} cut")
    print(f"reference cv2.distanceTransform (whole grid): {reference:.2f} ms")
    for name, ms in figures.items():
        print(f"  {name:36s} {ms:9.2f} ms   {ms / reference:8.1f} × reference")
    out = {"seed": args.seed, "grid_cells": N_CELLS, "frontiers": len(frontiers), "doors_found": len(doors),
           "reference_distance_transform_ms": round(reference, 3)}
    out.update({k: round(v, 3) for k, v in figures.items()})
    out.update({k.replace("_ms", "_ratio_to_reference"): round(v / reference, 2) for k, v in figures.items()})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
