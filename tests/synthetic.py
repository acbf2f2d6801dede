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


def clutter_scene(items: tuple[str, ...], two_storeys: bool = False) -> Scene:
    """A 6 m x 6 m room (two slabs when `two_storeys`) holding stair-like distractors, no stairs.

    items: 'shelf' (a bookcase: shelves every 0.35 m up to 1.8 m), 'step' (one 0.15 m
    threshold step), 'bed' (a 0.5 m box), 'table' (a 0.75 m top on legs), 'sofa' (seat
    0.42 m, arms 0.62 m, back 0.85 m), 'boxes' (a row of crates stepping 0.2 m, 0.45 m).
    """
    b = MeshBuilder()
    grey, wood = (200, 200, 200), (150, 110, 80)
    size = 6.0
    b.add(Box((0, 0, -0.15), (size, size, 0.0), grey), 1)
    top = 2 * STOREY_M if two_storeys else STOREY_M
    for rect in ((-0.1, -0.1, size + 0.1, 0), (-0.1, size, size + 0.1, size + 0.1), (-0.1, 0, 0, size),
                 (size, 0, size + 0.1, size)):
        b.add(Box((rect[0], rect[1], 0.0), (rect[2], rect[3], top), grey), 3)
    if two_storeys:
        b.add(Box((0, 0, STOREY_M - 0.15), (size, size, STOREY_M), grey), 2)
    b.add(Box((-0.1, -0.1, top), (size + 0.1, size + 0.1, top + 0.15), grey), 4)
    parts = {
        "shelf": [Box((0.2, 4.0, 0.0), (0.25, 5.2, 1.8), wood), Box((0.55, 4.0, 0.0), (0.6, 5.2, 1.8), wood)]
        + [Box((0.2, 4.0, z), (0.6, 5.2, z + 0.03), wood) for z in (0.05, 0.4, 0.75, 1.1, 1.45, 1.77)],
        "step": [Box((2.0, 0.2, 0.0), (3.0, 0.5, 0.15), wood)],
        "bed": [Box((3.5, 3.5, 0.0), (5.5, 5.1, 0.5), wood)],
        "table": [Box((2.0, 2.5, 0.72), (3.2, 3.3, 0.75), wood)]
        + [Box((x, y, 0.0), (x + 0.05, y + 0.05, 0.72), wood) for x in (2.0, 3.15) for y in (2.5, 3.25)],
        "sofa": [Box((4.0, 0.3, 0.0), (5.8, 1.0, 0.42), wood), Box((4.0, 0.1, 0.0), (5.8, 0.3, 0.85), wood),
                 Box((3.8, 0.1, 0.0), (4.0, 1.0, 0.62), wood), Box((5.8, 0.1, 0.0), (6.0, 1.0, 0.62), wood)],
        "boxes": [Box((0.5, 1.0, 0.0), (1.5, 1.4, 0.2), wood), Box((0.5, 1.4, 0.0), (1.5, 1.8, 0.45), wood)],
    }
    for item in items:
        for part in parts[item]:
            b.add(part, 7)
    vertices, triangles, colors, ids = b.build()
    instances = {1: InstanceInfo("floor", 0), 2: InstanceInfo("floor", 1), 3: InstanceInfo("wall", None),
                 4: InstanceInfo("ceiling", 0), 7: InstanceInfo("furniture", 0)}
    floors = [Floor(0, 0.0, STOREY_M)] + ([Floor(1, STOREY_M, STOREY_M)] if two_storeys else [])
    return Scene("clutter", vertices, triangles, colors, ids, instances, [], floors, [], [], {})


def visible_up_facing_points(scene: Scene, n_points: int = 400_000, seed: int = 0):
    """Points sampled on the scene's up-facing faces that are not covered by other geometry.

    Faces coincident with the underside of other geometry (wall tops under a slab) and faces
    with nothing above them (the roof) are dropped: a camera inside could never see them.
    """
    import numpy as np
    import open3d as o3d
    from aerrnav.datasets.mesh_sampling import sample_surface_points

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(scene.vertices_world),
                                     o3d.utility.Vector3iVector(scene.triangles))
    mesh.compute_triangle_normals()
    normals = np.asarray(mesh.triangle_normals)
    up = normals[:, 2] > 0.9
    points, _ = sample_surface_points(scene.vertices_world, scene.triangles[up], n_points, seed)
    raycasting = o3d.t.geometry.RaycastingScene()
    raycasting.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    rays = np.hstack([points + np.array([0.0, 0.0, 0.002]), np.tile([0.0, 0.0, 1.0], (n_points, 1))]).astype(np.float32)
    hits = raycasting.cast_rays(o3d.core.Tensor(rays))
    t_hit, normal_z = hits["t_hit"].numpy(), hits["primitive_normals"].numpy()[:, 2]
    # Hidden: covered within 5 cm, or inside a solid (the ray leaves through an up-facing face).
    # Outdoors: nothing above (the roof's top).
    return points[(t_hit > 0.05) & np.isfinite(t_hit) & (normal_z < 0.5)]
