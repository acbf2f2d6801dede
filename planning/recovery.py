"""The recovery state S_rec (paper §3.6): stuck detection and the two recoveries.

    is_stuck              ‖mean of the last N_rec positions − latest position‖ < D_rec
    recovery_kind         far frontier (> far_threshold_m) or near frontier
    ompl_grid_path        far: a collision-free path on the floor's 2D visibility map
                          (OMPL RRTConnect in R², clearance-checked, simplified, re-checked)
    segment_clear         the exact cell walk behind OMPL's motion checks and the re-check
    interval_waypoints    far: intermediate points every `waypoint_interval_m` along it
    near_recovery_actions near: fine-grained actions (back out towards the most open
                          direction, then re-aim at the goal) — the geometric stand-in
                          for the paper's MLLM-given actions

The paper plans the far path with A* on the visibility map; `paths.shortest_path` is that
grid search, and `ompl_grid_path` the sampling-based planner the project uses for recovery
(any-angle polylines with few vertices, natural intermediate points).

Clearance. A state is valid when its cell is free on the visibility map (explored, unless
`allow_unknown`) and the distance from the cell's centre to the nearest obstacle cell's
centre (cv2.distanceTransform of the obstacle layer) exceeds radius + half a cell
(REFERENCE.md, "OMPL 2.0 bindings"): the half cell is the obstacle cell's own extent.
A motion is valid when every cell the segment crosses is valid — an exact grid walk
(`segment_clear`) installed as OMPL's MotionValidator, so shortcuts cannot graze a corner
between samples (with OMPL's own half-cell sampling, 11 of 54 simplified paths on the
office map below did, and fell back to the jagged raw path; with the exact check none, at
the same speed). The returned polyline is re-checked with the same exact walk.

Locality. OMPL samples only in the start/goal bounding box grown by `window_margin_m` (or
half the start–goal distance), doubled until start and goal are 4-connected on the valid
cells inside it; without that, RRTConnect on a 40 m map returned a 31 m path for a 4.4 m
trip through the next room.

Planner choice, measured on this 2-core machine with the defaults (0.05 m clearance
margin, exact motion check). Office map, 800 × 800 cells (4 m rooms, 1 m doors), 50
start/goal pairs ≤ 10 m apart; length relative to the 8-connected grid geodesic (an
any-angle path can be ~5 % shorter) as median / 90th percentile, time per call including
the clearance map: RRTConnect ×1 0.99 / 1.39, 13 ms; RRTConnect ×3 (the default
`restarts`) 0.98 / 1.11, 19 ms (p90 25 ms); RRT ×1 1.00 / 1.39; RRT ×3 0.97 / 1.02, 20 ms;
BIT* 0.96 / 0.99 but it spends its whole time limit (210 ms at 0.2 s), so its result
depends on the clock, not only the seed; PRM grows its roadmap in a second thread and was
not reproducible from the seed. 400 × 400 cells of 5 m rooms with 0.7 m doors, 40 pairs:
RRTConnect ×3 0.98 / 1.08, median 26 ms (p90 75 ms); RRT ×3 0.99 / 1.10, 31 ms (p90 96 ms).
RRTConnect is the default: fastest to a first solution through narrow doors (bidirectional),
reproducible; three restarts remove most of its detours through a neighbouring room.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
from collections.abc import Iterator
from typing import Literal

import cv2
import numpy as np
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.planning.paths import free_run_m, nearest_traversable, path_length_m
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

log = logging.getLogger(__name__)


class RecoveryConfig(BaseModel):
    """Stuck detector (N_rec, D_rec) and the far/near recoveries of paper §3.6."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_rec: int = Field(
        default=20, ge=2,
        description="N_rec: positions (steps) averaged by the stuck test; ASCENT's 20-step progress window "
        "(REFERENCE.md, 'ASCENT multi-floor').",
    )
    d_rec_m: float = Field(
        default=0.3, gt=0,
        description="D_rec (m): stuck when the latest position is closer than this to the mean of the last "
        "N_rec; ASCENT's 0.3 m progress threshold.",
    )
    far_threshold_m: float = Field(
        default=2.0, gt=0,
        description="Frontiers farther than this (m, straight line) get the far recovery (path + waypoints), "
        "nearer ones the near recovery (fine-grained actions).",
    )
    waypoint_interval_m: float = Field(default=1.0, gt=0, description="Spacing of the intermediate waypoints along the far path (m).")
    planner: Literal["RRTConnect", "RRT", "PRM", "BITstar"] = Field(
        default="RRTConnect",
        description="OMPL geometric planner. PRM grows its roadmap in a second thread, so it is not reproducible "
        "from the seed; BITstar spends the whole time limit improving its path.",
    )
    planner_time_s: float = Field(default=0.5, gt=0, description="OMPL solve time limit (s).")
    window_margin_m: float = Field(
        default=2.0, gt=0,
        description="OMPL samples in the start/goal bounding box grown by max(this, half the start-goal "
        "distance) (m), doubled until start and goal are connected inside it: keeps RRT paths local.",
    )
    simplify: bool = Field(default=True, description="Shortcut-simplify the OMPL path (then re-check it).")
    motion_check: Literal["exact", "discrete"] = Field(
        default="exact",
        description="How OMPL checks a motion: 'exact' walks every grid cell the segment crosses (a Python "
        "MotionValidator); 'discrete' is OMPL's own state sampling every half cell (C++, faster, but its "
        "shortcuts can graze corners and then fall back to the jagged unsimplified path).",
    )
    seed: int = Field(default=1, ge=1, description="ou.RNG.setSeed before every plan (OMPL ignores 0).")
    restarts: int = Field(
        default=3, ge=1,
        description="Plans made (seeds seed, seed+1, …); the shortest valid one is kept. One RRTConnect plan "
        "now and then detours through a neighbouring room; three cut the 90th-percentile length over the "
        "geodesic from 1.39 to 1.11 for ~1.5 × the time (module docstring).",
    )
    clearance_margin_m: float = Field(
        default=0.05, ge=0,
        description="Clearance required beyond radius + half a cell (m). A body on 30°-spaced headings drifts "
        "up to 0.065 m sideways per step; in a stress run (120 random clutter maps) the waypoint follower "
        "reached all 97 OMPL paths planned with 0.05 m, but only 102 of 109 planned with 0: it is blocked in "
        "passages under ≈ 0.5 m wide, which the margin removes.",
    )
    allow_unknown: bool = Field(
        default=False,
        description="Let the far path cross unexplored cells; by default it stays on the seen free space.",
    )
    snap_m: float = Field(
        default=0.6, ge=0,
        description="A start or goal on an invalid cell (frontier cells border the unknown; a stuck body hugs "
        "a wall) is moved to the nearest valid cell within this distance (m).",
    )
    backout_m: float = Field(default=0.5, gt=0, description="Near recovery: how far to back out (m, whole forward steps).")
    probe_m: float = Field(default=1.0, gt=0, description="Near recovery: free run looked at along each heading (m).")
    goal_weight_m: float = Field(
        default=0.3, ge=0,
        description="Near recovery: free run (m) that pointing straight at the goal is worth when ranking "
        "headings (score = free run + goal_weight · cos(angle to goal)).",
    )


# ---------------------------------------------------------------- stuck detection


def is_stuck(positions_xy: NDArray[np.float64], n_rec: int, d_rec_m: float) -> bool:
    """S_rec trigger: ‖mean(last n_rec positions) − latest position‖ < d_rec_m.

    positions_xy: (T, 2) (or (T, 3)) positions, oldest first, one per step. False while
    fewer than n_rec positions are known. Turning on the spot counts as not moving: callers
    should not feed the initial look-around turns.
    """
    p = np.asarray(positions_xy, float)
    if p.ndim != 2 or len(p) < n_rec:
        return False
    last = p[-n_rec:]
    return bool(np.linalg.norm(last.mean(axis=0) - last[-1]) < d_rec_m)


def recovery_kind(pose_xy: NDArray[np.float64], goal_xy: NDArray[np.float64], config: RecoveryConfig) -> Literal["far", "near"]:
    """Which recovery a frontier gets: straight-line distance above `far_threshold_m` → 'far'."""
    d = float(np.linalg.norm(np.asarray(goal_xy, float)[:2] - np.asarray(pose_xy, float)[:2]))
    return "far" if d > config.far_threshold_m else "near"


# ---------------------------------------------------------------- clearance


def clearance_map_m(obstacle: NDArray[np.bool_], cell_m: float) -> NDArray[np.float32]:
    """(H, W) distance (m) from each cell centre to the nearest obstacle cell centre.

    cv2.distanceTransform (exact Euclidean, DIST_MASK_PRECISE); a grid without obstacles
    gets a large constant.
    """
    free = np.ascontiguousarray(~np.asarray(obstacle, bool)).astype(np.uint8)
    if free.all():
        return np.full(free.shape, np.float32(1e6))
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(cell_m)


def valid_cells(layers: FloorLayers, radius_m: float, allow_unknown: bool, margin_m: float = 0.0) -> NDArray[np.bool_]:
    """Cells an R² state may lie in: clearance > radius + half a cell (+ margin_m), and
    explored unless `allow_unknown`."""
    ok = clearance_map_m(layers.obstacle | layers.drops, layers.frame.cell_m) > radius_m + 0.5 * layers.frame.cell_m + margin_m
    return ok if allow_unknown else ok & layers.explored


def _valid_points(valid: NDArray[np.bool_], frame: GridFrame, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
    i, j, inside = frame.ij_from_xy(xy)
    out = np.zeros(len(i), bool)
    out[inside] = valid[i[inside], j[inside]]
    return out


def segment_clear(valid_bytes: bytes, shape: tuple[int, int], a_ij: tuple[float, float], b_ij: tuple[float, float]) -> bool:
    """Every cell the straight segment a → b passes through is valid (exact grid traversal).

    a_ij, b_ij: points in continuous cell coordinates ((x − ox)/cell, (y − oy)/cell);
    valid_bytes: the valid mask as C-order uint8 bytes (1 = valid). Amanatides–Woo voxel
    walk in plain Python with early exit (a few µs per metre; OMPL calls it ~10³ times per
    plan). A segment through a grid vertex only touches the two cells beside it at a point:
    they are not visited.
    """
    n_i, n_j = shape
    x, y = a_ij
    bx, by = b_ij
    i, j = math.floor(x), math.floor(y)
    i_end, j_end = math.floor(bx), math.floor(by)
    dx, dy = bx - x, by - y
    step_i = 1 if dx > 0 else -1
    step_j = 1 if dy > 0 else -1
    inf = math.inf
    t_dx = abs(1.0 / dx) if dx != 0 else inf
    t_dy = abs(1.0 / dy) if dy != 0 else inf
    t_x = ((i + 1 - x) if dx > 0 else (x - i)) * t_dx if dx != 0 else inf
    t_y = ((j + 1 - y) if dy > 0 else (y - j)) * t_dy if dy != 0 else inf
    for _ in range(abs(i_end - i) + abs(j_end - j) + 1):
        if not (0 <= i < n_i and 0 <= j < n_j) or valid_bytes[i * n_j + j] != 1:
            return False
        if i == i_end and j == j_end:
            return True
        if t_x < t_y:
            i += step_i
            t_x += t_dx
        elif t_y < t_x:
            j += step_j
            t_y += t_dy
        else:  # through a vertex
            i += step_i
            j += step_j
            t_x += t_dx
            t_y += t_dy
    return i == i_end and j == j_end and 0 <= i < n_i and 0 <= j < n_j and valid_bytes[i * n_j + j] == 1


def polyline_valid(valid: NDArray[np.bool_], frame: GridFrame, path_xy: NDArray[np.float64]) -> bool:
    """Every cell that any segment of the (K, 2) polyline passes through is valid (exact)."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    g = (p - np.asarray(frame.origin_xy_m)) / frame.cell_m
    vb = np.ascontiguousarray(valid, np.uint8).tobytes()
    if len(g) == 1:
        return segment_clear(vb, frame.shape, tuple(g[0]), tuple(g[0]))
    return all(segment_clear(vb, frame.shape, tuple(a), tuple(b)) for a, b in itertools.pairwise(g.tolist()))


def densify(path_xy: NDArray[np.float64], step_m: float) -> NDArray[np.float64]:
    """The polyline's vertices plus points at most `step_m` apart on every segment."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    if len(p) < 2:
        return p
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step_m))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


# ---------------------------------------------------------------- far recovery: OMPL path


@contextlib.contextmanager
def _ompl_log_level(level: object) -> Iterator[None]:
    from ompl import util as ou

    previous = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


def _states_xy(path: object) -> NDArray[np.float64]:
    xy = [[s[0], s[1]] for s in path.getStates()]  # type: ignore[attr-defined]
    return np.asarray(xy, dtype=np.float64).reshape(-1, 2)


def ompl_grid_path(
    layers: FloorLayers,
    start_xy: NDArray[np.float64],
    goal_xy: NDArray[np.float64],
    config: RecoveryConfig = RecoveryConfig(),  # noqa: B008 - frozen, immutable default
    body: AgentBody = AgentBody(),  # noqa: B008
) -> NDArray[np.float64] | None:
    """A collision-free (K, 2) world-xy polyline start → goal on the floor's map, or None.

    OMPL `config.planner` in R² (states: `valid_cells` with the body's radius; motions: the
    exact grid walk, or OMPL's half-cell sampling with `motion_check='discrete'`), sampling in
    a start/goal window (module docstring). Each of `config.restarts` plans (seeds seed,
    seed+1, …; `ou.RNG.setSeed` before each, so the result is reproducible) is shortcut-
    simplified (`PathSimplifier.simplifyMax`) and every segment re-checked cell by cell; a
    simplified path that cuts a corner is replaced by its unsimplified one. The shortest
    survivor is returned. path[0] / path[-1] are the start / goal, or the valid cells they
    were snapped to (`config.snap_m`). None: no valid cell near start or goal, not
    connected, or no plan within `planner_time_s` per restart.
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    frame = layers.frame
    valid = valid_cells(layers, body.radius_m, config.allow_unknown, config.clearance_margin_m)
    ends = []
    for xy in (start_xy, goal_xy):
        p = np.asarray(xy, float).reshape(2)
        if not _valid_points(valid, frame, p[None])[0]:
            snapped = nearest_traversable(valid, frame, p, config.snap_m) if config.snap_m > 0 else None
            if snapped is None:
                log.debug("ompl_grid_path: %s has no valid cell within %.2f m", p, config.snap_m)
                return None
            p = snapped
        ends.append(p)
    start, goal = ends
    if np.allclose(start, goal):
        return np.vstack([start, goal])

    # Sampling bounds: the start/goal box grown by a margin, doubled while start and goal are
    # not 4-connected inside it (checked on the cells, so OMPL never spends its time limit on
    # an infeasible box); a goal in another component of the whole map → None at once.
    cell = frame.cell_m
    container = _bbox_cells(valid)
    (si, sj), (gi, gj) = (_cell(frame, start), _cell(frame, goal))
    margin = max(1, math.ceil(max(config.window_margin_m, 0.5 * float(np.linalg.norm(goal - start))) / cell))
    while True:
        box = (max(container[0], min(si, gi) - margin), min(container[1], max(si, gi) + margin + 1),
               max(container[2], min(sj, gj) - margin), min(container[3], max(sj, gj) + margin + 1))
        if _connected(valid, box, (si, sj), (gi, gj)):
            break
        if box == container:
            log.debug("ompl_grid_path: start and goal are not connected on the valid cells")
            return None
        margin *= 2
    lo = frame.xy_from_ij(box[0], box[2]) - 0.5 * cell
    hi = frame.xy_from_ij(box[1] - 1, box[3] - 1) + 0.5 * cell
    ox, oy = frame.origin_xy_m
    n_i, n_j = frame.shape
    valid_bytes = np.ascontiguousarray(valid, np.uint8).tobytes()  # fast lookups: ~10⁴ checks per plan

    def is_valid(state: object) -> bool:
        i = math.floor((state[0] - ox) / cell)  # type: ignore[index]
        j = math.floor((state[1] - oy) / cell)  # type: ignore[index]
        return 0 <= i < n_i and 0 <= j < n_j and valid_bytes[i * n_j + j] == 1

    class _ExactMotion(ob.MotionValidator):
        def checkMotion(self, a: object, b: object, *_: object) -> bool:
            return segment_clear(valid_bytes, (n_i, n_j), ((a[0] - ox) / cell, (a[1] - oy) / cell),  # type: ignore[index]
                                 ((b[0] - ox) / cell, (b[1] - oy) / cell))  # type: ignore[index]

    best: NDArray[np.float64] | None = None
    for attempt in range(config.restarts):
        with _ompl_log_level(ou.LogLevel.LOG_NONE):
            ou.RNG.setSeed(config.seed + attempt)  # logs an error when reseeding; the reseed takes effect
        with _ompl_log_level(ou.LogLevel.LOG_WARN):
            space = ob.RealVectorStateSpace(2)
            bounds = ob.RealVectorBounds(2)
            for k in range(2):
                bounds.setLow(k, float(lo[k]))
                bounds.setHigh(k, float(hi[k]))
            space.setBounds(bounds)
            ss = og.SimpleSetup(space)
            ss.setStateValidityChecker(is_valid)
            si = ss.getSpaceInformation()
            if config.motion_check == "exact":
                si.setMotionValidator(_ExactMotion(si))
            else:
                si.setStateValidityCheckingResolution(0.5 * cell / space.getMaximumExtent())
            s_state, g_state = space.allocState(), space.allocState()
            s_state[0], s_state[1] = float(start[0]), float(start[1])
            g_state[0], g_state[1] = float(goal[0]), float(goal[1])
            ss.setStartAndGoalStates(s_state, g_state)
            ss.setPlanner(getattr(og, config.planner)(si))
            ss.solve(config.planner_time_s)
            if not ss.haveExactSolutionPath():
                log.debug("ompl_grid_path: no exact solution in %.2f s (seed %d)", config.planner_time_s,
                          config.seed + attempt)
                continue
            path = ss.getSolutionPath()
            raw = _states_xy(path)
            if config.simplify:
                og.PathSimplifier(si).simplifyMax(path)
            simplified = _states_xy(path)
        # The re-check (exact cell traversal of every segment): a shortcut that cuts a corner
        # between discrete motion checks falls back to the unsimplified path.
        if polyline_valid(valid, frame, simplified):
            candidate = simplified
        elif config.simplify and polyline_valid(valid, frame, raw):
            log.debug("ompl_grid_path: simplified path cuts a corner; using the unsimplified one")
            candidate = raw
        else:
            continue
        if best is None or path_length_m(candidate) < path_length_m(best):
            best = candidate
    return best


def _cell(frame: GridFrame, xy: NDArray[np.float64]) -> tuple[int, int]:
    i, j, _ = frame.ij_from_xy(np.asarray(xy, float).reshape(1, 2))
    return int(i[0]), int(j[0])


def _bbox_cells(mask: NDArray[np.bool_]) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _connected(
    valid: NDArray[np.bool_], box: tuple[int, int, int, int], a: tuple[int, int], b: tuple[int, int]
) -> bool:
    """Cells a and b are 4-connected through valid cells inside box (i0, i1, j0, j1)."""
    i0, i1, j0, j1 = box
    _, labels = cv2.connectedComponents(valid[i0:i1, j0:j1].astype(np.uint8), connectivity=4)
    return bool(labels[a[0] - i0, a[1] - j0] == labels[b[0] - i0, b[1] - j0])


def interval_waypoints(
    path_xy: NDArray[np.float64], interval_m: float, corner_deg: float | None = None
) -> NDArray[np.float64]:
    """(M, 2) points every `interval_m` of arc length along a polyline, ending at its goal.

    The start itself is not a waypoint; a last interval point closer than a tenth of the
    interval to the goal is dropped (the goal replaces it). corner_deg: also keep every
    vertex where the path turns by more than this angle, and restart the count there, so
    the straight lines between consecutive waypoints stay on the path (use with simplified
    polylines; None = arc-length sampling only).
    """
    p = np.asarray(path_xy, float).reshape(-1, 2)
    if len(p) == 0:
        return p
    if len(p) == 1:
        return p.copy()
    pieces = [0]
    if corner_deg is not None:
        d = np.diff(p, axis=0)
        heading = np.arctan2(d[:, 1], d[:, 0])
        turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
        pieces += [int(k) + 1 for k in np.flatnonzero(turn > np.radians(corner_deg))]
    pieces.append(len(p) - 1)
    out = []
    for a, b in itertools.pairwise(pieces):
        seg = p[a : b + 1]
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(seg, axis=0), axis=1))])
        total = cum[-1]
        s = np.arange(interval_m, total, interval_m)
        s = s[total - s >= 0.1 * interval_m]
        out.append(np.column_stack([np.interp(s, cum, seg[:, 0]), np.interp(s, cum, seg[:, 1])]))
        out.append(seg[-1:])
    return np.vstack(out)


# ---------------------------------------------------------------- near recovery: fine-grained actions


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _turns(k: int, n: int) -> list[Action]:
    """Actions for k turn steps counter-clockwise out of n per revolution, the shorter way."""
    k %= n
    return [Action.TURN_LEFT] * k if k <= n - k else [Action.TURN_RIGHT] * (n - k)


def near_recovery_actions(
    layers: FloorLayers,
    pose_xy: NDArray[np.float64],
    yaw: float,
    goal_xy: NDArray[np.float64],
    config: RecoveryConfig = RecoveryConfig(),  # noqa: B008 - frozen, immutable default
    body: AgentBody = AgentBody(),  # noqa: B008
) -> list[Action]:
    """Fine-grained actions for a near frontier: back out to open space and re-aim.

    The headings reachable by turning (yaw + k·turn_angle) are ranked by their free run
    (`paths.free_run_m` on the obstacle layer, up to `probe_m`) plus goal_weight·cos(angle
    to goal). If the heading nearest the goal bearing has a free forward step, the answer
    is: turn to it, one MOVE_FORWARD. Otherwise: turn to the best heading with a free step,
    MOVE_FORWARD ⌊min(run, backout_m)/step⌋ times (≥ 1), then turn to the heading nearest the
    goal bearing from the predicted position. When no heading has a free step, turn to the
    best-scoring other heading (a half turn if every run is 0), which refreshes the map ahead.
    Pure: the same inputs give the same actions.
    """
    pose = np.asarray(pose_xy, float).reshape(2)
    goal = np.asarray(goal_xy, float).reshape(2)
    obstacle = layers.blocked
    frame = layers.frame
    n = max(1, round(360.0 / body.turn_angle_deg))
    turn = 2 * math.pi / n
    step = body.forward_step_m
    headings = [yaw + k * turn for k in range(n)]
    runs = np.array([free_run_m(obstacle, frame, pose, h, body.radius_m, config.probe_m) for h in headings])

    def nearest_k(from_xy: NDArray[np.float64]) -> int:
        bearing = math.atan2(goal[1] - from_xy[1], goal[0] - from_xy[0])
        return round(_wrap(bearing - yaw) / turn) % n

    k_goal = nearest_k(pose)
    if runs[k_goal] >= step:
        return [*_turns(k_goal, n), Action.MOVE_FORWARD]
    bearing = math.atan2(goal[1] - pose[1], goal[0] - pose[0])
    score = np.minimum(runs, config.probe_m) + config.goal_weight_m * np.cos(np.array(headings) - bearing)
    can_step = runs >= step
    if not can_step.any():  # shut in: turn to look elsewhere (never an empty answer)
        if runs.max() <= 0.0:
            return _turns(n // 2, n)
        score[0] = -np.inf
        return _turns(int(np.argmax(score)), n)
    score[~can_step] = -np.inf
    k_best = int(np.argmax(score))
    n_fwd = max(1, int(min(runs[k_best], config.backout_m) // step))
    end = pose + n_fwd * step * np.array([math.cos(headings[k_best]), math.sin(headings[k_best])])
    k_aim = nearest_k(end)
    return [*_turns(k_best, n), *[Action.MOVE_FORWARD] * n_fwd, *_turns(k_aim - k_best, n)]
