"""The walkable graph of a whole building, consistent with the simulator's motion rule.

Recast-style, on a grid of columns (`cell_m`): every up-facing surface found by a
vertical ray is a candidate standing height h; it is *open* when no geometry lies within
the column between h + max_climb and h + body height. Open cells of neighbouring
columns connect when their heights differ by at most max_climb; open cells closer than
the body radius to the edge of the open region (walls, furniture, ledges, stairwell
holes) are removed. What is left are the cells the agent's centre may occupy. The
simulator moves the agent only through connected walkable cells (`try_move`), so a
path in this graph can be walked and vice versa; geodesic distances are Dijkstra
distances on it (3D edge lengths), unreachable = inf.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from aerrnav.datasets.env import AgentBody
from aerrnav.datasets.scene import Scene
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

_NEIGHBOURS = ((1, 0), (0, 1), (1, 1), (1, -1))  # half of the 8-neighbourhood; edges are undirected


class NavGraphConfig(BaseModel):
    """How the walkable graph is built."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cell_m: float = Field(0.05, gt=0, description="Column grid cell (m); Habitat's navmesh uses 0.05.")
    max_slope_deg: float = Field(45.0, gt=0, lt=90, description="Steepest walkable surface (deg).")
    merge_height_m: float = Field(0.1, gt=0, description="Candidate surfaces closer than this in a column merge (m).")
    closed_meshes: bool = Field(
        True, description="Meshes are closed solids: a surface whose next surface above faces up is inside a solid."
    )


@dataclass
class NavGraph:
    """Walkable cells on columns (ix, iy) and levels; node ids index `node_xyz`.

    `heights[l, ix, iy]` is the standing height of level l in that column (nan: none);
    `node_of[l, ix, iy]` its node id (-1: not walkable). Columns are sorted by height.
    """

    origin_xy: NDArray[np.float64]
    cell_m: float
    body: AgentBody
    heights: NDArray[np.float32]
    node_of: NDArray[np.int32]
    node_xyz: NDArray[np.float64]
    graph: sparse.csr_matrix
    component: NDArray[np.int32]
    _tree: cKDTree | None = field(default=None, init=False, repr=False)

    @property
    def n_nodes(self) -> int:
        return int(self.node_xyz.shape[0])

    def column_of(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        """Column indices of (N,2) points and whether they lie on the grid."""
        ij = np.floor((np.asarray(xy, float).reshape(-1, 2) - self.origin_xy) / self.cell_m).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < self.heights.shape[1]) & (ij[:, 1] < self.heights.shape[2])
        return np.clip(ij[:, 0], 0, self.heights.shape[1] - 1), np.clip(ij[:, 1], 0, self.heights.shape[2] - 1), inside

    def locate(self, xyz: NDArray[np.float64], tolerance_m: float | None = None) -> int:
        """Node under a world point: the walkable level of its column closest in height, or -1."""
        tolerance = self.body.max_climb_m + 0.05 if tolerance_m is None else tolerance_m
        # One point: the column in scalar arithmetic (the same floor of the same float64 quotient
        # as `column_of`, without its array overhead; the planners call this per search state).
        x, y = float(xyz[0]), float(xyz[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            return -1
        i = math.floor((x - float(self.origin_xy[0])) / self.cell_m)
        j = math.floor((y - float(self.origin_xy[1])) / self.cell_m)
        if not (0 <= i < self.heights.shape[1] and 0 <= j < self.heights.shape[2]):
            return -1
        nodes = self.node_of[:, i, j]
        dz = np.abs(self.heights[:, i, j] - float(xyz[2]))
        dz = np.where(nodes >= 0, dz, np.inf)
        level = int(np.argmin(dz))
        return int(nodes[level]) if dz[level] <= tolerance else -1

    def locate_many(self, xyz: NDArray[np.float64], tolerance_m: float | None = None) -> NDArray[np.int64]:
        """`locate` of each of (N,3) points at once: node ids, -1 where none."""
        tolerance = self.body.max_climb_m + 0.05 if tolerance_m is None else tolerance_m
        points = np.asarray(xyz, float).reshape(-1, 3)
        i, j, inside = self.column_of(points[:, :2])
        nodes = self.node_of[:, i, j]  # (L, N)
        # float32 differences, as `locate` takes them (a float32 column minus a Python float)
        dz = np.where(nodes >= 0, np.abs(self.heights[:, i, j] - points[:, 2].astype(np.float32)), np.inf)
        level = np.argmin(dz, axis=0)
        columns = np.arange(points.shape[0])
        found = inside & (dz[level, columns] <= tolerance)
        return np.where(found, nodes[level, columns], -1).astype(np.int64)

    def nearest_node(self, xyz: NDArray[np.float64], max_distance_m: float = 0.5) -> int:
        """Closest walkable node to a world point within `max_distance_m` (3D), or -1."""
        if self._tree is None:
            self._tree = cKDTree(self.node_xyz)
        distance, index = self._tree.query(np.asarray(xyz, float), distance_upper_bound=max_distance_m)
        return int(index) if math.isfinite(distance) else -1

    def try_move(self, xyz_from: NDArray[np.float64], xy_to: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The motion rule: the new pose point, or None when the straight move is blocked.

        Samples every half cell must lie on walkable cells; at each, the walkable level
        closest to the start height is taken, and consecutive samples may differ by at most
        max_climb. The agent's height follows the surface.
        """
        start = np.asarray(xyz_from, float)
        target = np.asarray(xy_to, float)
        length = float(np.linalg.norm(target - start[:2]))
        n = max(1, math.ceil(length / (0.5 * self.cell_m)))
        samples = start[:2] + np.outer(np.arange(1, n + 1) / n, target - start[:2])
        i, j, inside = self.column_of(samples)
        if not inside.all():
            return None
        heights = self.heights[:, i, j]  # (L, n)
        dz = np.where(self.node_of[:, i, j] >= 0, np.abs(heights - float(start[2])), np.inf)
        level = np.argmin(dz, axis=0)
        z = heights[level, np.arange(n)]
        if not np.isfinite(dz[level, np.arange(n)]).all():
            return None
        steps = np.abs(np.diff(np.concatenate([[start[2]], z])))
        if steps.max() > self.body.max_climb_m:
            return None
        return np.array([target[0], target[1], float(z[-1])])

    def distance_field(self, source_nodes: NDArray[np.int64],
                       limit_m: float = math.inf) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        """Geodesic distance (m) from every node to the nearest source, and predecessors toward it.

        With `limit_m`, nodes farther than that are left at inf (predecessor -9999); the search
        stops there, and the nodes within get the same distances and predecessors.
        """
        sources = np.unique(np.asarray(source_nodes, dtype=np.int64))
        if sources.size == 0:
            return np.full(self.n_nodes, np.inf), np.full(self.n_nodes, -9999, np.int32)
        dist, pred, _ = csgraph.dijkstra(self.graph, directed=False, indices=sources, min_only=True,
                                         return_predecessors=True, limit=limit_m)
        return dist, pred.astype(np.int32)

    def path_to_source(self, node: int, predecessors: NDArray[np.int32]) -> list[int]:
        """Node ids from `node` to its nearest source along a distance field's predecessors."""
        path = [node]
        while predecessors[path[-1]] >= 0:
            path.append(int(predecessors[path[-1]]))
        return path


def _column_surfaces(scene_rc, origin_xy: NDArray[np.float64], shape: tuple[int, int], cell: float, z_top: float,
                     normals_z: NDArray[np.float64], config: NavGraphConfig) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Candidate standing heights per column, (L, NX, NY), sorted ascending, nan = none."""
    import open3d as o3d

    nx, ny = shape
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    rays = np.zeros((nx * ny, 6), np.float32)
    rays[:, 0] = origin_xy[0] + (ix.ravel() + 0.5) * cell
    rays[:, 1] = origin_xy[1] + (iy.ravel() + 0.5) * cell
    rays[:, 2] = z_top
    rays[:, 5] = -1.0
    hits = scene_rc.list_intersections(o3d.core.Tensor(rays))  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
    ray_ids = hits["ray_ids"].numpy().astype(np.int64)
    z = z_top - hits["t_hit"].numpy().astype(np.float64)
    nz = normals_z[hits["primitive_ids"].numpy().astype(np.int64)]
    order = np.lexsort((z, ray_ids))  # per ray, ascending height
    ray_ids, z, nz = ray_ids[order], z[order], nz[order]
    up = nz >= math.cos(math.radians(config.max_slope_deg))
    keep = up.copy()
    if config.closed_meshes:
        # The next surface strictly above an up-facing one, in the same column, must face down
        # (we stand outside solids). Coincident faces (a box resting on another) form one
        # group, which counts as facing up if any of its faces does.
        new_group = np.ones(len(z), dtype=bool)
        new_group[1:] = (ray_ids[1:] != ray_ids[:-1]) | (z[1:] - z[:-1] > 1e-3)
        group = np.cumsum(new_group) - 1
        starts = np.flatnonzero(new_group)
        group_up = np.maximum.reduceat(nz, starts) > 0.0 if len(z) else np.zeros(0, bool)
        group_ray = ray_ids[starts]
        next_group = np.minimum(group + 1, len(starts) - 1)
        inside = (group + 1 < len(starts)) & (group_ray[next_group] == ray_ids) & group_up[next_group]
        keep &= ~inside
    ray_ids, z = ray_ids[keep], z[keep]
    # Merge candidates of a column closer than merge_height_m, keeping the highest.
    last_of_run = np.ones_like(z, dtype=bool)
    last_of_run[:-1] = ~((ray_ids[1:] == ray_ids[:-1]) & (z[1:] - z[:-1] < config.merge_height_m))
    ray_ids, z = ray_ids[last_of_run], z[last_of_run]
    first = np.ones_like(ray_ids, dtype=bool)
    first[1:] = ray_ids[1:] != ray_ids[:-1]
    run_start = np.maximum.accumulate(np.where(first, np.arange(len(ray_ids)), 0))
    level = np.arange(len(ray_ids)) - run_start
    n_levels = int(level.max()) + 1 if len(level) else 1
    heights = np.full((n_levels, nx * ny), np.nan, np.float32)
    heights[level, ray_ids] = z
    return heights.reshape(n_levels, nx, ny), ~np.isnan(heights.reshape(n_levels, nx, ny))


def _open_cells(scene_rc, origin_xy, heights: NDArray[np.float32], present: NDArray[np.bool_], cell: float,
                body: AgentBody) -> NDArray[np.bool_]:
    """Candidates whose column is free between h + max_climb and h + height (distance queries)."""
    import open3d as o3d

    lev, ix, iy = np.nonzero(present)
    base = np.column_stack([origin_xy[0] + (ix + 0.5) * cell, origin_xy[1] + (iy + 0.5) * cell, heights[lev, ix, iy]])
    column_half_diagonal = cell * math.sqrt(0.5)
    n_samples = max(2, math.ceil(body.height_m / cell) + 1)
    threshold = math.hypot(column_half_diagonal, 0.5 * body.height_m / (n_samples - 1))
    # Start the band a threshold above max_climb: a step the agent may climb, seen at the
    # column's edge, must not count as an obstacle.
    z_lo, z_hi = body.max_climb_m + threshold + 0.005, body.height_m
    half_band = (z_hi - z_lo) / 2

    def distances(points: NDArray[np.float64]) -> NDArray[np.float64]:
        return scene_rc.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload

    # One query at the band's middle settles cells far from everything.
    mid = base + np.array([0.0, 0.0, z_lo + half_band])
    d_mid = distances(mid)
    is_open = d_mid > math.hypot(half_band, column_half_diagonal)
    near = np.flatnonzero(~is_open & (d_mid > column_half_diagonal))
    offsets = np.linspace(z_lo, z_hi, n_samples)
    if near.size:
        pts = (base[near][:, None, :] + np.stack([np.zeros(n_samples), np.zeros(n_samples), offsets], 1)[None]).reshape(-1, 3)
        d = distances(pts).reshape(near.size, n_samples)
        is_open[near] = (d > threshold).all(axis=1)
    # A standing place needs the body height free straight above it: the band above skips the
    # first max_climb, so a sliver of floor under a step's edge would pass (the agent could stand
    # there and then face a step of riser + floor finish).
    above = np.full(heights.shape, np.inf)
    above[:-1] = np.where(np.isnan(heights[1:]), np.inf, heights[1:] - heights[:-1])
    is_open &= above[lev, ix, iy] >= body.height_m
    out = np.zeros_like(present)
    out[lev, ix, iy] = is_open
    return out


def _edges(heights: NDArray[np.float32], mask: NDArray[np.bool_], node_of: NDArray[np.int32], climb: float,
           cell: float) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Undirected edges between masked cells of neighbouring columns within `climb` in height."""
    n_levels = heights.shape[0]
    src, dst, w = [], [], []
    nx, ny = heights.shape[1:]
    for dx, dy in _NEIGHBOURS:
        a = (slice(0, nx - dx), slice(max(0, -dy), ny - max(0, dy)))
        b = (slice(dx, nx), slice(max(0, dy), ny - max(0, -dy)))
        for la in range(n_levels):
            for lb in range(n_levels):
                ha, hb = heights[la][a], heights[lb][b]
                ok = mask[la][a] & mask[lb][b] & (np.abs(ha - hb) <= climb)
                if not ok.any():
                    continue
                src.append(node_of[la][a][ok])
                dst.append(node_of[lb][b][ok])
                dz = (ha - hb)[ok].astype(np.float64)
                w.append(np.sqrt((cell * cell) * (dx * dx + dy * dy) + dz * dz))
    if not src:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(src).astype(np.int64), np.concatenate(dst).astype(np.int64), np.concatenate(w)


def _number(mask: NDArray[np.bool_]) -> NDArray[np.int32]:
    node_of = np.full(mask.shape, -1, np.int32)
    node_of[mask] = np.arange(int(mask.sum()), dtype=np.int32)
    return node_of


def build_navgraph(scene: Scene, body: AgentBody | None = None, config: NavGraphConfig | None = None,
                   raycasting_scene=None) -> NavGraph:
    """Build the walkable graph of `scene` (see the module docstring)."""
    import open3d as o3d

    body = body or AgentBody()
    config = config or NavGraphConfig()
    cell = config.cell_m
    rc = raycasting_scene
    if rc is None:
        rc = o3d.t.geometry.RaycastingScene()
        rc.add_triangles(o3d.core.Tensor(scene.vertices_world.astype(np.float32)),  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
                         o3d.core.Tensor(scene.triangles.astype(np.uint32)))  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
    lo, hi = scene.bounds_world()
    origin_xy = lo[:2] - cell
    shape = (math.ceil((hi[0] - origin_xy[0]) / cell) + 1, math.ceil((hi[1] - origin_xy[1]) / cell) + 1)
    v = scene.vertices_world[scene.triangles]
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    normals_z = normals[:, 2] / np.maximum(np.linalg.norm(normals, axis=1), 1e-12)
    heights, present = _column_surfaces(rc, origin_xy, shape, cell, float(hi[2]) + 1.0, normals_z, config)
    open_mask = _open_cells(rc, origin_xy, heights, present, cell, body)

    # Erode the open region by the body radius: distance (through open cells) to its edge.
    open_nodes = _number(open_mask)
    src, dst, w = _edges(heights, open_mask, open_nodes, body.max_climb_m, cell)
    n_open = int(open_mask.sum())
    degree = np.bincount(np.concatenate([src, dst]), minlength=n_open)
    edge_cells = np.flatnonzero(degree < 8)
    open_graph = sparse.coo_matrix((w, (src, dst)), shape=(n_open, n_open)).tocsr()
    to_edge = csgraph.dijkstra(open_graph, directed=False, indices=edge_cells, min_only=True,
                               limit=body.radius_m + cell) if edge_cells.size else np.full(n_open, np.inf)
    keep_open = to_edge + 0.5 * cell >= body.radius_m
    walkable = np.zeros_like(open_mask)
    walkable[open_mask] = keep_open[open_nodes[open_mask]]

    node_of = _number(walkable)
    src, dst, w = _edges(heights, walkable, node_of, body.max_climb_m, cell)
    n = int(walkable.sum())
    graph = sparse.coo_matrix((w, (src, dst)), shape=(n, n)).tocsr()
    lev, ix, iy = np.nonzero(walkable)
    order = np.argsort(node_of[lev, ix, iy])
    lev, ix, iy = lev[order], ix[order], iy[order]
    node_xyz = np.column_stack([origin_xy[0] + (ix + 0.5) * cell, origin_xy[1] + (iy + 0.5) * cell,
                                heights[lev, ix, iy].astype(np.float64)])
    _, component = csgraph.connected_components(graph, directed=False)
    log.info("navgraph: %d walkable cells of %d candidates, %d levels", n, int(present.sum()), heights.shape[0])
    return NavGraph(origin_xy, cell, body, heights, node_of, node_xyz, graph, component.astype(np.int32))
