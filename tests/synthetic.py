"""Synthetic test scenes: two slabs joined by one staircase, walls around (world frame, m)."""

from __future__ import annotations

from aerrnav.datasets.meshes import Box, MeshBuilder
from aerrnav.datasets.scene import Floor, InstanceInfo, Scene, Staircase
from aerrnav.datasets.stairs_geometry import StairSpec, layout_stairs

STOREY_M = 2.8


def staircase_scene(kind: str = "straight", riser_m: float = 0.175, tread_m: float = 0.28, width_m: float = 1.0,
                    with_stairs: bool = True) -> Scene:
    """A 6 m x 9 m two-storey box whose stair bay is the whole building (bay frame = world)."""
    n = round(STOREY_M / riser_m)
    spec = StairSpec(kind, n, STOREY_M / n, tread_m, width_m)
    layout = layout_stairs(spec)
    width, depth = 6.0, max(9.0, layout.bay_length_m + 0.5)
    b = MeshBuilder()
    grey, wood = (200, 200, 200), (150, 110, 80)
    b.add(Box((0, 0, -0.15), (width, depth, 0.0), grey), 1)
    holes = layout.opening
    # Upper slab around the opening(s): strips either side in x and y of each hole's bounding box.
    x0 = min(r[0] for r in holes)
    x1 = max(r[2] for r in holes)
    y0 = min(r[1] for r in holes)
    y1 = max(r[3] for r in holes)
    for rect in ((0, 0, width, y0), (0, y1, width, depth), (0, y0, x0, y1), (x1, y0, width, y1)):
        b.add(Box((rect[0], rect[1], STOREY_M - 0.15), (rect[2], rect[3], STOREY_M), grey), 2)
    for rect in ((-0.1, -0.1, width + 0.1, 0), (-0.1, depth, width + 0.1, depth + 0.1), (-0.1, 0, 0, depth),
                 (width, 0, width + 0.1, depth)):
        b.add(Box((rect[0], rect[1], 0.0), (rect[2], rect[3], 2 * STOREY_M), grey), 3)
    b.add(Box((-0.1, -0.1, 2 * STOREY_M), (width + 0.1, depth + 0.1, 2 * STOREY_M + 0.15), grey), 4)
    instances = {1: InstanceInfo("floor", 0), 2: InstanceInfo("floor", 1), 3: InstanceInfo("wall", None),
                 4: InstanceInfo("ceiling", 1)}
    stairs = []
    if with_stairs:
        for rect, top in layout.steps:
            b.add(Box((rect[0], rect[1], 0.0), (rect[2], rect[3], top), wood), 5)
        for rect in layout.rails:
            b.add(Box((rect[0], rect[1], STOREY_M), (rect[2], rect[3], STOREY_M + 1.0), wood), 6)
        for rect in layout.dividers:
            b.add(Box((rect[0], rect[1], 0.0), (rect[2], rect[3], STOREY_M + 1.0), wood), 6)
        instances |= {5: InstanceInfo("stairs", 0), 6: InstanceInfo("railing", 1)}
        stairs.append(Staircase(0, kind, (0, 1), layout.flights_and_landings, (*layout.bottom_entry_uv, 0.0),
                                (*layout.top_entry_uv, STOREY_M), spec.riser_m, tread_m, width_m, n))
    vertices, triangles, colors, ids = b.build()
    return Scene(f"stairs_{kind}", vertices, triangles, colors, ids, instances, [],
                 [Floor(0, 0.0, STOREY_M), Floor(1, STOREY_M, STOREY_M)], stairs, [], {})
