"""A privileged survey walker: recordings that look around every room of every floor.

The mapping benchmark needs trajectories whose frames cover a whole house. The survey
reads ground truth (room polygons, staircases, the walkable graph, the true pose), so it
is a data generator, not a baseline:

1. `plan_survey_route` orders the targets. Rooms are visited floor by floor, each at the
   walkable cell inside it nearest to its centroid (a scene without a room list, such as
   a mesh scene, gets coverage viewpoints on each floor instead, `survey_coverage`, and
   one without a staircase list the staircases its walkable graph joins floors by),
   in a greedy + 2-opt order that ends
   at the staircase to take next; floors are joined by a depth-first tour over the
   staircases (up first) in which every staircase is walked up once and down once, so
   down-going flights are seen from above. When the estimated length exceeds the step
   budget, the spins at hallways are dropped.
2. `SurveyAgent` walks a geodesic path to each target with the discrete actions (pure
   pursuit: turn toward a look-ahead point on the path, else MOVE_FORWARD). Paths are
   shortest in a clearance-weighted copy of the walkable graph, so they keep to the
   middle of doors and corridors. When blocked or not making progress it plans an A*
   over the simulator's (position, heading) states, like the oracle, with the geodesic
   field as heuristic. At a room it spins in place; at a stair top before going down it
   faces the flight and tilts the camera down, levelling it again at the bottom.
3. `start_survey` / `record_survey` run the walker in an `EmbeddedSim` and yield every
   observation, the one after reset included.

Everything is deterministic for a `SurveyConfig.seed` (start pose and spin directions).
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import numpy as np
from aerrnav.datasets.action_search import plan_actions
from aerrnav.datasets.env import Action, AgentBody, Observation, Pose
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.navgraph import NavGraph
from aerrnav.datasets.scene import Floor, Room, Scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
from aerrnav.datasets.survey_coverage import floor_coverage_nodes, staircases_from_navgraph
from aerrnav.mapping3d.frames import wrap_angle_rad
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy import sparse
from scipy.sparse import csgraph

log = logging.getLogger(__name__)


class SurveyError(ValueError):
    """A survey cannot be planned (no walkable start, no room reachable)."""


class SurveyConfig(BaseModel):
    """How the survey walker plans and moves."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_steps: int = Field(1500, gt=0, description="Step budget (actions, the final STOP included).")
    spin_at_rooms: bool = Field(True, description="Turn in place on arrival at each room target.")
    spin_turns: int = Field(12, ge=0, description="Turns of one spin (each TURN is the body's turn angle, 30 deg).")
    look_down_at_stair_top: bool = Field(
        True, description="Before going down a staircase, face the flight and LOOK_DOWN; level again at its bottom."
    )
    look_down_notches: int = Field(1, ge=0, description="LOOK_DOWN actions at a stair top (each the body's tilt, 30 deg).")
    floor_tolerance_m: float = Field(0.3, gt=0, description="A cell belongs to a floor within this height of it (m).")
    fit_budget: bool = Field(
        True, description="When the route's estimated steps exceed max_steps, drop the spins at hallways first."
    )
    laps: int = Field(
        1, ge=1,
        description="Walk the route this many times, every second lap backwards (the spins and stair traversals "
                    "again, looking down before each flight it descends), until max_steps: revisits of every room "
                    "from the other way, and surveys as long as the budget.",
    )
    arrival_radius_m: float = Field(0.4, gt=0, description="A target is reached within this horizontal distance (m).")
    lookahead_m: float = Field(0.75, gt=0, description="Pure-pursuit look-ahead along the geodesic path (m).")
    clearance_ref_m: float = Field(
        0.5, gt=0, description="Paths pay extra for cells closer than this to the edge of the walkable region (m)."
    )
    clearance_weight: float = Field(
        4.0, ge=0, description="Extra cost factor of a cell on the edge (0 = plain shortest paths); linear to the reference."
    )
    stuck_actions: int = Field(12, gt=0, description="Travel actions without geodesic progress before A* recovery.")
    progress_m: float = Field(0.05, gt=0, description="Geodesic decrease that counts as progress (m).")
    recover_gain_m: float = Field(1.5, gt=0, description="A* recovery plans until the geodesic distance drops this much (m).")
    astar_max_expansions: int = Field(20_000, gt=0, description="Expansion cap of one A* recovery plan.")
    astar_heuristic_weight: float = Field(1.5, ge=1.0, description="Weight of the geodesic heuristic in A* (1 = optimal).")
    start_floor: int = Field(0, ge=0, description="Floor index on which `choose_start` draws the start.")
    seed: int = Field(0, description="Seed of the start pose draw and of the spin directions.")
    coverage_radius_m: float = Field(
        4.0, gt=0, description="Scenes without a room list: every walkable cell of a floor lies within this geodesic "
                               "distance (along the floor) of a coverage target, where the walker spins (m).")
    coverage_refine_iterations: int = Field(
        4, ge=0, description="Geodesic k-means steps that move the coverage targets off walls (survey_coverage.py).")
    stair_band_m: float = Field(
        0.1, gt=0, description="Scenes without a staircase list: cells within this height of a floor level are floor; "
                               "connected cells between levels that border two floors form a staircase (m).")
    stair_entry_offset_m: float = Field(
        0.5, ge=0, description="Such a staircase's entries lie this far off the flight, along the floor (m).")


@dataclass(frozen=True)
class SurveyTarget:
    """One stop of the route: where to go (a walkable node) and what to do there.

    `kind` "area": a coverage viewpoint of a scene without rooms (`room_id` None).
    `spin`: turn in place through `SurveyConfig.spin_turns` turns on arrival.
    `look_down`: on arrival, face the next leg and tilt the camera down (a stair top
    before descending); the camera is levelled at the next target.
    """

    kind: Literal["room", "area", "stair_bottom", "stair_top"]
    node: int
    xyz_world: tuple[float, float, float]
    floor: int
    room_id: int | None = None
    room_type: str | None = None
    stair_id: int | None = None
    spin: bool = False
    look_down: bool = False

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


# -- route planning (pure functions on the scene and the graph) -----------------------


def points_in_polygon(xy: NDArray[np.float64], polygon_xy: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Even-odd rule: which of (N,2) points lie inside a simple polygon (M,2)."""
    x, y = xy[:, 0], xy[:, 1]
    inside = np.zeros(len(xy), dtype=bool)
    poly = np.asarray(polygon_xy, float)
    for (xa, ya), (xb, yb) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        crosses = (ya > y) != (yb > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (x < x_cross)
    return inside


def polygon_centroid(polygon_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Area centroid of a simple polygon (vertex mean if degenerate)."""
    p = np.asarray(polygon_xy, float)
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = cross.sum() / 2.0
    if abs(area) < 1e-9:
        return p.mean(axis=0)
    return np.array([((p[:, 0] + q[:, 0]) * cross).sum(), ((p[:, 1] + q[:, 1]) * cross).sum()]) / (6.0 * area)


def room_target_node(room: Room, floor_z_m: float, navgraph: NavGraph, candidates: NDArray[np.bool_],
                     tolerance_m: float) -> int:
    """Walkable node inside the room, on its floor, among `candidates`, nearest to its centroid; -1 if none."""
    z_ok = candidates & (np.abs(navgraph.node_xyz[:, 2] - floor_z_m) <= tolerance_m)
    poly = np.asarray(room.polygon_xy, float)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    xy = navgraph.node_xyz[:, :2]
    box = z_ok & np.all((xy >= lo) & (xy <= hi), axis=1)
    ids = np.flatnonzero(box)
    if ids.size == 0:
        return -1
    ids = ids[points_in_polygon(xy[ids], poly)]
    if ids.size == 0:
        return -1
    d = np.linalg.norm(xy[ids] - polygon_centroid(poly), axis=1)
    return int(ids[int(np.argmin(d))])


def order_open_path(distance: NDArray[np.float64], start: int, end: int | None, stops: list[int]) -> list[int]:
    """A short order of `stops` for a walk start -> stops -> end (end optional).

    Greedy nearest neighbour, then 2-opt with the start (and end) fixed. `distance` is a
    symmetric matrix over all indices; infinite entries are treated as very long.
    """
    big = 1e6
    d = np.where(np.isfinite(distance), distance, big)
    remaining = list(stops)
    order: list[int] = []
    current = start
    while remaining:
        nxt = min(remaining, key=lambda s: (d[current, s], s))
        order.append(nxt)
        remaining.remove(nxt)
        current = nxt
    seq = [start, *order] + ([end] if end is not None else [])
    last_movable = len(seq) - (2 if end is not None else 1)
    improved = True
    while improved:
        improved = False
        for i in range(1, last_movable):
            for j in range(i + 1, last_movable + 1):
                a, b = seq[i - 1], seq[i]
                c = seq[j]
                e = seq[j + 1] if j + 1 < len(seq) else None
                before = d[a, b] + (d[c, e] if e is not None else 0.0)
                after = d[a, c] + (d[b, e] if e is not None else 0.0)
                if after < before - 1e-9:
                    seq[i:j + 1] = seq[i:j + 1][::-1]
                    improved = True
    return seq[1:last_movable + 1]


def node_clearance_m(navgraph: NavGraph, limit_m: float) -> NDArray[np.float64]:
    """Geodesic distance (m) of every node to the edge of the walkable region, capped at `limit_m`.

    Edge nodes are those with fewer than 8 neighbours in the graph."""
    graph = navgraph.graph
    degree = np.diff(graph.indptr) + np.bincount(graph.indices, minlength=navgraph.n_nodes)
    edge = np.flatnonzero(degree < 8)
    if edge.size == 0:
        return np.full(navgraph.n_nodes, limit_m)
    d = csgraph.dijkstra(graph, directed=False, indices=edge, min_only=True, limit=limit_m)
    return np.minimum(d, limit_m)


def clearance_weighted_graph(navgraph: NavGraph, clearance_ref_m: float, weight: float):
    """The walkable graph with edge lengths scaled by 1 + weight * (1 - clearance / ref), clearance < ref.

    Shortest paths in it keep to the middle of doors and corridors."""
    clearance = node_clearance_m(navgraph, clearance_ref_m)
    coo = navgraph.graph.tocoo()
    low = np.minimum(clearance[coo.row], clearance[coo.col])
    factor = 1.0 + weight * np.clip(1.0 - low / clearance_ref_m, 0.0, 1.0)
    return sparse.csr_matrix((coo.data * factor, (coo.row, coo.col)), shape=coo.shape)


def _node_at(navgraph: NavGraph, xyz: NDArray[np.float64], max_distance_m: float = 0.5) -> int:
    node = navgraph.locate(xyz)
    return node if node >= 0 else navgraph.nearest_node(xyz, max_distance_m)


_Stair = tuple[int, tuple[int, int], int, int]  # (stair id, (bottom floor, top floor), bottom node, top node)


def plan_survey_route(scene: Scene, navgraph: NavGraph, start_xyz: NDArray[np.float64] | tuple[float, float, float],
                      config: SurveyConfig | None = None) -> list[SurveyTarget]:
    """The ordered targets of a survey from `start_xyz` (see the module docstring).

    Only rooms and staircases in the start's connected component of the walkable graph
    are used; a room with no walkable cell inside it, or a staircase whose entries are
    off the graph, is skipped with a log line. A scene without rooms gets coverage targets
    ("area") on every floor, one without staircases those of its walkable graph
    (`survey_coverage`).
    """
    config = config or SurveyConfig()
    start = np.asarray(start_xyz, float)
    start_node = _node_at(navgraph, start)
    if start_node < 0:
        raise SurveyError(f"start {tuple(round(float(v), 3) for v in start)} is not on the walkable graph")
    reachable = navgraph.component == navgraph.component[start_node]
    start_floor = scene.floor_of_height(float(navgraph.node_xyz[start_node, 2]))
    rooms = (_room_targets(scene, navgraph, reachable, config) if scene.rooms
             else _area_targets(scene, navgraph, reachable, float(navgraph.node_xyz[start_node, 2]), config))
    # Stair edges: (stair, (bottom floor, top floor), bottom node, top node) with both ends reachable.
    stairs = _scene_stairs(scene, navgraph, reachable) if scene.stairs else _graph_stairs(scene, navgraph, reachable,
                                                                                          config)

    # Geodesic distances between every node the route may use.
    key_nodes = sorted({start_node, *(t.node for ts in rooms.values() for t in ts),
                        *(n for st in stairs for n in st[2:])})
    index = {n: i for i, n in enumerate(key_nodes)}
    full = csgraph.dijkstra(navgraph.graph, directed=False, indices=key_nodes)
    dist = full[:, key_nodes]
    dist = np.minimum(dist, dist.T)

    route: list[SurveyTarget] = []
    used_stairs: set[int] = set()
    seen_floors: set[int] = set()

    def stair_target(stair: _Stair, end: Literal["stair_bottom", "stair_top"],
                     look_down: bool) -> SurveyTarget:
        stair_id, floors, bottom, top = stair
        node = bottom if end == "stair_bottom" else top
        floor = floors[0] if end == "stair_bottom" else floors[1]
        return SurveyTarget(end, node, _xyz(navgraph, node), floor, stair_id=stair_id, look_down=look_down)

    def exits_of(floor: int) -> list[tuple[_Stair, bool]]:
        """Unused staircases leaving `floor` as (stair, goes_up), up first."""
        out = [(st, st[1][0] == floor) for st in stairs if st[0] not in used_stairs and floor in st[1]]
        return sorted(out, key=lambda e: (not e[1], e[0][0]))

    def visit(floor: int, at_node: int, return_node: int | None) -> None:
        """Survey `floor` from `at_node` and every floor beyond its unused stairs, ending at `return_node`."""
        if floor not in seen_floors:
            seen_floors.add(floor)
            targets = rooms.get(floor, [])
            exits = exits_of(floor)
            end_node = return_node
            if exits:
                first, up = exits[0]
                end_node = first[2] if up else first[3]
            ends = [at_node] + ([] if end_node is None else [end_node])
            keys = [index[n] for n in ends] + [index[t.node] for t in targets]
            sub = dist[np.ix_(keys, keys)]
            first_stop = len(ends)
            order = order_open_path(sub, 0, 1 if end_node is not None else None,
                                    list(range(first_stop, len(keys))))
            route.extend(targets[i - first_stop] for i in order)
        while exits := exits_of(floor):
            stair, up = exits[0]
            used_stairs.add(stair[0])
            here: Literal["stair_bottom", "stair_top"] = "stair_bottom" if up else "stair_top"
            there: Literal["stair_bottom", "stair_top"] = "stair_top" if up else "stair_bottom"
            route.append(stair_target(stair, here, look_down=not up and config.look_down_at_stair_top))
            route.append(stair_target(stair, there, look_down=False))
            other = stair[1][1] if up else stair[1][0]
            visit(other, route[-1].node, route[-1].node)
            route.append(stair_target(stair, there, look_down=up and config.look_down_at_stair_top))
            route.append(stair_target(stair, here, look_down=False))

    visit(start_floor, start_node, None)
    if not any(t.kind in ("room", "area") for t in route):
        raise SurveyError(f"scene {scene.name}: no room and no floor cell is reachable from the start")
    legs_m = [float(dist[index[a], index[b]]) for a, b in zip([start_node, *(t.node for t in route)],
                                                               (t.node for t in route), strict=False)]
    estimate = estimate_survey_steps(route, legs_m, config, navgraph.body)
    if config.fit_budget and estimate > config.max_steps:
        route = [replace(t, spin=False) if t.room_type == "hallway" else t for t in route]
        fitted = estimate_survey_steps(route, legs_m, config, navgraph.body)
        log.info("survey: about %d steps over a budget of %d; hallway spins dropped (now about %d)", estimate,
                 config.max_steps, fitted)
        estimate = fitted
    log.info("survey route: about %d steps, %.0f m; %d targets (%d rooms, %d areas, %d stair traversals) over "
             "floors %s; %d lap(s)", estimate, sum(legs_m), len(route), sum(t.kind == "room" for t in route),
             sum(t.kind == "area" for t in route), sum(t.kind.startswith("stair") for t in route) // 2,
             sorted(seen_floors), config.laps)
    return laps_of(route, config.laps, config.look_down_at_stair_top)


def laps_of(route: list[SurveyTarget], laps: int, look_down_at_stair_top: bool) -> list[SurveyTarget]:
    """`route` walked `laps` times, every second lap backwards from its last target (the start is no
    target: a backward lap ends at the first). A stair top gets `look_down` exactly where the next
    target is the bottom of the same staircase (the flight is walked down from it)."""
    out = list(route)
    for lap in range(1, laps):
        out += list(reversed(route[:-1])) if lap % 2 else route[1:]
    return [replace(t, look_down=look_down_at_stair_top and t.kind == "stair_top" and k + 1 < len(out)
                    and out[k + 1].kind == "stair_bottom" and out[k + 1].stair_id == t.stair_id)
            for k, t in enumerate(out)]


def _room_targets(scene: Scene, navgraph: NavGraph, reachable: NDArray[np.bool_],
                  config: SurveyConfig) -> dict[int, list[SurveyTarget]]:
    """Per floor, a target in each room of the scene's room list that has a reachable walkable cell."""
    floors_z = {f.index: f.z_m for f in scene.floors}
    rooms: dict[int, list[SurveyTarget]] = {}
    for room in scene.rooms:
        if room.floor not in floors_z:
            continue
        node = room_target_node(room, floors_z[room.floor], navgraph, reachable, config.floor_tolerance_m)
        if node < 0:
            log.info("survey: room %d (%s, floor %d) has no reachable walkable cell; skipped",
                     room.room_id, room.room_type, room.floor)
            continue
        rooms.setdefault(room.floor, []).append(SurveyTarget(
            "room", node, _xyz(navgraph, node), room.floor, room.room_id, room.room_type, spin=config.spin_at_rooms))
    return rooms


def _area_targets(scene: Scene, navgraph: NavGraph, reachable: NDArray[np.bool_], start_z_m: float,
                  config: SurveyConfig) -> dict[int, list[SurveyTarget]]:
    """Per floor, coverage targets over its reachable walkable cells (a scene without floors: the start's level)."""
    floors = scene.floors or [Floor(0, start_z_m, 0.0)]
    clearance = node_clearance_m(navgraph, config.clearance_ref_m)
    z = navgraph.node_xyz[:, 2]
    areas: dict[int, list[SurveyTarget]] = {}
    for floor in floors:
        nodes = np.flatnonzero(reachable & (np.abs(z - floor.z_m) <= config.floor_tolerance_m))
        chosen = floor_coverage_nodes(navgraph, nodes, clearance, config.coverage_radius_m,
                                      config.coverage_refine_iterations)
        if chosen:
            areas[floor.index] = [SurveyTarget("area", node, _xyz(navgraph, node), floor.index,
                                               spin=config.spin_at_rooms) for node in sorted(chosen)]
    log.info("survey: no room list; coverage targets per floor %s (radius %.1f m)",
             {f: len(t) for f, t in areas.items()}, config.coverage_radius_m)
    return areas


def _scene_stairs(scene: Scene, navgraph: NavGraph, reachable: NDArray[np.bool_]) -> list[_Stair]:
    """The scene's staircases whose two entries are on the reachable graph."""
    stairs: list[_Stair] = []
    for s in scene.stairs:
        bottom, top = _node_at(navgraph, np.array(s.bottom_entry_xyz)), _node_at(navgraph, np.array(s.top_entry_xyz))
        if bottom < 0 or top < 0 or not (reachable[bottom] and reachable[top]):
            log.warning("survey: staircase %d (floors %s) has an entry off the reachable graph; skipped", s.stair_id,
                        s.floors)
            continue
        stairs.append((s.stair_id, s.floors, bottom, top))
    return stairs


def _graph_stairs(scene: Scene, navgraph: NavGraph, reachable: NDArray[np.bool_], config: SurveyConfig) -> list[_Stair]:
    """The staircases the reachable walkable graph joins the scene's floors by."""
    found = staircases_from_navgraph(navgraph, scene.floors, reachable, config.stair_band_m,
                                     config.stair_entry_offset_m)
    if found:
        log.info("survey: no staircase list; %d staircases on the walkable graph: %s", len(found),
                 [(s.stair_id, s.floors, s.n_cells) for s in found])
    return [(s.stair_id, s.floors, s.bottom_node, s.top_node) for s in found]


_TURNS_PER_M = 0.5  # course corrections of pure pursuit on the 30-degree heading lattice (measured)


def estimate_survey_steps(route: list[SurveyTarget], legs_m: list[float], config: SurveyConfig,
                          body: AgentBody) -> int:
    """Rough step count of a route: forward steps and course corrections along the legs,
    spins, half a turn per leg, camera tilts and the STOP."""
    forward = sum(legs_m) / body.forward_step_m
    corrections = _TURNS_PER_M * sum(legs_m)
    spins = sum(t.spin for t in route) * config.spin_turns
    half_turn = round(180.0 / body.turn_angle_deg)
    tilts = 2 * sum(t.look_down for t in route) * config.look_down_notches
    return round(forward + corrections + spins + half_turn * len(route) + tilts) + 1


def _xyz(navgraph: NavGraph, node: int) -> tuple[float, float, float]:
    x, y, z = navgraph.node_xyz[node]
    return float(x), float(y), float(z)


def choose_start(scene: Scene, navgraph: NavGraph, config: SurveyConfig | None = None) -> Pose:
    """A start pose drawn with `config.seed` on `config.start_floor` (any floor if that one has none).

    The start lies in the walkable component with the most cells on the scene's floors (not
    a roof or a furniture top); its heading is a multiple of the turn angle, so the
    axis-aligned directions of doors and straight flights are on the heading lattice.
    """
    config = config or SurveyConfig()
    rng = np.random.default_rng(config.seed)
    z = navgraph.node_xyz[:, 2]
    on_floor = {f.index: np.abs(z - f.z_m) <= config.floor_tolerance_m for f in scene.floors}
    on_any = np.logical_or.reduce(list(on_floor.values())) if on_floor else np.ones(navgraph.n_nodes, bool)
    if not on_any.any():
        raise SurveyError(f"scene {scene.name}: no walkable cell on any floor")
    main = int(np.argmax(np.bincount(navgraph.component[on_any])))
    candidates = on_any & (navgraph.component == main)
    wanted = candidates & on_floor.get(config.start_floor, np.zeros(navgraph.n_nodes, bool))
    ids = np.flatnonzero(wanted if wanted.any() else candidates)
    node = int(ids[rng.integers(ids.size)])
    n_headings = max(1, round(360.0 / navgraph.body.turn_angle_deg))
    yaw = wrap_angle_rad(int(rng.integers(n_headings)) * 2.0 * math.pi / n_headings)
    return Pose(_xyz(navgraph, node), yaw, 0.0)


# -- the walker -------------------------------------------------------------------------


class SurveyMode(enum.Enum):
    """What the walker is doing; one handler each."""

    TRAVEL = "travel"  # pure pursuit along the geodesic path to the current target
    RECOVER = "recover"  # executing an A*-over-actions plan after being blocked
    SPIN = "spin"  # turning in place at a room
    FACE = "face"  # turning toward the next leg (before tilting down at a stair top)
    TILT = "tilt"  # LOOK_UP / LOOK_DOWN to the wanted camera pitch
    DONE = "done"  # route finished or budget spent: STOP


@dataclass
class SurveyStep:
    """Per-step record: the action, the mode that chose it and the route index being walked
    to (already the next one while spinning or tilting at a reached target)."""

    step: int
    mode: str
    target_index: int
    action: int


@dataclass
class SurveyState:
    """Everything that changes during one survey."""

    mode: SurveyMode = SurveyMode.TRAVEL
    target_index: int = 0
    steps: int = 0
    agenda: list[tuple[SurveyMode, int]] = field(default_factory=list)  # (mode, wanted pitch notches for TILT)
    spins_left: int = 0
    spin_action: Action = Action.TURN_LEFT
    face_turns: int = 0
    want_pitch_notches: int = 0
    best_distance_m: float = math.inf
    since_progress: int = 0
    plan: list[Action] = field(default_factory=list)
    plan_expected: list[tuple[float, float, float]] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    records: list[SurveyStep] = field(default_factory=list)


class SurveyAgent:
    """Walks a survey route (see the module docstring); implements the `Agent` protocol.

    Transition table (mode -> next mode, on the event):
      TRAVEL  -> arrival agenda (TILT level?, SPIN?, FACE + TILT down?) then TRAVEL / DONE  on reaching the target
      TRAVEL  -> RECOVER                                          when blocked or without progress
      RECOVER -> TRAVEL                                           plan executed; target skipped if no plan
      SPIN, FACE, TILT -> next agenda entry, else TRAVEL / DONE   when finished
      any     -> DONE                                             when one step of budget is left
    """

    name = "survey"
    _MAX_HANDOFFS = 16  # mode changes within one act() call

    def __init__(self, navgraph: NavGraph, body: AgentBody, route: list[SurveyTarget],
                 config: SurveyConfig | None = None) -> None:
        self.navgraph = navgraph
        self.body = body
        self.route = list(route)
        self.config = config or SurveyConfig()
        self._handlers: dict[SurveyMode, Callable[[Pose], Action | None]] = {
            SurveyMode.TRAVEL: self._travel, SurveyMode.RECOVER: self._recover, SurveyMode.SPIN: self._spin,
            SurveyMode.FACE: self._face, SurveyMode.TILT: self._tilt, SurveyMode.DONE: self._done,
        }
        self._turn_rad = math.radians(body.turn_angle_deg)
        self._fields: dict[int, tuple[NDArray[np.float64], NDArray[np.int32]]] = {}
        self._graph = clearance_weighted_graph(navgraph, self.config.clearance_ref_m, self.config.clearance_weight)
        self.state = SurveyState()
        self._rng = np.random.default_rng(self.config.seed)

    # -- Agent protocol ---------------------------------------------------------------
    def reset(self, episode: Episode | None = None) -> None:
        del episode  # the route is the task
        self.state = SurveyState(mode=SurveyMode.TRAVEL if self.route else SurveyMode.DONE)
        self._rng = np.random.default_rng(self.config.seed)

    def act(self, observation: Observation) -> Action:
        pose = observation.extras.get("true_pose", observation.pose)
        assert isinstance(pose, Pose)
        state = self.state
        if state.steps >= self.config.max_steps - 1 and state.mode is not SurveyMode.DONE:
            log.info("survey: step budget spent at target %d of %d", state.target_index, len(self.route))
            state.mode = SurveyMode.DONE
        action: Action | None = None
        mode = state.mode
        for _ in range(self._MAX_HANDOFFS):
            mode, target_index = state.mode, state.target_index
            action = self._handlers[mode](pose)
            if action is not None:
                break
        if action is None:
            log.warning("survey: no action after %d mode changes; stopping", self._MAX_HANDOFFS)
            state.mode = mode = SurveyMode.DONE
            target_index = state.target_index
            action = Action.STOP
        state.records.append(SurveyStep(state.steps, mode.value, target_index, int(action)))
        state.steps += 1
        return action

    @property
    def done(self) -> bool:
        return self.state.mode is SurveyMode.DONE

    # -- mode handlers (return an action, or None after changing mode) ----------------
    def _travel(self, pose: Pose) -> Action | None:
        state = self.state
        target = self.route[state.target_index]
        if self._arrived(pose, target):
            self._arrive(pose)
            return None
        dist, _ = self._field(target.node)
        d_now = self._distance(dist, pose.xyz_array())
        if d_now < state.best_distance_m - self.config.progress_m:
            state.best_distance_m, state.since_progress = d_now, 0
        else:
            state.since_progress += 1
        action = None
        if math.isfinite(d_now) and state.since_progress <= self.config.stuck_actions:
            action = self._pursuit_action(pose, target.node)
        if action is None:  # off the graph, stuck, or blocked ahead
            self._enter_recover()
        return action

    def _recover(self, pose: Pose) -> Action | None:
        state = self.state
        xyz = pose.xyz_array()
        if state.plan and np.linalg.norm(xyz - np.array(state.plan_expected[0])) > 1e-3:
            state.plan, state.plan_expected = [], []  # left the plan: plan again
        if not state.plan:
            target = self.route[state.target_index]
            if self._arrived(pose, target):
                state.mode = SurveyMode.TRAVEL
                return None
            state.plan, state.plan_expected = self._search(xyz, pose.yaw_rad, target)
            if not state.plan:
                log.warning("survey: target %d (%s %s) unreachable by A*; skipped", state.target_index, target.kind,
                            target.room_id if target.kind == "room" else target.stair_id)
                state.skipped.append(state.target_index)
                self._next_target()
                return None
        state.plan_expected.pop(0)
        action = state.plan.pop(0)
        if not state.plan:
            state.mode = SurveyMode.TRAVEL
            state.best_distance_m, state.since_progress = math.inf, 0
        return action

    def _spin(self, pose: Pose) -> Action | None:
        del pose
        state = self.state
        if state.spins_left <= 0:
            self._pop_agenda()
            return None
        state.spins_left -= 1
        return state.spin_action

    def _face(self, pose: Pose) -> Action | None:
        state = self.state
        target = self.route[state.target_index]
        aim = self._lookahead_xy(pose.xyz_array(), target.node)
        limit = round(math.pi / self._turn_rad) + 1
        if aim is None or state.face_turns >= limit:
            self._pop_agenda()
            return None
        turn = self._turn_toward(pose, aim)
        if turn is None:
            self._pop_agenda()
            return None
        state.face_turns += 1
        return turn

    def _tilt(self, pose: Pose) -> Action | None:
        state = self.state
        notches = self._pitch_notches(pose)
        limit = math.floor(self.body.max_tilt_deg / self.body.tilt_angle_deg + 1e-9)
        want = int(np.clip(state.want_pitch_notches, -limit, limit))
        if notches < want:
            return Action.LOOK_UP
        if notches > want:
            return Action.LOOK_DOWN
        self._pop_agenda()
        return None

    def _done(self, pose: Pose) -> Action:
        del pose
        return Action.STOP

    # -- transitions ------------------------------------------------------------------
    def _arrive(self, pose: Pose) -> None:
        """Reached the current target: queue its arrival behaviour and move on to the next."""
        state = self.state
        target = self.route[state.target_index]
        state.reached.append(state.target_index)
        agenda: list[tuple[SurveyMode, int]] = []
        if self._pitch_notches(pose) != 0:
            agenda.append((SurveyMode.TILT, 0))  # level the camera (after a descent)
        if target.spin and self.config.spin_turns > 0:
            agenda.append((SurveyMode.SPIN, 0))
        has_next = state.target_index + 1 < len(self.route)
        if target.look_down and has_next and self.config.look_down_notches > 0:
            agenda += [(SurveyMode.FACE, 0), (SurveyMode.TILT, -self.config.look_down_notches)]
        state.agenda = agenda
        state.target_index += 1
        self._start_agenda_entry()

    def _pop_agenda(self) -> None:
        """The current agenda entry is finished: start the next (TRAVEL / DONE when none is left)."""
        if self.state.agenda:
            self.state.agenda.pop(0)
        self._start_agenda_entry()

    def _start_agenda_entry(self) -> None:
        state = self.state
        if not state.agenda:
            self._begin_leg()
            return
        mode, pitch_notches = state.agenda[0]
        state.mode = mode
        if mode is SurveyMode.SPIN:
            state.spins_left = self.config.spin_turns
            state.spin_action = Action.TURN_LEFT if self._rng.random() < 0.5 else Action.TURN_RIGHT
        elif mode is SurveyMode.FACE:
            state.face_turns = 0
        elif mode is SurveyMode.TILT:
            state.want_pitch_notches = pitch_notches

    def _pitch_notches(self, pose: Pose) -> int:
        return round(pose.pitch_rad / math.radians(self.body.tilt_angle_deg))

    def _next_target(self) -> None:
        self.state.target_index += 1
        self.state.agenda = []
        self._begin_leg()

    def _begin_leg(self) -> None:
        state = self.state
        state.plan, state.plan_expected = [], []
        state.best_distance_m, state.since_progress = math.inf, 0
        state.mode = SurveyMode.TRAVEL if state.target_index < len(self.route) else SurveyMode.DONE

    def _enter_recover(self) -> None:
        log.debug("survey: recover at step %d toward target %d", self.state.steps, self.state.target_index)
        self.state.mode = SurveyMode.RECOVER
        self.state.plan, self.state.plan_expected = [], []

    # -- geometry helpers -------------------------------------------------------------
    def _arrived(self, pose: Pose, target: SurveyTarget) -> bool:
        d = pose.xyz_array() - np.array(target.xyz_world)
        return bool(math.hypot(d[0], d[1]) <= self.config.arrival_radius_m and abs(d[2]) <= self.config.floor_tolerance_m)

    def _field(self, node: int) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        if node not in self._fields:
            if len(self._fields) >= 4:
                self._fields.pop(next(iter(self._fields)))
            dist, pred = csgraph.dijkstra(self._graph, directed=False, indices=node, return_predecessors=True)
            self._fields[node] = (dist, pred.astype(np.int32))
        return self._fields[node]

    def _distance(self, dist: NDArray[np.float64], xyz: NDArray[np.float64]) -> float:
        node = _node_at(self.navgraph, xyz, 0.3)
        return float(dist[node]) if node >= 0 else math.inf

    def _lookahead_xy(self, xyz: NDArray[np.float64], goal_node: int) -> NDArray[np.float64] | None:
        """The farthest point of the geodesic path within the look-ahead that a straight move reaches."""
        dist, pred = self._field(goal_node)
        node = _node_at(self.navgraph, xyz, 0.3)
        if node < 0 or not math.isfinite(dist[node]):
            return None
        points = [self.navgraph.node_xyz[node]]
        travelled = 0.0
        while pred[node] >= 0 and travelled < self.config.lookahead_m:
            nxt = int(pred[node])
            travelled += float(np.linalg.norm(self.navgraph.node_xyz[nxt] - self.navgraph.node_xyz[node]))
            node = nxt
            points.append(self.navgraph.node_xyz[node])
        if len(points) < 2:
            return None
        farthest_first = points[:0:-1]
        for p in [*farthest_first[:-1:2], farthest_first[-1]]:
            if self.navgraph.try_move(xyz, p[:2]) is not None:
                return p[:2]
        return points[1][:2]

    def _turn_toward(self, pose: Pose, aim_xy: NDArray[np.float64]) -> Action | None:
        """TURN_LEFT/RIGHT toward a point, or None when the current heading is the closest one."""
        delta = aim_xy - np.asarray(pose.xyz_world[:2])
        if math.hypot(delta[0], delta[1]) < 1e-6:
            return None
        error = wrap_angle_rad(math.atan2(delta[1], delta[0]) - pose.yaw_rad)
        if abs(error) <= self._turn_rad / 2 + 1e-6:
            return None
        return Action.TURN_LEFT if error > 0 else Action.TURN_RIGHT

    def _pursuit_action(self, pose: Pose, goal_node: int) -> Action | None:
        """Turn toward the look-ahead point, else MOVE_FORWARD; None when forward is blocked."""
        xyz = pose.xyz_array()
        aim = self._lookahead_xy(xyz, goal_node)
        if aim is None:
            return None
        turn = self._turn_toward(pose, aim)
        if turn is not None:
            return turn
        step = self.body.forward_step_m
        ahead = xyz[:2] + step * np.array([math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)])
        if self.navgraph.try_move(xyz, ahead) is None:
            return None
        return Action.MOVE_FORWARD

    def _search(self, xyz: NDArray[np.float64], yaw_rad: float,
                target: SurveyTarget) -> tuple[list[Action], list[tuple[float, float, float]]]:
        """Weighted A* over (position, heading) until the target is reached or the geodesic
        distance has dropped by `recover_gain_m`; actions and the pose point expected before each."""
        dist, _ = self._field(target.node)
        d0 = self._distance(dist, xyz)
        goal_d = max(0.0, d0 - self.config.recover_gain_m) if math.isfinite(d0) else 0.0
        per_step = math.hypot(self.body.forward_step_m, self.body.max_climb_m)

        def h(p: tuple[float, float, float]) -> float:
            d = self._distance(dist, np.array(p))
            return max(0.0, d - goal_d) / per_step if math.isfinite(d) else 1e6

        def reached(p: tuple[float, float, float]) -> bool:
            if self._arrived(Pose(p, 0.0), target):
                return True
            return self._distance(dist, np.array(p)) <= goal_d

        found = plan_actions(self.navgraph, self.body, (float(xyz[0]), float(xyz[1]), float(xyz[2])), yaw_rad, h,
                             reached, self.config.astar_heuristic_weight, self.config.astar_max_expansions,
                             state_cell_m=0.001, reached_at_start=False, tie_break="insertion", round_to_nearest=True)
        if found is None:
            log.info("survey: A* found no plan in %d expansions", self.config.astar_max_expansions)
            return [], []
        return found[0], found[1]


# -- running a survey in the embedded simulator ------------------------------------------


@dataclass
class SurveySession:
    """A survey set up in an `EmbeddedSim`: iterate `observations()` to run it."""

    sim: EmbeddedSim
    agent: SurveyAgent
    route: list[SurveyTarget]
    start: Pose
    episode: Episode
    actions: list[Action] = field(default_factory=list)

    def observations(self) -> Iterator[Observation]:
        """Every observation of the survey, the one after reset first; the walker acts in between."""
        observation = self.sim.reset(self.episode)
        self.agent.reset(self.episode)
        self.actions.clear()
        yield observation
        while not self.sim.episode_over:
            action = self.agent.act(observation)
            self.actions.append(action)
            observation = self.sim.step(action)
            yield observation

    def true_trajectory_xyz(self) -> NDArray[np.float64]:
        """(N,3) true pose points so far, one per observation."""
        assert self.sim.state is not None, "run observations() first"
        return np.array(self.sim.state.trajectory_xyz)


def start_survey(scene: Scene, sim_config: SimConfig | None = None, config: SurveyConfig | None = None,
                 seed: int = 0, navgraph: NavGraph | None = None, start: Pose | None = None) -> SurveySession:
    """Build the simulator (its step budget raised to the survey's), draw the start, plan the route.

    `seed` seeds the simulator (odometry noise); the start and spins follow `config.seed`.
    """
    config = config or SurveyConfig()
    sim_config = sim_config or SimConfig()
    if sim_config.max_steps < config.max_steps:
        sim_config = sim_config.model_copy(update={"max_steps": config.max_steps})
    sim = EmbeddedSim(scene, sim_config, navgraph=navgraph, seed=seed)
    start = start or choose_start(scene, sim.navgraph, config)
    route = plan_survey_route(scene, sim.navgraph, np.array(start.xyz_world), config)
    agent = SurveyAgent(sim.navgraph, sim_config.body, route, config)
    episode = Episode(f"survey_{scene.name}_{config.seed}", scene.name, start.xyz_world, start.yaw_rad, "", (),
                      math.inf, 0.0, info_extra={"survey": True})
    return SurveySession(sim, agent, route, start, episode)


def record_survey(scene: Scene, sim_config: SimConfig | None = None, config: SurveyConfig | None = None,
                  seed: int = 0) -> Iterator[Observation]:
    """Run a survey of `scene` and yield each observation (the first one after reset included)."""
    return start_survey(scene, sim_config, config, seed).observations()
