"""Floor levels of a mesh scene from its walkable surfaces, and what follows from them.

A scene loaded from a mesh (HM3D, MP3D, any PLY/OBJ/GLB without our sidecar) knows no
floors. Its walkable graph does know where the agent can stand: a floor level is a height
where a large walkable area lies under a roof. The walkable cells' heights (`NavGraph.node_xyz`)
are binned and levels taken greedily by area with a minimum separation, by the same rule the
mapper segments its floors with (`mapping3d.floors.find_levels`): stair treads and landings
lie within a storey of a larger level and are suppressed, and furniture tops are small. Only
cells with geometry above them (within `ceiling_search_m`) count, so a roof or a balcony
railing top is no floor; a scene with no covered cell at all (an open-air test mesh) uses
every cell.

`complete_scene_levels` gives a floorless scene its floors, each instance its floor (from
its lowest point) and, where instances carry region ids (HM3D), one room per region: the
convex hull of its instances in the ground plane, type "unknown" (HM3D names no room types).
`with_floor_relation` gives an episode loaded without floors (the official files) its start
floor, goal floor and floor relation: the floors of its start and of the goal view point
nearest to it along the walkable graph, as generated episodes define them.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import replace

import numpy as np
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.navgraph import NavGraph
from aerrnav.datasets.scene import Floor, Room, Scene
from aerrnav.mapping3d.floors import FloorConfig, levels_from_surfaces
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

log = logging.getLogger(__name__)

UNKNOWN_ROOM_TYPE = "unknown"


class FloorLevelConfig(BaseModel):
    """How floor levels are found on a scene's walkable graph."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    bin_m: float = Field(0.05, gt=0, description="Height bin of the walkable-area histogram (m).")
    min_floor_area_m2: float = Field(2.5, gt=0, description="Walkable area a level needs (m²), as the mapper's.")
    min_separation_m: float = Field(2.0, gt=0, description="Closest two floor levels may be (m); storeys are 2.6–3.2 m.")
    ceiling_search_m: float = Field(10.0, gt=0, description="Geometry this far above a cell makes it indoors (m).")
    instance_tolerance_m: float = Field(0.1, ge=0, description="An object whose lowest point is this close "
                                        "above a floor (or anywhere higher) is on it (m).")


def floor_heights(z_m: NDArray[np.float64], cell_area_m2: float, config: FloorLevelConfig) -> list[tuple[float, float]]:
    """(z_m, area_m2) of the floor levels among walkable cells at heights `z_m`, lowest first."""
    z = np.asarray(z_m, dtype=np.float64).reshape(-1)
    if z.size == 0:
        return []
    lo = float(np.floor(z.min() / config.bin_m)) * config.bin_m
    k = np.floor((z - lo) / config.bin_m + 1e-9).astype(np.int64)
    n_bins = int(k.max()) + 1
    counts = np.bincount(k, minlength=n_bins).astype(np.float64)
    z_sum = np.bincount(k, weights=z, minlength=n_bins)
    z_of_bin = lo + (np.arange(n_bins) + 0.5) * config.bin_m
    mapper = FloorConfig(min_floor_area_m2=config.min_floor_area_m2, min_separation_m=config.min_separation_m)
    levels = levels_from_surfaces(counts * cell_area_m2, z_sum, counts, z_of_bin, config.bin_m, mapper)
    return sorted(levels)


def free_height_above_m(points_xyz: NDArray[np.float64], raycasting) -> NDArray[np.float32]:
    """(N,) distance (m) from 1 cm above each point straight up to the first geometry (inf: none)."""
    import open3d as o3d

    rays = np.zeros((len(points_xyz), 6), np.float32)
    rays[:, :3] = points_xyz + np.array([0.0, 0.0, 0.01])
    rays[:, 5] = 1.0
    hits = raycasting.cast_rays(o3d.core.Tensor(rays))  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
    return hits["t_hit"].numpy()


def covered_cells(node_xyz: NDArray[np.float64], raycasting, search_m: float) -> NDArray[np.bool_]:
    """(N,) whether a ray straight up from each walkable cell hits geometry within `search_m`."""
    return free_height_above_m(node_xyz, raycasting) <= search_m


def floors_from_navgraph(navgraph: NavGraph, raycasting, config: FloorLevelConfig | None = None) -> list[Floor]:
    """The scene's floors (indices from the lowest, 0) from its walkable graph (module docstring)."""
    config = config or FloorLevelConfig()
    if navgraph.n_nodes == 0:
        return []
    covered = covered_cells(navgraph.node_xyz, raycasting, config.ceiling_search_m)
    z = navgraph.node_xyz[covered, 2] if covered.any() else navgraph.node_xyz[:, 2]
    levels = floor_heights(z, navgraph.cell_m**2, config)
    heights = [z_m for z_m, _ in levels]
    storeys = list(np.diff(heights)) if len(heights) > 1 else []
    # The top storey repeats the one below it; a single storey spans floor to ceiling.
    top = storeys[-1] if storeys else _ceiling_height(navgraph, raycasting, heights, config)
    return [Floor(i, float(z_m), float(s)) for i, (z_m, s) in enumerate(zip(heights, [*storeys, top], strict=True))]


def _ceiling_height(navgraph: NavGraph, raycasting, heights: list[float], config: FloorLevelConfig) -> float:
    """Median free height above the cells of a single floor (m), or `min_separation_m` when open."""
    if not heights:
        return config.min_separation_m
    on_floor = navgraph.node_xyz[np.abs(navgraph.node_xyz[:, 2] - heights[0]) <= config.bin_m]
    t_hit = free_height_above_m(on_floor, raycasting)
    t_hit = t_hit[t_hit <= config.ceiling_search_m]
    return float(np.median(t_hit)) if t_hit.size else config.min_separation_m


def instance_floors(scene: Scene, tolerance_m: float) -> dict[int, int]:
    """Floor index of every instance with triangles: the floor its lowest point stands on."""
    if not scene.floors or scene.triangles.size == 0:
        return {}
    z_low = scene.vertices_world[scene.triangles, 2].min(axis=1)
    ids = scene.triangle_instance_ids
    present = np.unique(ids[ids > 0])
    lowest = np.full(int(ids.max(initial=0)) + 1, np.inf)
    np.minimum.at(lowest, ids, z_low)
    return {int(i): scene.floor_of_height(float(lowest[i]), tolerance_m) for i in present}


def rooms_from_regions(scene: Scene) -> list[Room]:
    """One room per region id of the instances (HM3D regions): the xy convex hull of its instances'
    triangles, on the floor most of its instances are on."""
    from scipy.spatial import ConvexHull, QhullError

    members: dict[int, list[int]] = {}
    for instance_id, info in scene.instances.items():
        if info.room_id is not None:
            members.setdefault(info.room_id, []).append(instance_id)
    rooms = []
    for region, instance_ids in sorted(members.items()):
        mask = np.isin(scene.triangle_instance_ids, instance_ids)
        xy = scene.vertices_world[np.unique(scene.triangles[mask]), :2]
        floors = Counter(f for i in instance_ids if (f := scene.instances[i].floor) is not None)
        if len(xy) < 3 or not floors:
            continue
        try:
            hull = ConvexHull(xy)
        except QhullError:  # collinear points: no area
            continue
        polygon = tuple((round(float(x), 4), round(float(y), 4)) for x, y in xy[hull.vertices])  # counter-clockwise
        rooms.append(Room(region, floors.most_common(1)[0][0], UNKNOWN_ROOM_TYPE, polygon))
    return rooms


def complete_scene_levels(scene: Scene, navgraph: NavGraph, raycasting,
                          config: FloorLevelConfig | None = None) -> None:
    """Give a scene without floors its floors, instance floors and region rooms (in place).

    A scene that has floors (a generated house, a sidecar bundle) is left exactly as it is.
    """
    if scene.floors:
        return
    config = config or FloorLevelConfig()
    scene.floors = floors_from_navgraph(navgraph, raycasting, config)
    floors = instance_floors(scene, config.instance_tolerance_m)
    scene.instances = {k: info if info.floor is not None or k not in floors else replace(info, floor=floors[k])
                       for k, info in scene.instances.items()}
    if not scene.rooms:
        scene.rooms = rooms_from_regions(scene)
    log.info("%s: %d floors from the walkable surfaces at z = %s m, %d rooms from regions", scene.name,
             len(scene.floors), [round(f.z_m, 2) for f in scene.floors], len(scene.rooms))


def with_floor_relation(episode: Episode, scene: Scene, navgraph: NavGraph, start_snap_m: float = 0.3) -> Episode:
    """`episode` with `start_floor`, `goal_floor` and `inter_floor` filled in when its floor relation is
    unknown and the scene has floors (module docstring); otherwise `episode` itself. Without a path
    to any view point, the one nearest in 3D decides."""
    view_points = np.array([vp.xyz_world for g in episode.goals for vp in g.view_points], float).reshape(-1, 3)
    start = np.asarray(episode.start_xyz_world, float)
    if episode.inter_floor is not None or not scene.floors or len(view_points) == 0 or not np.isfinite(start).all():
        return episode
    start_node = navgraph.locate(start)
    start_node = start_node if start_node >= 0 else navgraph.nearest_node(start, start_snap_m)
    nodes = navgraph.locate_many(view_points)
    nearest = int(np.argmin(np.linalg.norm(view_points - start, axis=1)))
    if start_node >= 0 and (nodes >= 0).any():
        distance, _ = navgraph.distance_field(np.array([start_node], np.int64))
        along = np.where(nodes >= 0, distance[np.maximum(nodes, 0)], np.inf)
        nearest = int(np.argmin(along)) if np.isfinite(along).any() else nearest
    start_floor = scene.floor_of_height(float(start[2]))
    goal_floor = scene.floor_of_height(float(view_points[nearest, 2]))
    return replace(episode, start_floor=start_floor, goal_floor=goal_floor, inter_floor=start_floor != goal_floor)
