"""ObjectNav episode generation on a scene: goal view points, geodesic distances, floor relation.

A goal's view points are walkable cells within `view_point_radius_m` (in the ground
plane) of the object's bounding box, on the object's floor, from whose camera the
object is visible (a ray to one of its sample points hits it first). Starts are drawn
on floor cells (not stairs) of the goals' connected component, with the requested share
of starts on another floor than the nearest goal view point.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from aerrnav.datasets.episode import Episode, ObjectGoal, ViewPoint
from aerrnav.datasets.furniture import HM3D_CATEGORIES
from aerrnav.datasets.simulator import EmbeddedSim
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

log = logging.getLogger(__name__)


class EpisodeGenConfig(BaseModel):
    """How episodes are drawn from a scene."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    episodes_per_scene: int = Field(10, gt=0, description="Episodes drawn per scene.")
    categories: tuple[str, ...] = Field(HM3D_CATEGORIES, description="Goal categories (HM3D's six by default).")
    min_geodesic_m: float = Field(1.5, ge=0, description="Shortest allowed start -> goal geodesic distance (m).")
    max_geodesic_m: float = Field(40.0, gt=0, description="Longest allowed start -> goal geodesic distance (m).")
    inter_floor_share: float | None = Field(
        0.5, ge=0, le=1, description="Wanted share of inter-floor episodes (None: as the starts fall)."
    )
    view_point_radius_m: float = Field(1.0, gt=0, description="View points lie within this of the object (m).")
    view_point_spacing_m: float = Field(0.1, gt=0, description="Grid spacing of the stored view points (m).")
    visibility_samples: int = Field(12, gt=0, description="Sample points on an object for the visibility rays.")
    start_floor_tolerance_m: float = Field(0.05, ge=0, description="Starts lie this close to a floor level (m).")

    @model_validator(mode="after")
    def _geodesic_range_is_ordered(self) -> EpisodeGenConfig:
        if self.min_geodesic_m > self.max_geodesic_m:
            raise ValueError(f"min_geodesic_m {self.min_geodesic_m} > max_geodesic_m {self.max_geodesic_m}")
        return self


@dataclass(frozen=True)
class GoalIndex:
    """One instance's goal with its view-point node ids."""

    goal: ObjectGoal
    nodes: NDArray[np.int64]


def goal_view_points(sim: EmbeddedSim, instance_id: int, config: EpisodeGenConfig,
                     rng: np.random.Generator) -> GoalIndex | None:
    """View points of one instance, or None when no walkable cell sees it."""
    scene, graph = sim.scene, sim.navgraph
    info = scene.instances[instance_id]
    tri = scene.triangles[scene.triangle_instance_ids == instance_id]
    if len(tri) == 0:
        return None
    points = scene.vertices_world[np.unique(tri.ravel())]
    lo, hi = points.min(axis=0), points.max(axis=0)
    xy = graph.node_xyz[:, :2]
    d_box = np.hypot(np.maximum(0, np.maximum(lo[0] - xy[:, 0], xy[:, 0] - hi[0])),
                     np.maximum(0, np.maximum(lo[1] - xy[:, 1], xy[:, 1] - hi[1])))
    floor_z = scene.floors[info.floor].z_m if scene.floors and info.floor is not None else lo[2]
    near = (d_box <= config.view_point_radius_m) & (np.abs(graph.node_xyz[:, 2] - floor_z) <= 0.05)
    # Keep one cell per view_point_spacing_m square.
    step = max(1, round(config.view_point_spacing_m / graph.cell_m))
    ij = np.floor((xy - graph.origin_xy) / graph.cell_m).astype(np.int64)
    near &= (ij[:, 0] % step == 0) & (ij[:, 1] % step == 0)
    candidates = np.flatnonzero(near)
    if candidates.size == 0:
        return None
    # Visibility: rays from the camera to sample points on the object (triangle centroids).
    centroids = scene.vertices_world[tri].mean(axis=1)
    samples = centroids[rng.choice(len(centroids), min(config.visibility_samples, len(centroids)), replace=False)]
    cams = graph.node_xyz[candidates] + np.array([0.0, 0.0, sim.config.body.camera_height_m])
    directions = samples[None, :, :] - cams[:, None, :]
    rays = np.concatenate([np.repeat(cams, len(samples), axis=0), directions.reshape(-1, 3)], axis=1).astype(np.float32)
    t_hit, prim = sim.raycaster.cast(rays)
    hit_ids = np.concatenate([scene.triangle_instance_ids, [0]])[prim]
    visible = ((hit_ids == instance_id) & (t_hit <= 1.0 + 1e-3)).reshape(len(candidates), len(samples))
    seen = visible.any(axis=1)
    # Farther than the sensor's range does not count as seen.
    dist = np.linalg.norm(directions, axis=2).min(axis=1)
    nodes = candidates[seen & (dist <= sim.config.max_depth_m)]
    if nodes.size == 0:
        return None
    center = (lo + hi) / 2
    view_points = tuple(
        ViewPoint(tuple(float(v) for v in graph.node_xyz[n]),
                  math.atan2(center[1] - graph.node_xyz[n, 1], center[0] - graph.node_xyz[n, 0]),
                  float(visible[np.searchsorted(candidates, n)].mean()))
        for n in nodes
    )  # fmt: skip
    goal = ObjectGoal(instance_id, info.category, tuple(float(v) for v in center), view_points, info.name, info.floor)
    return GoalIndex(goal, nodes.astype(np.int64))


def generate_episodes(sim: EmbeddedSim, config: EpisodeGenConfig, seed: int, scene_id: str) -> list[Episode]:
    """Episodes for one scene (deterministic in `seed`)."""
    rng = np.random.default_rng(seed)
    scene, graph = sim.scene, sim.navgraph
    by_category: dict[str, list[GoalIndex]] = {}
    for category in config.categories:
        for instance_id in scene.instances_of(category):
            index = goal_view_points(sim, instance_id, config, rng)
            if index is not None:
                by_category.setdefault(category, []).append(index)
    if not by_category:
        log.warning("scene %s: no reachable goal of categories %s", scene.name, config.categories)
        return []
    floors_z = np.array([f.z_m for f in scene.floors]) if scene.floors else np.array([0.0])
    on_floor = np.min(np.abs(graph.node_xyz[:, 2:3] - floors_z[None, :]), axis=1) <= config.start_floor_tolerance_m
    node_floor = np.array([scene.floor_of_height(z) for z in floors_z])[
        np.argmin(np.abs(graph.node_xyz[:, 2:3] - floors_z[None, :]), axis=1)]

    fields: dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]] = {}
    for category, goals in by_category.items():
        per_goal = np.stack([graph.distance_field(g.nodes)[0] for g in goals])  # (G, N)
        fields[category] = (per_goal.min(axis=0), per_goal.argmin(axis=0))

    # Start candidates per category and floor relation (True = inter-floor).
    pools: dict[tuple[str, bool], NDArray[np.int64]] = {}
    for category, (dist, nearest) in fields.items():
        goal_floor = np.array([g.goal.floor if g.goal.floor is not None else -1 for g in by_category[category]])
        ok = on_floor & np.isfinite(dist) & (dist >= config.min_geodesic_m) & (dist <= config.max_geodesic_m)
        inter = node_floor != goal_floor[nearest]
        pools[(category, True)] = np.flatnonzero(ok & inter)
        pools[(category, False)] = np.flatnonzero(ok & ~inter)

    episodes: list[Episode] = []
    categories = sorted(by_category)
    want_inter = config.inter_floor_share if len(scene.floors) > 1 else None
    attempts = 0
    while len(episodes) < config.episodes_per_scene and attempts < 50 * config.episodes_per_scene:
        attempts += 1
        # Categories in turn (balanced); the floor relation the running share asks for takes
        # precedence, so a category without such starts yields to the next one that has them.
        turn = categories[len(episodes) % len(categories):] + categories[: len(episodes) % len(categories)]
        relations = [True, False]
        if want_inter is not None:
            n_inter = sum(bool(e.inter_floor) for e in episodes)
            inter_wanted = n_inter < want_inter * (len(episodes) + 1) - 1e-9
            relations = [inter_wanted, not inter_wanted]
        choice = next(((c, r) for r in relations for c in turn if pools[(c, r)].size), None)
        if choice is None:
            break
        category = choice[0]
        dist, nearest = fields[category]
        goals = by_category[category]
        candidates = pools[choice]
        node = int(rng.choice(candidates))
        start = graph.node_xyz[node]
        k = int(nearest[node])
        nearest_goal = goals[k].goal
        episodes.append(Episode(
            episode_id=f"{scene.name}_{len(episodes):03d}", scene_id=scene_id,
            start_xyz_world=(float(start[0]), float(start[1]), float(start[2])),
            start_yaw_rad=float(rng.uniform(-math.pi, math.pi)), object_category=category,
            goals=tuple(g.goal for g in goals), geodesic_distance_m=float(dist[node]),
            euclidean_distance_m=float(np.linalg.norm(np.array(nearest_goal.position_world) - start)),
            closest_goal_object_id=nearest_goal.object_id, start_floor=int(node_floor[node]),
            goal_floor=nearest_goal.floor, inter_floor=bool(node_floor[node] != nearest_goal.floor),
        ))  # fmt: skip
    if len(episodes) < config.episodes_per_scene:
        log.warning("scene %s: only %d of %d episodes could be drawn", scene.name, len(episodes), config.episodes_per_scene)
    return episodes
