"""The AERR agent: an explicit state machine over EXPLORE, RECOVER and REMINISCE (paper Sec. 3.4).

Per step (`act`): map the frame → perceive (value map, target detections) → run the
handler of the current mode, which returns an action or an event; an event looks up the
next mode in `TRANSITIONS` and that mode's handler runs in the same step.

Modes: SPIN (look around at the start and on a new floor), EXPLORE (fast thinking:
argmax J(f); slow thinking at doorframes: the reasoner picks a region's frontier),
RECOVER (far goal: OMPL path cut into waypoints; near goal: fine-grained actions),
REMINISCE (stage 1: revisit unconfirmed sightings and keypoints the reasoner picks;
stage 2: go to a staircase, or the keypoint most likely to lead to one), CLIMB (follow
the stair's tread line to the next floor), NAVIGATE (approach a confirmed target and
STOP), INSPECT (walk to the edge of a hole in the floor and look down into it: a
staircase going down shows no tread to a level camera, only rays that pass through the
floor, `FloorLayers.drops`), DONE.

Beyond the paper: a floor is left for known stairs to an unexplored floor after
`floor_budget_steps` of exploration (the paper waits for the frontiers to run out), while
`floor_change_min_steps_left` steps remain, and finished later, once another floor is
exhausted; stairs the detector saw but the geometry did not map are looked at from their
foot (level) or head (tilted down) in S_rem's stage 2 (`stair_sightings.py`); with the
budget spent and only a railing seen, exploration keeps beside the railing, whose gap shows
the treads going down (`_railing_cells`); an exhausted floor reopens its dropped frontiers
once before STOP; I(f) carries a travel cost (`ObjectiveConfig.information_travel_scale_m`);
a frontier choice and its path are kept `replan_every_steps` steps.
"""

from __future__ import annotations

import enum
import itertools
import logging
import math
import time
import traceback
import zlib
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.perception import (
    Detector,
    ImageTextScorer,
    ObjectTagger,
    Reasoner,
    RegionDescription,
    RoomClassifier,
    Situation,
    split_by_doorframes,
)
from aerrnav.agent.stair_sightings import Sighting, StairSightings
from aerrnav.agent.targets import TargetCandidate, TargetMemory
from aerrnav.datasets.env import Action, AgentBody, Observation
from aerrnav.datasets.episode import Episode
from aerrnav.mapping3d.layers import FloorLayers, hfov_rad_from_K
from aerrnav.mapping3d.mapper import Mapper
from aerrnav.mapping3d.stairs import StairDetection
from aerrnav.planning.follower import WaypointFollower
from aerrnav.planning.frontiers import Frontier, explored_window, floor_frontiers
from aerrnav.planning.information import fov_cells, fov_window, information_gains
from aerrnav.planning.keypoints import KeypointGraph
from aerrnav.planning.objective import (
    FrontierChoice,
    alpha_beta,
    choose_frontier,
    exploration_reward_from,
    frontier_values,
    score_frontiers,
    travel_discounted_information,
)
from aerrnav.planning.paths import (
    distance_field,
    nearest_reachable,
    nearest_traversable,
    shortest_path,
    traversable_mask,
)
from aerrnav.planning.recovery import (
    interval_waypoints,
    is_stuck,
    near_recovery_actions,
    ompl_grid_path,
    recovery_kind,
)
from aerrnav.planning.value_map import frontier_semantic_scores, fuse_frame_in_place
from numpy.typing import NDArray
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)


def detector_seed(episode_id: str) -> int:
    """The noise seed of an episode: crc32, not hash(), whose str values change between processes."""
    return zlib.crc32(episode_id.encode())


class Mode(enum.Enum):
    SPIN = "spin"
    EXPLORE = "explore"
    RECOVER = "recover"
    REMINISCE = "reminisce"
    CLIMB = "climb"
    INSPECT = "inspect"
    NAVIGATE = "navigate"
    DONE = "done"


# (mode, event) -> next mode. Every transition has a test in tests/test_aerr_agent.py.
TRANSITIONS: dict[tuple[Mode, str], Mode] = {
    (Mode.SPIN, "spin_done"): Mode.EXPLORE,
    (Mode.SPIN, "target_confirmed"): Mode.NAVIGATE,
    (Mode.EXPLORE, "target_confirmed"): Mode.NAVIGATE,
    (Mode.EXPLORE, "stuck"): Mode.RECOVER,
    (Mode.EXPLORE, "no_frontiers"): Mode.REMINISCE,
    (Mode.EXPLORE, "floor_budget_spent"): Mode.REMINISCE,
    (Mode.EXPLORE, "drop_seen"): Mode.INSPECT,
    (Mode.INSPECT, "inspected"): Mode.EXPLORE,
    (Mode.INSPECT, "target_confirmed"): Mode.NAVIGATE,
    (Mode.RECOVER, "recovered"): Mode.EXPLORE,
    (Mode.RECOVER, "target_confirmed"): Mode.NAVIGATE,
    (Mode.REMINISCE, "target_confirmed"): Mode.NAVIGATE,
    (Mode.REMINISCE, "new_frontiers"): Mode.EXPLORE,
    (Mode.REMINISCE, "stairs_reached"): Mode.CLIMB,
    (Mode.REMINISCE, "exhausted"): Mode.DONE,
    (Mode.CLIMB, "new_floor"): Mode.SPIN,
    (Mode.CLIMB, "climb_failed"): Mode.REMINISCE,
    (Mode.NAVIGATE, "target_rejected"): Mode.EXPLORE,
    (Mode.NAVIGATE, "reached"): Mode.DONE,
}


_STAIR_CUES = ("stairs", "railing")  # detections kept by StairSightings (a railing fences a flight going down)
_STAIR_SEARCH = ("stair_sighting", "stair_keypoint")  # stage-2 places of S_rem, visited then looked around

_SWEEP = (Action.TURN_LEFT, Action.TURN_RIGHT, Action.TURN_RIGHT, Action.TURN_LEFT)  # one turn either side and back
_CLIMB_OFFSETS_M = (0.0, 0.15, -0.15, 0.3, -0.3, 0.45, -0.45)  # sideways aim shifts on a blocked climb

# Modes that side-step after a blocked MOVE_FORWARD (CLIMB and RECOVER handle contact themselves).
_BUMP_MODES = (Mode.EXPLORE, Mode.NAVIGATE, Mode.REMINISCE, Mode.INSPECT)


@dataclass
class StepRecord:
    """What one step decided, for logs and pictures."""

    step: int
    mode: str
    events: list[str]
    action: str
    floor_id: int | None
    frontier_xy_m: tuple[float, float] | None = None
    J_terms: dict[str, float] = field(default_factory=dict)  # V, I, alpha, beta, ER, J, U_share (|U(k)|/|E|)
    reasoner: str = ""
    compute_ms: float = 0.0
    error: str = ""


@dataclass
class AgentState:
    """Everything the agent remembers within an episode (reset per episode)."""

    mode: Mode = Mode.SPIN
    step: int = 0
    target: str = ""
    floor_id: int | None = None
    positions_xy: list[tuple[float, float]] = field(default_factory=list)
    spin_left: int = 0
    goal: FrontierChoice | None = None
    goal_steps: int = 0
    goal_failures: dict[tuple[int, int], int] = field(default_factory=dict)
    dropped_xy: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    slow_hold: int = 0
    last_slow_step: int = -10_000
    frontiers_seen: int = 0
    recover_queue: list[Action] = field(default_factory=list)
    recover_waypoints: list[tuple[float, float]] = field(default_factory=list)
    recover_steps: int = 0
    navigate: TargetCandidate | None = None
    approach: tuple[int, tuple[float, float]] | None = None  # (step chosen, xy m) of the target's approach cell
    navigate_steps: int = 0
    reminisce_queue: list[tuple[str, tuple[float, float]]] = field(default_factory=list)
    reminisce_started: bool = False
    reminisce_visit_steps: int = 0
    climb: StairDetection | None = None
    climb_from_floor: int | None = None
    climb_steps: int = 0
    climb_pitch: int = 0
    climb_bumps: int = 0
    climb_level_steps: int = 0  # steps in a row on the new floor's level during a climb
    came_up_at: dict[int, tuple[float, float]] = field(default_factory=dict)  # floor -> where a climb up ended (xy m)
    failed_stairs: list[tuple[float, float]] = field(default_factory=list)
    look_queue: list[Action] = field(default_factory=list)  # a tilted look at a flight's head (S_rem)
    sighting_down: bool = False  # the stair sighting being visited is a flight's head (going down)
    # (queued stairs xy, mapped entry xy, where the visit walks) of a staircase visit, m (`_visit_entry`)
    visit_entry: tuple[tuple[float, float], NDArray[np.float64], NDArray[np.float64]] | None = None
    railing_focus_choices: dict[int, int] = field(default_factory=dict)  # floor -> frontier choices beside a railing
    inspect_xy: tuple[float, float] | None = None
    inspect_queue: list[Action] = field(default_factory=list)
    inspect_steps: int = 0
    inspect_spots: list[tuple[float, float]] = field(default_factory=list)
    inspect_looked: bool = False
    inspect_unreachable: int = 0
    floor_explore_steps: dict[int, int] = field(default_factory=dict)
    budget_reminisce: bool = False
    inspected_cells: dict[int, NDArray[np.bool_]] = field(default_factory=dict)
    explored_floors: set[int] = field(default_factory=set)
    left_early: set[int] = field(default_factory=set)  # floors left on the floor budget, not exhausted
    reopened_floors: set[int] = field(default_factory=set)
    stairs_near_steps: int = 0
    bump_queue: list[Action] = field(default_factory=list)
    path_cache: _PathCache | None = None
    pinches: dict[int, list[tuple[float, float]]] = field(default_factory=dict)  # floor -> passages the follower refused (xy m)
    pinch_masks: dict[int, tuple[int, NDArray[np.bool_]]] = field(default_factory=dict)  # floor -> (pinches drawn, cells)
    goal_chosen_step: int = -10_000
    bumps: int = 0
    bump_xy: tuple[float, float] | None = None  # where the current count of bumps began (m)
    contacts_cleared: int = 0  # times the bump contacts were forgotten for want of any path
    bumped_headings: set[int] = field(default_factory=set)  # heading indices (turn steps) that bumped here
    errors: int = 0
    records: list[StepRecord] = field(default_factory=list)


@dataclass
class _PathCache:
    """A planned path (world xy, m), its goal, its mask kind and the step it was planned at."""

    path_xy: NDArray[np.float64]
    goal_xy: tuple[float, float]
    allow_unknown: bool
    step: int


@dataclass
class _Step:
    """The per-step context the handlers read."""

    observation: Observation
    xy: NDArray[np.float64]
    yaw: float
    layers: FloorLayers | None
    hfov: float
    events: list[str] = field(default_factory=list)
    record: dict[str, Any] = field(default_factory=dict)


def _xy_tuple(point: NDArray[np.float64] | tuple[float, ...]) -> tuple[float, float]:
    """(x, y) of a point (its first two coordinates) as plain floats, m."""
    return float(point[0]), float(point[1])


def _bearing_rad(ctx: _Step, xy: NDArray[np.float64] | tuple[float, float]) -> float:
    """Bearing of a world point from the agent's heading, in [−π, π) (rad; > 0 to the left)."""
    bearing = math.atan2(xy[1] - ctx.xy[1], xy[0] - ctx.xy[0]) - ctx.yaw
    return (bearing + math.pi) % (2 * math.pi) - math.pi


class AerrAgent:
    """Implements the `Agent` protocol (`reset(episode)`, `act(observation)`)."""

    name = "aerr"

    def __init__(self, config: AerrConfig, detector: Detector, scorer: ImageTextScorer, room_classifier: RoomClassifier,
                 tagger: ObjectTagger, reasoner: Reasoner, instance_categories: dict[int, str] | None = None,
                 body: AgentBody | None = None) -> None:
        self.config = config
        self.detector, self.scorer, self.rooms, self.tagger, self.reasoner = detector, scorer, room_classifier, tagger, reasoner
        self.instance_categories = instance_categories or {}
        self.body = body or AgentBody()
        self.follower = WaypointFollower(config.follower, self.body)
        self.state = AgentState()
        self.mapper = Mapper(config.mapper)
        self.targets = TargetMemory(config.targets)
        self.stair_sightings = StairSightings(config.stair_sightings)
        self.keypoints = KeypointGraph()
        self._handlers = {Mode.SPIN: self._spin, Mode.EXPLORE: self._explore, Mode.RECOVER: self._recover,
                          Mode.REMINISCE: self._reminisce, Mode.CLIMB: self._climb, Mode.NAVIGATE: self._navigate,
                          Mode.INSPECT: self._inspect,
                          Mode.DONE: self._done}

    # -- protocol ---------------------------------------------------------------------------
    def reset(self, episode: Episode) -> None:
        self.state = AgentState(target=episode.object_category, spin_left=self.config.initial_spin_turns)
        self.mapper = Mapper(self.config.mapper)
        self.targets = TargetMemory(self.config.targets)
        self.stair_sightings = StairSightings(self.config.stair_sightings)
        self.keypoints = KeypointGraph()
        if hasattr(self.detector, "reset"):
            self.detector.reset(detector_seed(episode.episode_id))

    def act(self, observation: Observation) -> Action:
        t0 = time.perf_counter()
        s = self.state
        try:
            action, ctx = self._act(observation)
            error = ""
        except Exception:
            s.errors += 1
            error = traceback.format_exc(limit=4)
            log.error("step %d: agent error (%d so far)\n%s", s.step, s.errors, error)
            action, ctx = Action.TURN_LEFT, None
        if s.step >= self.config.K_max - 1:
            action = Action.STOP
        s.records.append(StepRecord(s.step, s.mode.value, ctx.events if ctx else ["error"], action.name, s.floor_id,
                                    ctx.record.get("frontier_xy") if ctx else None,
                                    ctx.record.get("J_terms", {}) if ctx else {}, ctx.record.get("reasoner", "") if ctx else "",
                                    1000 * (time.perf_counter() - t0), error))
        s.step += 1
        return action

    # -- the step ---------------------------------------------------------------------------
    def _act(self, obs: Observation) -> tuple[Action, _Step]:
        s = self.state
        update = self.mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
        s.floor_id = update.floor_id
        pose = obs.pose
        xy = np.array(pose.xyz_world[:2], float)
        s.positions_xy.append((float(xy[0]), float(xy[1])))
        layers = self.mapper.map[s.floor_id] if self.mapper.map is not None and s.floor_id in self.mapper.map else None
        ctx = _Step(obs, xy, pose.yaw_rad, layers, hfov_rad_from_K(obs.K, obs.depth_m.shape[1]))
        bumped = obs.collided and layers is not None and s.records and s.records[-1].action == Action.MOVE_FORWARD.name
        if not obs.collided and s.records and s.records[-1].action == Action.MOVE_FORWARD.name:
            s.bumped_headings.clear()
            if s.bump_xy is None or math.dist(s.bump_xy, xy) > self.config.bump_area_m:
                s.bumps, s.bump_xy = 0, None  # away from where the bumps began: a new count
        if bumped and layers is not None and s.mode in _BUMP_MODES:
            # A blocked step (a door jamb the map placed a few cm off, a low or thin object, a
            # ledge): mark the contact point (one cell at the body's front: paths keep a radius
            # from it, a doorway stays open) and side-step toward the freest heading.
            ahead = self.body.radius_m + 0.5 * layers.frame.cell_m
            layers.add_contact(xy + ahead * np.array([math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)]))
            self._begin_side_step(ctx)
        if s.mode in _BUMP_MODES and not s.bump_queue and self._turning_in_place():
            # Turns that cancel out with no step forward: the goal cannot be approached from here.
            self._begin_side_step(ctx)
            self._give_up_goal()
        if s.bump_queue and s.mode in _BUMP_MODES:
            self._perceive(ctx, update.new_doors)
            ctx.events.append("bump")
            return s.bump_queue.pop(0), ctx
        self._perceive(ctx, update.new_doors)
        for _ in range(4):  # an event switches mode; the new mode acts in the same step
            action, event = self._handlers[s.mode](ctx)
            if event is None:
                return (action if action is not None else Action.TURN_LEFT), ctx  # STOP is 0: test for None
            ctx.events.append(event)
            nxt = TRANSITIONS.get((s.mode, event))
            if nxt is None:
                raise RuntimeError(f"no transition from {s.mode} on {event!r}")
            self._enter(nxt, ctx)
        return Action.TURN_LEFT, ctx

    def _enter(self, mode: Mode, ctx: _Step) -> None:
        s = self.state
        s.mode = mode
        if mode is Mode.SPIN:
            s.spin_left = self.config.initial_spin_turns
            s.budget_reminisce = False
        elif mode is Mode.EXPLORE:
            s.goal, s.goal_steps = None, 0
            s.positions_xy = s.positions_xy[-1:]
        elif mode is Mode.REMINISCE:
            s.reminisce_started = False
        elif mode is Mode.RECOVER:
            s.recover_steps = 0
        elif mode is Mode.INSPECT:
            s.inspect_queue, s.inspect_steps, s.inspect_spots, s.inspect_looked = [], 0, [], False
            s.inspect_unreachable = 0

    # -- perception -------------------------------------------------------------------------
    def _perceive(self, ctx: _Step, new_doors: list) -> None:
        s, obs, layers = self.state, ctx.observation, ctx.layers
        if layers is not None:
            visible, origin = fov_window(layers.obstacle, layers.frame, ctx.xy, ctx.yaw, ctx.hfov,
                                         self.config.information.range_m)
            score = float(self.scorer.score(obs, s.target))
            fuse_frame_in_place(layers.value, layers.confidence, layers.frame, ctx.xy, ctx.yaw, ctx.hfov, score, visible,
                                origin, self.config.value_map)
        # One detector call for the target and, for S_rem's stair search, stairs and railings.
        stairs_wanted = self.config.use_reminiscing and layers is not None and s.floor_id is not None
        for detection in self.detector.detect(obs, [s.target, *_STAIR_CUES] if stairs_wanted else [s.target]):
            if detection.mask is None:
                continue
            if stairs_wanted and detection.category in _STAIR_CUES and s.target not in _STAIR_CUES:
                add = self.stair_sightings.add if detection.category == "stairs" else self.stair_sightings.add_railing
                add(detection.mask, obs.depth_m, obs.K, obs.T_world_cam, s.floor_id, layers.z_m)  # type: ignore[union-attr]
                continue
            self.targets.add_detection(detection.mask, obs.depth_m, obs.K, obs.T_world_cam, detection.category,
                                       detection.score, s.step, s.floor_id)
        self.targets.observe(obs.depth_m, obs.K, obs.T_world_cam, s.step)
        if s.floor_id is not None:
            self.keypoints.add_floor(s.floor_id)
            for door in new_doors:
                self.keypoints.add_entrance(s.floor_id, np.array(door.center_xy_m), door.normal_yaw_rad, s.step,
                                            description="doorway")

    def _target_event(self) -> str | None:
        return "target_confirmed" if self.targets.confirmed(self.state.floor_id) else None

    # -- movement helpers ---------------------------------------------------------------------
    def _move_to(self, ctx: _Step, goal_xy: NDArray[np.float64], allow_unknown: bool = True) -> Action | None:
        """One action toward a point on the current floor; None when reached or no path."""
        layers = ctx.layers
        if layers is None:
            return None
        stairs = self._may_take_stairs()
        traversable = traversable_mask(layers, allow_unknown=allow_unknown, stairs=stairs)
        unpinched = self._without_pinches(layers, traversable)
        path = self._cached_path(ctx, unpinched, goal_xy, allow_unknown)
        if path is None:
            path = shortest_path(unpinched, layers.frame, ctx.xy, goal_xy, snap_m=0.6)
            if path is None and unpinched is not traversable:  # a refused passage is the only way: try it
                path = shortest_path(traversable, layers.frame, ctx.xy, goal_xy, snap_m=0.6)
            if path is None and layers.contact_counts:
                # Bump contacts can seal the doorway the agent stands in: forget them (a real
                # obstacle is bumped, and marked, again) and plan once more.
                log.info("step %d: no path; %d contact cells cleared", self.state.step, layers.clear_contacts())
                self.state.contacts_cleared += 1
                traversable = traversable_mask(layers, allow_unknown=allow_unknown, stairs=stairs)
                path = shortest_path(traversable, layers.frame, ctx.xy, goal_xy, snap_m=0.6)
            self.state.path_cache = None if path is None else _PathCache(path, (float(goal_xy[0]), float(goal_xy[1])),
                                                                         allow_unknown, self.state.step)
        if path is None:
            return None
        # The follower sweeps the agent's radius itself: give it the raw obstacles (not the inflated ones).
        blocked = self._follower_obstacles(layers, ctx.xy, stairs)
        decision = self.follower.step(blocked, layers.frame, ctx.xy, ctx.yaw, path)
        if decision.status == "reached":
            return None
        if decision.action is None:
            # Blocked: the path hugs an obstacle closer than the follower's clearance (often along
            # an unknown side of a seen obstacle). Remember the passage refused: later plans avoid
            # it while another way exists (a plain plan back into it turned the agent round and
            # round). Plan again with that clearance; failing that, side-step toward the freest
            # heading (counted as a bump). Turning on the spot would not help: the follower's
            # headings do not depend on the yaw.
            margin = self.follower.config.clearance_margin_m + layers.frame.cell_m
            wide_mask = traversable_mask(layers, allow_unknown, margin_m=margin, stairs=stairs)
            self._remember_pinch(ctx, path, wide_mask)
            wide = shortest_path(wide_mask, layers.frame, ctx.xy, goal_xy, snap_m=0.6)
            if wide is not None:
                self.state.path_cache = _PathCache(wide, (float(goal_xy[0]), float(goal_xy[1])), allow_unknown, self.state.step)
                decision = self.follower.step(blocked, layers.frame, ctx.xy, ctx.yaw, wide)
                if decision.status == "reached":
                    return None
        if decision.action is None:
            self._begin_side_step(ctx)
            queue = self.state.bump_queue
            first = queue.pop(0)
            if self.state.mode not in _BUMP_MODES:
                queue.clear()  # RECOVER watches its own progress: one turn at a time
            return first
        return decision.action

    def _follower_obstacles(self, layers: FloorLayers, xy: NDArray[np.float64], stairs: bool) -> NDArray[np.bool_]:
        """The cells the follower's swept disc must miss. Off the stairs (`stairs` False) a flight's
        cells count too, as in `traversable_mask`: pure pursuit cuts corners, and cut the foot of
        a flight into its first tread. Those within the body's reach of `xy` do not, so that an
        agent standing on the flight's edge can step off."""
        if stairs or not layers.stairs.any():
            return layers.blocked
        reach_cells = (self.body.radius_m + self.follower.config.clearance_margin_m) / layers.frame.cell_m + 1.0
        i, j, _ = layers.frame.ij_from_xy(np.asarray(xy, float).reshape(1, 2))
        flight = layers.stairs.copy()
        cv2.circle(flight.view(np.uint8), (int(j[0]), int(i[0])), math.ceil(reach_cells), 0, -1)
        return layers.blocked | flight

    def _remember_pinch(self, ctx: _Step, path: NDArray[np.float64], wide_mask: NDArray[np.bool_]) -> None:
        """Note where a refused path first leaves the follower's clearance (`wide_mask`), within
        `pinch_lookahead_m` ahead of the agent and past its own cell."""
        layers = ctx.layers
        assert layers is not None
        d = np.linalg.norm(path - ctx.xy, axis=1)
        ahead = path[(d > layers.frame.cell_m * 1.5) & (d <= self.config.pinch_lookahead_m)]
        if len(ahead) == 0:
            return
        i, j, inside = layers.frame.ij_from_xy(ahead)
        narrow = inside & ~wide_mask[np.clip(i, 0, layers.frame.shape[0] - 1), np.clip(j, 0, layers.frame.shape[1] - 1)]
        if narrow.any():
            xy = ahead[int(np.argmax(narrow))]
            pinches = self.state.pinches.setdefault(self.state.floor_id or 0, [])
            if not any(math.dist(xy, p) < layers.frame.cell_m for p in pinches):  # the same passage again
                pinches.append((float(xy[0]), float(xy[1])))

    def _without_pinches(self, layers: FloorLayers, traversable: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """`traversable` with a disc of `pinch_radius_m` cleared at each refused passage of the
        floor (the same array when there is none). The discs are drawn once, as passages are added."""
        floor = self.state.floor_id or 0
        pinches = self.state.pinches.get(floor)
        if not pinches:
            return traversable
        drawn, refused = self.state.pinch_masks.get(floor, (0, np.zeros(layers.frame.shape, bool)))
        if drawn < len(pinches):
            canvas = refused.astype(np.uint8)
            r = max(1, round(self.config.pinch_radius_m / layers.frame.cell_m))
            i, j, inside = layers.frame.ij_from_xy(np.array(pinches[drawn:]))
            for ii, jj in zip(i[inside], j[inside], strict=True):
                cv2.circle(canvas, (int(jj), int(ii)), r, 1, -1)  # cv2 points are (col, row)
            refused = canvas.astype(bool)
            self.state.pinch_masks[floor] = (len(pinches), refused)
        return traversable & ~refused

    def _may_take_stairs(self) -> bool:
        """Paths cross a flight's cells only on the way to a staircase (S_rem) or up it (CLIMB): a
        path along a flight from its foot climbs it, in the simulator as in a house."""
        return self.state.mode in (Mode.REMINISCE, Mode.CLIMB)

    def _cached_path(self, ctx: _Step, traversable: NDArray[np.bool_], goal_xy: NDArray[np.float64],
                     allow_unknown: bool) -> NDArray[np.float64] | None:
        """The last path to the same goal while it is fresh (`replan_every_steps`), the agent is
        still on it and its cells ahead are still traversable; else None (plan again)."""
        cache, c = self.state.path_cache, self.config
        if (cache is None or cache.allow_unknown != allow_unknown or self.state.step - cache.step >= c.replan_every_steps
                or math.dist(cache.goal_xy, goal_xy) > 0.1):
            return None
        d = np.linalg.norm(cache.path_xy - ctx.xy, axis=1)
        k = int(np.argmin(d))
        if d[k] > 0.3:
            return None
        ahead = cache.path_xy[k:]
        i, j, inside = ctx.layers.frame.ij_from_xy(ahead)  # type: ignore[union-attr]
        if not inside.all() or not traversable[i, j][1:].all():  # the cell under the agent may be inflated
            return None
        return ahead

    def _stuck(self) -> bool:
        """The paper's test (mean of the last N_rec positions vs the latest closer than D_rec), counted
        only while the agent mostly tried to move: turning in place to re-aim is not being stuck."""
        s, c = self.state, self.config.recovery
        recent = [r.action for r in s.records[-c.n_rec:]]
        trying = sum(a == Action.MOVE_FORWARD.name for a in recent) >= c.n_rec // 2
        return len(s.positions_xy) >= c.n_rec and trying and is_stuck(np.array(s.positions_xy), c.n_rec, c.d_rec_m)

    def _turning_in_place(self, window: int = 12) -> bool:
        """The last `window` actions are turns that cancel out (left and right alternating), no move."""
        recent = [r.action for r in self.state.records[-window:]]
        if len(recent) < window or any(a not in (Action.TURN_LEFT.name, Action.TURN_RIGHT.name) for a in recent):
            return False
        net = sum(1 if a == Action.TURN_LEFT.name else -1 for a in recent)
        return abs(net) <= 2

    def _give_up_goal(self) -> None:
        """Abandon the current movement goal after repeated bumps: drop the frontier, skip the
        reminisce place, reject the target being approached."""
        s = self.state
        if s.mode is Mode.EXPLORE and s.goal is not None:
            self._drop(s.goal.xy_m)
            s.goal = None
        elif s.mode is Mode.REMINISCE:
            s.reminisce_visit_steps = 10_000
        elif s.mode is Mode.NAVIGATE and s.navigate is not None:
            s.navigate_steps = 10_000
        elif s.mode is Mode.INSPECT:
            s.inspect_steps = 10_000

    def _is_dropped(self, xy: NDArray[np.float64]) -> bool:
        dropped = self.state.dropped_xy.get(self.state.floor_id or 0, [])
        return any(math.dist(xy, d) <= self.config.dropped_radius_m for d in dropped)

    def _drop(self, xy: tuple[float, float]) -> None:
        self.state.dropped_xy.setdefault(self.state.floor_id or 0, []).append(xy)

    # -- handlers ---------------------------------------------------------------------------
    def _spin(self, ctx: _Step) -> tuple[Action | None, str | None]:
        s = self.state
        if (event := self._target_event()) is not None:
            return None, event
        if s.spin_left <= 0:
            self._add_open_view_keypoint(ctx)
            return None, "spin_done"
        s.spin_left -= 1
        return Action.TURN_LEFT, None

    def _frontiers(self, ctx: _Step) -> list[Frontier]:
        layers = ctx.layers
        if layers is None:
            return []
        return [f for f in floor_frontiers(layers, self.config.frontiers) if not self._is_dropped(np.array(f.xy_m))]

    def _still_frontier(self, ctx: _Step, xy: tuple[float, float]) -> bool:
        """Whether a goal is still on the edge of the unknown: explored, with an unknown cell
        (not explored, not an obstacle) within 0.3 m."""
        layers = ctx.layers
        if layers is None:
            return False
        i, j, inside = layers.frame.ij_from_xy(np.array([xy]))
        if not inside[0] or not layers.explored[i[0], j[0]]:
            return False
        r = max(1, round(0.3 / layers.frame.cell_m))
        sl = (slice(max(0, i[0] - r), i[0] + r + 1), slice(max(0, j[0] - r), j[0] + r + 1))
        return bool((~layers.explored[sl] & (layers.obstacle_counts[sl] < layers.config.min_obstacle_points)).any())

    def _explore(self, ctx: _Step) -> tuple[Action | None, str | None]:
        s, c = self.state, self.config
        if (event := self._target_event()) is not None:
            return None, event
        if (drop := self._drop_to_inspect(ctx)) is not None:
            s.inspect_xy = drop
            return None, "drop_seen"
        if c.use_recovery and s.goal is not None and self._stuck():
            return None, "stuck"
        if s.floor_id is not None:
            spent = s.floor_explore_steps[s.floor_id] = s.floor_explore_steps.get(s.floor_id, 0) + 1
            if (0 < c.floor_budget_steps <= spent and s.floor_id not in s.explored_floors | s.left_early
                    and c.K_max - s.step >= c.floor_change_min_steps_left
                    and (self._stairs_to_try(ctx) or self._stair_sighting() is not None)):
                s.budget_reminisce = True
                return None, "floor_budget_spent"
        if s.goal is not None and s.step - s.goal_chosen_step < c.replan_every_steps and self._still_frontier(ctx, s.goal.xy_m):
            choice = s.goal  # the choice is kept a few steps: J(f) is re-evaluated every replan_every_steps
        else:
            frontiers = self._frontiers(ctx)
            if not frontiers:
                return None, "no_frontiers"
            choice = self._choose(ctx, frontiers)
            if choice is None:
                return None, "no_frontiers"
            s.goal_chosen_step = s.step
        if s.goal is None or math.dist(choice.xy_m, s.goal.xy_m) > c.frontier_reached_m:
            s.goal_steps = 0
            s.positions_xy = s.positions_xy[-1:]
        s.goal = choice
        s.goal_steps += 1
        ctx.record["frontier_xy"] = choice.xy_m
        if s.goal_steps > c.max_steps_per_goal:
            self._drop(choice.xy_m)
            s.goal = None
            return Action.TURN_LEFT, None
        action = self._move_to(ctx, np.array(choice.xy_m))
        if action is None:
            # Reached: the view from here usually clears it; a frontier reached twice, or one
            # without a path three times, is dropped (a drop also hides frontiers close to it).
            key = (round(choice.xy_m[0] * 2), round(choice.xy_m[1] * 2))
            reached = math.dist(ctx.xy, choice.xy_m) <= c.frontier_reached_m
            if reached:
                self._add_open_view_keypoint(ctx)
            s.goal_failures[key] = s.goal_failures.get(key, 0) + (2 if reached else 1)
            if s.goal_failures[key] >= 3:
                self._drop(choice.xy_m)
            s.goal = None
            return Action.TURN_LEFT, None
        return action, None

    def _tilted_look(self, ctx: _Step, toward_xy: tuple[float, float]) -> list[Action]:
        """Turn to face `toward_xy`, LOOK_DOWN, sweep one turn either side, LOOK_UP."""
        bearing = _bearing_rad(ctx, toward_xy)
        turns = round(abs(bearing) / math.radians(self.body.turn_angle_deg))
        turn = Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT
        return [turn] * turns + [Action.LOOK_DOWN, *_SWEEP, Action.LOOK_UP]

    def _frontier_distances(self, ctx: _Step, xy: NDArray[np.float64], allow_unknown: bool) -> NDArray[np.float64]:
        """Geodesic distances (m) from the agent to (N, 2) points on this floor, off the stairs, within
        `search_radius_m` (a window the size of the explored area, not the whole grid); inf where no
        path. allow_unknown: unknown cells count as free (else only the known map)."""
        layers = ctx.layers
        assert layers is not None
        traversable = traversable_mask(layers, allow_unknown=allow_unknown, stairs=False)
        start = nearest_traversable(traversable, layers.frame, ctx.xy, 0.6)
        field_ = distance_field(traversable, layers.frame, start if start is not None else ctx.xy, self.config.search_radius_m)
        i, j, inside = layers.frame.ij_from_xy(xy)
        shape = layers.frame.shape
        return np.where(inside, field_.dist_m[np.clip(i, 0, shape[0] - 1), np.clip(j, 0, shape[1] - 1)], np.inf)

    def _choose(self, ctx: _Step, frontiers: list[Frontier]) -> FrontierChoice | None:
        """Fast thinking (argmax J), the baselines' rules, or slow thinking at a doorframe."""
        s, c, layers = self.state, self.config, ctx.layers
        assert layers is not None
        xy = np.array([f.xy_m for f in frontiers])
        # Frontier targets are explored free cells: rank them by geodesics on the known map.
        d = self._frontier_distances(ctx, xy, allow_unknown=False)
        reachable = np.isfinite(d)
        keep = reachable if reachable.any() else np.ones(len(frontiers), bool)
        # Frontiers seen through a gap the agent cannot pass (a window, a railing) would each
        # cost max_steps_per_goal steps: choose among those reachable on the known map.
        if (rails := self._railing_cells(ctx)) is not None:
            beside = np.hypot(xy[:, None, 0] - rails[None, :, 0], xy[:, None, 1] - rails[None, :, 1]).min(axis=1)
            if (near := beside <= c.railing_focus_radius_m).any():
                # ... except beside a railing: the way to its gap runs between the railing's end and a
                # wall, seen only edge-on from afar (house 206 episode 8), so unknown cells count as free.
                keep = near & reachable
                if not keep.any():
                    keep = near
                    d = self._frontier_distances(ctx, xy, allow_unknown=True)
                floor = s.floor_id or 0  # _railing_cells holds only on a floor
                s.railing_focus_choices[floor] = s.railing_focus_choices.get(floor, 0) + 1
                ctx.events.append("railing_focus")
        if not keep.all():
            frontiers = [f for f, ok in zip(frontiers, keep, strict=True) if ok]
            xy, d = xy[keep], d[keep]
        d = np.where(np.isfinite(d), d, 2 * c.search_radius_m)
        s.frontiers_seen = max(s.frontiers_seen, len(frontiers))
        if c.selection == "nearest_frontier":
            k = int(np.argmin(d))
            return FrontierChoice(k, frontiers[k].xy_m, -float(d[k]), False)
        s_sem = frontier_semantic_scores(layers.value, layers.confidence, layers.frame, xy, c.value_map)
        V = frontier_values(s_sem, d, c.objective)
        if c.selection == "greedy_value":
            k = int(np.argmax(V))
            ctx.record["J_terms"] = {"V": float(V[k])}
            return FrontierChoice(k, frontiers[k].xy_m, float(V[k]), False)
        gains = information_gains(frontiers, layers, c.information)
        n_union, n_explored = int(gains.union_revealable_cells), int(layers.explored.sum())
        er = exploration_reward_from(c.objective, n_union, n_explored, len(frontiers), s.frontiers_seen, s.step)
        u_share = n_union / max(1, n_union + n_explored)  # |U(k)|/|E|: what the frontiers still reveal
        info = travel_discounted_information(gains.raw, d, c.objective)
        J = score_frontiers(V, info, c.objective, er)
        alpha, beta = alpha_beta(er, c.objective)
        if c.use_reasoner and s.slow_hold > 0 and s.goal is not None:
            s.slow_hold -= 1
            near = [k for k, f in enumerate(frontiers) if math.dist(f.xy_m, s.goal.xy_m) <= 1.0]
            if near:
                return FrontierChoice(near[0], frontiers[near[0]].xy_m, float(J[near[0]]), True)
        if c.use_reasoner and s.step - s.last_slow_step >= c.slow_thinking_cooldown_steps:
            slow = self._slow_thinking(ctx, frontiers, d)
            if slow is not None:
                k = slow
                ctx.record["J_terms"] = {"V": float(V[k]), "I": float(info[k]), "alpha": alpha, "beta": beta,
                                         "ER": er, "J": float(J[k]), "U_share": u_share}
                return FrontierChoice(k, frontiers[k].xy_m, float(J[k]), False)
        choice = choose_frontier(J, xy, c.objective, s.goal)
        if choice is not None:
            k = choice.index
            ctx.record["J_terms"] = {"V": float(V[k]), "I": float(info[k]), "alpha": alpha, "beta": beta,
                                     "ER": er, "J": float(J[k]), "U_share": u_share}
        return choice

    def _slow_thinking(self, ctx: _Step, frontiers: list[Frontier], distance_m: NDArray[np.float64]) -> int | None:
        """At a doorframe: describe each image region and let the reasoner pick its frontier.

        A region's frontier is the one nearest its bearing among those within
        `slow_thinking_max_distance_m` (geodesic `distance_m`): a frontier farther off in the
        same bearing belongs to a room behind the one in view."""
        s, obs = self.state, ctx.observation
        regions = split_by_doorframes(obs, self.instance_categories)
        if not any(r.kind == "door" for r in regions):
            return None
        s.last_slow_step = s.step
        bearings = np.array([math.atan2(f.xy_m[1] - ctx.xy[1], f.xy_m[0] - ctx.xy[0]) - ctx.yaw for f in frontiers])
        bearings = (bearings + math.pi) % (2 * math.pi) - math.pi
        candidates, frontier_of = [], []
        for region in regions:
            inside = np.flatnonzero((np.abs(bearings - region.bearing_rad) <= 0.5 * region.span_rad + 0.1)
                                    & (distance_m <= self.config.slow_thinking_max_distance_m))
            if inside.size == 0:
                continue
            mask = region.mask(obs.depth_m.shape)
            room, _ = self.rooms.classify(obs, mask)
            objects = self.tagger.tags(obs, mask)
            k = int(inside[np.argmin(np.abs(bearings[inside] - region.bearing_rad))])
            candidates.append(RegionDescription(room, tuple(objects), region.kind, frontiers[k].frontier_id))
            frontier_of.append(k)
        if len(candidates) < 2:
            return None
        index, rationale = self.reasoner.choose_waypoint(s.target, candidates)
        ctx.record["reasoner"] = f"choose_waypoint: {index} ({rationale[:80]})"
        s.slow_hold = self.config.slow_thinking_hold_steps
        return frontier_of[index] if 0 <= index < len(frontier_of) else None

    def _drop_to_inspect(self, ctx: _Step) -> tuple[float, float] | None:
        """The nearest hole in this floor (a stairwell seen from above) not looked into yet, if any."""
        s, layers = self.state, ctx.layers
        if layers is None or s.floor_id is None:
            return None
        drops = layers.drops
        if s.floor_id in s.inspected_cells:
            drops = drops & ~s.inspected_cells[s.floor_id]
        window = explored_window(drops, margin=1)  # the holes' bounding box: labelling it is cheap
        if window is None:
            return None
        i0, i1, j0, j1 = window
        n, _, stats, centroids = cv2.connectedComponentsWithStats(drops[i0:i1, j0:j1].astype(np.uint8), connectivity=8)
        big = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] * layers.frame.cell_m**2 >= self.config.min_drop_area_m2]
        if not big:
            return None
        xy = [layers.frame.xy_from_ij(i0 + float(centroids[k, 1]), j0 + float(centroids[k, 0])) for k in big]  # cv2: (col, row)
        xy = [p for p in xy if not self._down_stairs_near((float(p[0]), float(p[1])))]  # a known stairwell
        if not xy:
            return None
        best = min(xy, key=lambda p: math.dist(p, ctx.xy))
        return float(best[0]), float(best[1])

    def _inspect(self, ctx: _Step) -> tuple[Action | None, str | None]:
        """Walk to the edge of a hole, face it, look down 30° and sweep ±30°, look up: the
        stair detector sees the treads of a staircase going down (hidden to a level camera)."""
        s, c, layers = self.state, self.config, ctx.layers
        if (event := self._target_event()) is not None:
            return None, event
        assert s.inspect_xy is not None
        s.inspect_steps += 1
        if s.inspect_queue:
            return s.inspect_queue.pop(0), None
        if ctx.observation.pose.pitch_rad < -1e-3:  # the sweep is over
            return Action.LOOK_UP, None
        if s.inspect_looked:
            s.inspect_looked = False
            if self._down_stairs_near(s.inspect_xy) or len(s.inspect_spots) >= c.inspect_looks:
                return self._inspected(layers)
        if s.inspect_steps >= c.inspect_max_steps or layers is None:
            return self._inspected(layers)
        # Aim at the hole's cell nearest the agent (away from the spots already looked from);
        # look from within `inspect_distance_m` of it (closer ground may be a stair's top
        # treads, which the map cannot tell from the floor).
        drop_ij = np.argwhere(layers.drops)
        drop_xy = layers.frame.xy_from_ij(drop_ij[:, 0], drop_ij[:, 1]).reshape(-1, 2)
        keep = np.linalg.norm(drop_xy - np.array(s.inspect_xy), axis=1) <= 2 * c.inspected_radius_m
        for spot in s.inspect_spots:
            keep &= np.linalg.norm(drop_xy - np.array(spot), axis=1) > c.inspected_radius_m
        if not keep.any():
            return self._inspected(layers)
        near_hole = drop_xy[keep]
        goal = near_hole[int(np.argmin(np.linalg.norm(near_hole - ctx.xy, axis=1)))]
        if math.dist(ctx.xy, goal) > c.inspect_distance_m:
            action = self._move_to(ctx, goal, allow_unknown=False)
            if action is not None:
                return action, None
            if math.dist(ctx.xy, goal) > c.inspect_distance_m + 0.5:  # no way there: try another part, once
                s.inspect_spots.append((float(goal[0]), float(goal[1])))
                s.inspect_unreachable += 1
                if s.inspect_unreachable >= 2:
                    return self._inspected(layers)
                return Action.TURN_LEFT, None
        bearing = _bearing_rad(ctx, goal)
        if abs(bearing) > 0.5 * math.radians(self.body.turn_angle_deg):
            return (Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT), None
        s.inspect_queue = list(_SWEEP)
        s.inspect_spots.append((float(ctx.xy[0]), float(ctx.xy[1])))
        s.inspect_looked = True
        return Action.LOOK_DOWN, None

    def _down_stairs_near(self, xy: tuple[float, float]) -> bool:
        """A staircase going down from this floor is known within 3 m: one mapped, or the one the
        agent came up by."""
        s = self.state
        if s.floor_id is None:
            return False
        came_up = s.came_up_at.get(s.floor_id)
        if came_up is not None and math.dist(came_up, xy) <= 3.0:
            return True
        return any(st.direction_from(s.floor_id) == "down" and math.dist(st.center_xy_m, xy) <= 3.0
                   for st in self.mapper.stairs_from(s.floor_id))

    def _inspected(self, layers: FloorLayers | None) -> tuple[Action | None, str | None]:
        """Done with this hole: its drop cells (those within 2 × `inspected_radius_m` of it), grown
        by `inspected_radius_m`, are not inspected again."""
        s = self.state
        if layers is not None and s.floor_id is not None and s.inspect_xy is not None:
            r = max(1, round(self.config.inspected_radius_m / layers.frame.cell_m))
            ci, cj, _ = layers.frame.ij_from_xy(np.array([s.inspect_xy]))
            hole = np.zeros(layers.frame.shape, np.uint8)
            cv2.circle(hole, (int(cj[0]), int(ci[0])), 2 * r, 1, -1)  # cv2 points are (col, row)
            hole &= layers.drops.astype(np.uint8)
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
            grown = cv2.dilate(hole, kernel).astype(bool)
            previous = s.inspected_cells.get(s.floor_id)
            s.inspected_cells[s.floor_id] = grown if previous is None else previous | grown
        s.inspect_xy = None
        return None, "inspected"

    def _recover(self, ctx: _Step) -> tuple[Action | None, str | None]:
        s, c, layers = self.state, self.config, ctx.layers
        if (event := self._target_event()) is not None:
            return None, event
        s.recover_steps += 1
        if s.recover_steps == 1 and s.goal is not None and layers is not None:
            key = (round(s.goal.xy_m[0] * 2), round(s.goal.xy_m[1] * 2))
            s.goal_failures[key] = s.goal_failures.get(key, 0) + 1
            if s.goal_failures[key] >= c.max_frontier_failures:
                self._drop(s.goal.xy_m)
            goal = np.array(s.goal.xy_m)
            if recovery_kind(ctx.xy, goal, c.recovery) == "far":
                path = ompl_grid_path(layers, ctx.xy, goal, c.recovery, self.body)
                s.recover_waypoints = [] if path is None else [tuple(p) for p in interval_waypoints(path, c.recovery.waypoint_interval_m)]
                ctx.record["reasoner"] = f"recover far: {len(s.recover_waypoints)} waypoints"
            else:
                s.recover_queue = self._fine_grained(ctx, goal)
                ctx.record["reasoner"] = f"recover near: {[a.name for a in s.recover_queue]}"
        if s.recover_queue:
            return s.recover_queue.pop(0), None
        while s.recover_waypoints and math.dist(ctx.xy, s.recover_waypoints[0]) <= c.frontier_reached_m:
            s.recover_waypoints.pop(0)
        if s.recover_waypoints and s.recover_steps <= 40:
            action = self._move_to(ctx, np.array(s.recover_waypoints[0]), allow_unknown=True)
            if action is not None:
                return action, None
            s.recover_waypoints.pop(0)
            return Action.TURN_LEFT, None
        return None, "recovered"

    def _fine_grained(self, ctx: _Step, goal: NDArray[np.float64]) -> list[Action]:
        layers = ctx.layers
        assert layers is not None
        if self.config.use_reasoner:
            free = self._free_directions(ctx)
            bearing = math.atan2(goal[1] - ctx.xy[1], goal[0] - ctx.xy[0]) - ctx.yaw
            actions = self.reasoner.fine_grained_actions(
                Situation(free, (bearing + math.pi) % (2 * math.pi) - math.pi, float(math.dist(ctx.xy, goal))))
            if actions:
                return actions
        return near_recovery_actions(layers, ctx.xy, ctx.yaw, goal, self.config.recovery, self.body)

    def _begin_side_step(self, ctx: _Step) -> None:
        """Count a bump, queue the side-step for it and forget the path that led into it. Too many
        bumps around one spot (`bump_area_m`; the side-steps' own moves do not end the count: a
        path back into the spot had kept the agent there for 130 steps) give the goal up."""
        s = self.state
        s.bumps += 1
        if s.bump_xy is None:
            s.bump_xy = (float(ctx.xy[0]), float(ctx.xy[1]))
        s.bump_queue = self._side_step(ctx, s.bumps)
        s.path_cache = None
        if s.bumps > self.config.max_bumps_per_goal:  # the map cannot see what blocks: give the goal up
            self._give_up_goal()
            s.bumps, s.bump_xy = 0, None

    def _side_step(self, ctx: _Step, bumps: int) -> list[Action]:
        """Turn toward the freest heading not yet bumped at this spot and step.

        Headings are the turn grid (12 for 30° turns); the one that bumped is remembered until
        a step succeeds. Among the rest, the longest free run on the map (capped at 1 m) wins,
        the smaller turn on a tie, so a first bump side-steps by one turn and an agent wedged
        in a corner works through every heading instead of turning back and forth."""
        from aerrnav.planning.paths import free_run_m

        layers = ctx.layers
        assert layers is not None
        turn = math.radians(self.body.turn_angle_deg)
        n_headings = max(1, round(2 * math.pi / turn))
        s = self.state
        here = round(ctx.yaw / turn)
        s.bumped_headings.add(here % n_headings)
        if len(s.bumped_headings) >= n_headings:  # every heading bumped: the map and motion disagree, start over
            s.bumped_headings = {here % n_headings}
        candidates = []  # (free run m, -|turns|, side preference, signed turns); max wins
        for k in range(1, n_headings):
            n_turns = k if k <= n_headings // 2 else k - n_headings  # signed, the shortest way round
            if (here + n_turns) % n_headings in s.bumped_headings:
                continue
            run = free_run_m(layers.blocked, layers.frame, ctx.xy, ctx.yaw + n_turns * turn, self.body.radius_m, 1.0)
            prefer_left = (n_turns > 0) == (bumps % 2 == 1)  # alternate the side on ties bump by bump
            candidates.append((round(4 * run) / 4, -abs(n_turns), prefer_left, n_turns))  # runs in steps of 0.25 m
        n_turns = max(candidates)[3] if candidates else n_headings // 2
        side = Action.TURN_LEFT if n_turns > 0 else Action.TURN_RIGHT
        return [side] * abs(n_turns) + [Action.MOVE_FORWARD]

    def _free_directions(self, ctx: _Step) -> tuple[str, ...]:
        from aerrnav.planning.paths import free_run_m

        layers = ctx.layers
        assert layers is not None
        out = []
        for name, offset in (("forward", 0.0), ("left", math.pi / 2), ("right", -math.pi / 2), ("back", math.pi)):
            if free_run_m(layers.blocked, layers.frame, ctx.xy, ctx.yaw + offset, self.body.radius_m, 1.0) >= 0.5:
                out.append(name)
        return tuple(out)

    def _navigate(self, ctx: _Step) -> tuple[Action | None, str | None]:
        s, c = self.state, self.config
        if s.navigate is None or s.navigate.rejected:
            confirmed = self.targets.confirmed(s.floor_id)
            if not confirmed:
                return None, "target_rejected"
            s.navigate, s.navigate_steps = min(confirmed, key=lambda t: t.distance_xy_m(ctx.xy)), 0
            s.approach = None
        target = s.navigate
        if not self.targets.is_confirmed(target):  # looked at again and not detected: a hallucination or confusion
            s.navigate = None
            return None, "target_rejected"
        s.navigate_steps += 1
        ctx.record["frontier_xy"] = tuple(float(v) for v in target.center_xyz[:2])
        if target.distance_xy_m(ctx.xy) <= c.stop_radius_m and target.faces(ctx.xy, c.approach_side_max_deg)[0]:
            return None, "reached"
        if s.navigate_steps > c.navigate_max_steps:
            self.targets.reject(target)
            s.navigate = None
            return None, "target_rejected"
        if self._stuck() and s.navigate_steps > self.config.recovery.n_rec:
            s.positions_xy = s.positions_xy[-1:]
            return Action.TURN_LEFT, None
        goal = self._approach_goal(ctx, target)
        action = self._move_to(ctx, goal)
        if action is None:
            if target.distance_xy_m(ctx.xy) <= 1.0:  # as close as the map lets it get: within a view point's reach
                return None, "reached"
            self.targets.reject(target)
            s.navigate = None
            return None, "target_rejected"
        return action, None

    def _approach_goal(self, ctx: _Step, target: TargetCandidate) -> NDArray[np.float64]:
        """Where to walk to reach a target (kept `replan_every_steps` steps): a walkable cell within
        STOP reach of the object, geodesically nearest the agent, on a side it was seen from when
        one is walkable. Preferred in order: cells within STOP reach less the follower's goal
        tolerance (arrival is then within reach: a ring at the full reach left STOPs a few cm
        outside the view points), then at the full reach (a TV on a deep cabinet); on the known map,
        then with unknown cells counted free (the seen side not mapped yet). Among those, the
        first whose line to the object is clear, else the first found. With none, the walkable cell
        nearest the object's nearest point; aiming at that point from wherever the agent stands can
        swap sides of a wall."""
        s, c, layers = self.state, self.config, ctx.layers
        if layers is None:
            return self._nearest_point(target, ctx.xy)
        if s.approach is not None and s.step - s.approach[0] < c.replan_every_steps:
            return np.array(s.approach[1])
        if layers.frame.ij_from_xy(target.points_world[:, :2])[2].any():
            fields: dict[bool, tuple[NDArray[np.bool_], NDArray[np.float64] | None]] = {}

            def walkable(allow_unknown: bool) -> tuple[NDArray[np.bool_], NDArray[np.float64] | None]:
                if allow_unknown not in fields:
                    mask = traversable_mask(layers, allow_unknown=allow_unknown, stairs=False)
                    start = nearest_traversable(mask, layers.frame, ctx.xy, 0.6)
                    dist = None if start is None else distance_field(mask, layers.frame, start, c.search_radius_m).dist_m
                    fields[allow_unknown] = (mask, dist)
                return fields[allow_unknown]

            near_m = c.stop_radius_m - self.follower.config.goal_tolerance_m - layers.frame.cell_m
            far_m = c.stop_radius_m - layers.frame.cell_m
            for facing_only in (True, False):
                choice = None  # the first cell found with a clear line to the object, else the first found
                for allow_unknown, reach_m in itertools.product((False, True), (near_m, far_m)):
                    mask, dist = walkable(allow_unknown)
                    found = None if dist is None else self._approach_cell(layers, target, mask, dist, reach_m, facing_only)
                    if found is not None and (found[1] or choice is None):
                        choice = found[0]
                        if found[1]:
                            break
                if choice is not None:
                    s.approach = (s.step, (float(choice[0]), float(choice[1])))
                    return choice
        nearest = self._nearest_point(target, ctx.xy)
        snapped = nearest_reachable(traversable_mask(layers, allow_unknown=True), layers.frame, ctx.xy, nearest, 1.0)
        return snapped if snapped is not None else nearest

    def _approach_cell(self, layers: FloorLayers, target: TargetCandidate, walkable: NDArray[np.bool_],
                       dist_m: NDArray[np.float64], reach_m: float,
                       facing_only: bool) -> tuple[NDArray[np.float64], bool] | None:
        """The approach cell (world xy m) among `walkable` cells within `reach_m` of the object's
        points, reached by `dist_m` (geodesic from the agent) and, with `facing_only`, on a side the
        object was seen from, and whether its line to the object is clear; None when there is none."""
        reach = max(1, int(reach_m / layers.frame.cell_m))
        i, j, inside = layers.frame.ij_from_xy(target.points_world[:, :2])
        i0, j0 = max(0, int(i[inside].min()) - reach), max(0, int(j[inside].min()) - reach)
        i1 = min(layers.frame.shape[0], int(i[inside].max()) + reach + 1)
        j1 = min(layers.frame.shape[1], int(j[inside].max()) + reach + 1)
        ring = np.zeros((i1 - i0, j1 - j0), np.uint8)
        ring[i[inside] - i0, j[inside] - j0] = 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
        d = np.where(cv2.dilate(ring, kernel).astype(bool) & walkable[i0:i1, j0:j1], dist_m[i0:i1, j0:j1], np.inf)
        ri, rj = np.nonzero(np.isfinite(d))
        if len(ri) == 0:
            return None
        if facing_only:
            facing = target.faces(layers.frame.xy_from_ij(ri + i0, rj + j0).reshape(-1, 2), self.config.approach_side_max_deg)
            if not facing.any():
                return None
            d[ri[~facing], rj[~facing]] = np.inf
        return self._nearest_in_sight(layers, target, d, (i0, j0))

    @staticmethod
    def _nearest_point(target: TargetCandidate, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """The object's point nearest `xy` (world xy, m)."""
        return target.points_world[np.argmin(np.linalg.norm(target.points_world[:, :2] - xy, axis=1)), :2]

    @staticmethod
    def _nearest_in_sight(layers: FloorLayers, target: TargetCandidate, distance_m: NDArray[np.float64],
                          origin_ij: tuple[int, int]) -> tuple[NDArray[np.float64], bool]:
        """The cell of least finite `distance_m` (a window at `origin_ij`) whose straight line to the
        object's nearest point crosses no obstacle but the object's own cells (a view point sees its
        object; one behind a wall does not), and True; the least-distance cell and False if none does."""
        width = layers.frame.shape[1]
        oi, oj, inside = layers.frame.ij_from_xy(target.points_world[:, :2])
        object_cells = np.unique(oi[inside] * width + oj[inside])
        finite = np.flatnonzero(np.isfinite(distance_m))
        order = finite[np.argsort(distance_m.ravel()[finite], kind="stable")]
        cells = np.column_stack(np.unravel_index(order, distance_m.shape)) + np.array(origin_ij)
        xy = layers.frame.xy_from_ij(cells[:, 0], cells[:, 1]).reshape(-1, 2)
        points = target.points_world[:, :2]
        nearest = points[cKDTree(points).query(xy)[1]]  # cells × points distances would not fit a big object
        steps = max(2, int(np.ceil(np.linalg.norm(nearest - xy, axis=1).max() / (0.5 * layers.frame.cell_m))) + 1)
        t = np.linspace(0.0, 1.0, steps)[None, :, None]
        samples = (xy[:, None, :] + t * (nearest - xy)[:, None, :]).reshape(-1, 2)
        si, sj, ok = layers.frame.ij_from_xy(samples)
        hit = np.zeros(len(samples), bool)  # an obstacle cell that is not the object's
        hit[ok] = ((layers.obstacle_counts[si[ok], sj[ok]] >= layers.config.min_obstacle_points)
                   & ~np.isin(si[ok] * width + sj[ok], object_cells))
        clear = ~hit.reshape(len(xy), steps).any(axis=1)
        return (xy[int(np.argmax(clear))], True) if clear.any() else (xy[0], False)

    def _reminisce(self, ctx: _Step) -> tuple[Action | None, str | None]:
        s = self.state
        if s.look_queue:  # a tilted look at a flight's head: finished first, the camera ends level
            return s.look_queue.pop(0), None
        if (event := self._target_event()) is not None:
            return None, event
        if not s.budget_reminisce and self._frontiers(ctx):
            return None, "new_frontiers"
        if not s.reminisce_started:
            s.reminisce_started = True
            if s.floor_id is not None and s.budget_reminisce:
                s.left_early.add(s.floor_id)  # to come back to once a floor is exhausted
            elif s.floor_id is not None:
                s.explored_floors.add(s.floor_id)
                self.keypoints.mark_floor_explored(s.floor_id)
            s.reminisce_queue = self._reminisce_plan(ctx)
        # Visit the queued places: unconfirmed sightings and keypoints (stage 1), then stairs (stage 2).
        queue = s.reminisce_queue
        if (queue and any(k in _STAIR_SEARCH for k, _ in queue) and not any(k == "stairs" for k, _ in queue)
                and (found := self._stairs_to_try(ctx))):
            # Stage 2 found a staircase on the way: go there instead of searching on.
            queue[:] = [("stairs", _xy_tuple(found[0].center_xy_m))]
            s.reminisce_visit_steps = s.spin_left = 0
        while s.reminisce_queue:
            kind, xy = s.reminisce_queue[0]
            if kind == "stairs":
                stair = self._stair_at(xy)
                if stair is None:
                    s.reminisce_queue.pop(0)
                    continue
                entry = self._visit_entry(ctx, xy, stair)
                near = math.dist(ctx.xy, entry) <= self.config.stairs_near_m
                s.stairs_near_steps = s.stairs_near_steps + 1 if near else 0
                # At the entry, on the stairs, or near it and blocked (an entry mapped against a wall,
                # a give-up after bumps): CLIMB aligns with the tread line from here.
                if (math.dist(ctx.xy, entry) <= 0.4 or (near and self._on_stairs(ctx))
                        or s.stairs_near_steps > self.config.stairs_near_max_steps
                        or (near and s.reminisce_visit_steps > self.config.stairs_visit_max_steps)):
                    return self._stairs_reached(stair)
                action = self._move_to(ctx, entry)
                s.reminisce_visit_steps += 1
                if action is None and math.dist(ctx.xy, entry) <= 0.8:  # as near as the map allows
                    return self._stairs_reached(stair)
                if action is None or s.reminisce_visit_steps > self.config.stairs_visit_max_steps:  # no way there: try other stairs
                    s.reminisce_queue.pop(0)
                    s.reminisce_visit_steps = 0
                    s.failed_stairs.append(tuple(stair.center_xy_m))
                    continue
                return action, None
            if kind == "look":  # turn around once at a revisited keypoint
                if s.spin_left > 0:
                    s.spin_left -= 1
                    return Action.TURN_LEFT, None
                s.reminisce_queue.pop(0)
                continue
            s.reminisce_visit_steps += 1
            if kind == "stair_sighting":  # near enough to look: the flight is no place to stand
                if (latest := self._stair_sighting()) is not None:  # the foot seen better on the way
                    xy, s.sighting_down = latest.xy_m, latest.going_down
                    s.reminisce_queue[0] = (kind, xy)
                action = None if math.dist(ctx.xy, xy) <= 1.2 else self._move_to(ctx, self._reachable_near(ctx, xy))
            elif kind == "sighting":  # the centre lies inside the object, where unseen cells make pockets no path enters
                action = self._move_to(ctx, self._reachable_near(ctx, xy))
            else:
                action = self._move_to(ctx, np.array(xy))
            max_steps = self.config.stairs_visit_max_steps if kind == "stair_sighting" else self.config.keypoint_visit_max_steps
            if action is None or s.reminisce_visit_steps > max_steps:
                s.reminisce_queue.pop(0)
                s.reminisce_visit_steps = 0
                for candidate in self.targets.unconfirmed(s.floor_id):
                    if candidate.distance_xy_m(ctx.xy) < 2.0:
                        self.targets.reject(candidate)
                if kind == "stair_sighting" and s.floor_id is not None:
                    self.stair_sightings.mark_visited(s.floor_id, xy)
                if kind == "stair_sighting" and s.sighting_down:  # a head: look down at it
                    s.look_queue = self._tilted_look(ctx, xy)
                elif kind in ("keypoint", *_STAIR_SEARCH):
                    s.reminisce_queue.insert(0, ("look", xy))
                    s.spin_left = 12
                continue
            return action, None
        # Nothing left to visit: re-plan once the stairs were all tried.
        stairs = self._stairs_to_try(ctx)
        if stairs:
            s.reminisce_queue = [("stairs", tuple(stairs[0].center_xy_m))]
            return Action.TURN_LEFT, None
        if s.budget_reminisce:  # the floor was left early and no staircase worked: explore it on
            s.budget_reminisce = False
            if self._frontiers(ctx):
                return None, "new_frontiers"
        if self._reopen(ctx):
            return None, "new_frontiers"
        return None, "exhausted"

    def _visit_entry(self, ctx: _Step, queued_xy: tuple[float, float], stair: StairDetection) -> NDArray[np.float64]:
        """The point (world xy, m) a staircase visit walks to: the known-map cell off the flight
        nearest the mapped entry that the agent can reach (the entry itself when none lies within
        1 m), kept while the mapped entry moves less than `stairs_entry_keep_m`.

        House 207 episode 8: the entry, mapped against a wall and re-estimated each frame, swung
        0.26 m between a cell on the known map and one snapped beyond the wall into the unknown,
        reached around the house; the agent turned toward each in turn for 135 steps."""
        s, layers = self.state, ctx.layers
        entry = np.array(stair.entry_from(s.floor_id)[:2], float)
        kept = s.visit_entry
        if kept is None or kept[0] != queued_xy or math.dist(kept[1], entry) > self.config.stairs_entry_keep_m:
            near = None if layers is None else nearest_reachable(
                traversable_mask(layers, allow_unknown=False, stairs=False), layers.frame, ctx.xy, entry, 1.0)
            s.visit_entry = kept = (queued_xy, entry, entry if near is None else np.asarray(near, float))
        return kept[2].copy()

    def _reopen(self, ctx: _Step) -> bool:
        """Part of S_rem. Once per floor, while `reopen_min_steps_left` steps remain: forget the dropped
        frontiers, failed goals and failed stairs (most were dropped for a blocked path or a
        timeout, and the map has grown since) and explore again rather than STOP empty-handed."""
        s = self.state
        if (not self.config.use_reminiscing or s.floor_id is None or s.floor_id in s.reopened_floors
                or self.config.K_max - s.step < self.config.reopen_min_steps_left):
            return False
        s.reopened_floors.add(s.floor_id)
        s.dropped_xy.pop(s.floor_id, None)
        s.goal_failures.clear()
        s.failed_stairs.clear()
        s.reminisce_started = False
        s.explored_floors.discard(s.floor_id)
        if self._frontiers(ctx) or self._stairs_to_try(ctx):
            log.info("step %d: floor %d exhausted; dropped frontiers and failed stairs reopened", s.step, s.floor_id)
            return True
        s.explored_floors.add(s.floor_id)
        return False

    def _stairs_reached(self, stair: StairDetection) -> tuple[None, str]:
        """Leave the queue's staircase visit for CLIMB, its counters cleared for the next visit."""
        s = self.state
        s.stairs_near_steps = s.reminisce_visit_steps = 0
        s.reminisce_queue.pop(0)
        s.climb, s.climb_from_floor, s.climb_steps, s.climb_pitch = stair, s.floor_id, 0, 0
        s.climb_level_steps = 0
        return None, "stairs_reached"

    def _reminisce_plan(self, ctx: _Step) -> list[tuple[str, tuple[float, float]]]:
        s, c = self.state, self.config
        plan: list[tuple[str, tuple[float, float]]] = []
        if c.use_reminiscing:
            for candidate in self.targets.unconfirmed(s.floor_id):
                plan.append(("sighting", _xy_tuple(candidate.center_xyz)))
            if c.use_reasoner and s.floor_id is not None and not s.budget_reminisce:  # a floor left early keeps its steps
                from aerrnav.agent.perception import keypoint_summaries

                summaries = keypoint_summaries(self.keypoints, s.floor_id)
                if summaries:
                    ranked, _ = self.reasoner.choose_keypoints(s.target, summaries, "verify_target")
                    for kp_id in ranked[: c.reminisce_keypoints]:
                        kp = self.keypoints.keypoint(kp_id)
                        plan.append(("keypoint", (float(kp.xy_m[0]), float(kp.xy_m[1]))))
        stairs = self._stairs_to_try(ctx)
        for stair in stairs[:1]:
            plan.append(("stairs", _xy_tuple(stair.center_xy_m)))
        if not stairs and (sighting := self._stair_sighting()) is not None:
            plan.append(("stair_sighting", sighting.xy_m))
            self.state.sighting_down = sighting.going_down
        if c.use_reminiscing and c.use_reasoner and not stairs and s.floor_id is not None:
            from aerrnav.agent.perception import keypoint_summaries

            summaries = keypoint_summaries(self.keypoints, s.floor_id)
            if summaries:
                ranked, _ = self.reasoner.choose_keypoints(s.target, summaries, "find_stairs")
                for kp_id in ranked[:2]:
                    kp = self.keypoints.keypoint(kp_id)
                    plan.append(("stair_keypoint", (float(kp.xy_m[0]), float(kp.xy_m[1]))))
        return plan

    def _known_flight_xy(self, floor_id: int) -> list[tuple[float, float]]:
        """Points (world xy, m) of this floor's mapped flights (treads, corners, centre) and failed stairs."""
        known: list[tuple[float, float]] = list(self.state.failed_stairs)
        for st in self.mapper.stairs_from(floor_id):
            known += [tuple(p) for p in st.footprint_xy_m] + [tuple(st.center_xy_m)]
            if st.treads_xyz_m is not None:
                known += [tuple(p) for p in st.treads_xyz_m[:, :2]]
        return known

    def _stair_sighting(self) -> Sighting | None:
        """Where stairs were detected on this floor but no staircase is mapped or was tried."""
        s = self.state
        if not self.config.use_reminiscing or s.floor_id is None:
            return None
        return self.stair_sightings.goal(s.floor_id, self._known_flight_xy(s.floor_id))

    def _railing_cells(self, ctx: _Step) -> NDArray[np.float64] | None:
        """Railing cells (N, 2 world xy, m) to explore beside: the floor budget is spent, no flight to
        another floor or stair sighting is known here, and a railing not of a mapped flight was
        seen. The treads below a railing show only through its gap, which exploration beside
        it reaches; then the sighting ends the floor's exploration. None when that does not hold,
        or after `railing_focus_max_choices` such choices on the floor."""
        s, c = self.state, self.config
        if not c.use_reminiscing or s.floor_id is None or c.floor_budget_steps <= 0:
            return None
        if (s.floor_explore_steps.get(s.floor_id, 0) < c.floor_budget_steps or s.floor_id in s.explored_floors | s.left_early
                or s.railing_focus_choices.get(s.floor_id, 0) >= c.railing_focus_max_choices):
            return None
        if self._stairs_to_try(ctx):
            return None
        known = self._known_flight_xy(s.floor_id)
        if self.stair_sightings.goal(s.floor_id, known) is not None:  # `_stair_sighting`, its points computed once
            return None
        rails = self.stair_sightings.railing_xy(s.floor_id, known)
        return rails if len(rails) else None

    def _reachable_near(self, ctx: _Step, xy: tuple[float, float]) -> NDArray[np.float64]:
        """The reachable cell nearest `xy` within 1.5 m (xy itself when none): stairs are no place to stand."""
        layers = ctx.layers
        if layers is None:
            return np.array(xy)
        near = nearest_reachable(traversable_mask(layers, allow_unknown=True), layers.frame, ctx.xy, np.array(xy), 1.5)
        return np.array(xy) if near is None else near

    def _stairs_to_try(self, ctx: _Step) -> list[StairDetection]:
        """Stairs leaving this floor toward a floor not explored yet (or unknown), nearest first.

        A floor left on the floor budget counts only once this floor is exhausted (REMINISCE not
        on the budget): the agent goes back to finish it, and never shuttles between two floors
        on their budgets."""
        s = self.state
        if s.floor_id is None:
            return []
        skip = s.explored_floors if s.mode is Mode.REMINISCE and not s.budget_reminisce else s.explored_floors | s.left_early
        out = []
        for stair in self.mapper.stairs_from(s.floor_id):
            other = stair.upper_floor_id if stair.lower_floor_id == s.floor_id else stair.lower_floor_id
            if other in skip:
                continue
            if any(math.dist(stair.center_xy_m, f) < 1.0 for f in s.failed_stairs):
                continue
            out.append(stair)
        return sorted(out, key=lambda st: math.dist(ctx.xy, st.entry_from(s.floor_id)[:2]))

    def _on_stairs(self, ctx: _Step) -> bool:
        """Whether the agent stands on a painted stair cell, or its feet are off its floor's height."""
        layers = ctx.layers
        if layers is None:
            return False
        i, j, inside = layers.frame.ij_from_xy(ctx.xy[None])
        off_floor = abs(float(ctx.observation.pose.xyz_world[2]) - layers.z_m) > 0.1
        return bool(inside[0] and layers.stairs[i[0], j[0]]) or off_floor

    def _stair_at(self, xy: tuple[float, float]) -> StairDetection | None:
        s = self.state
        if s.floor_id is None:
            return None
        near = [st for st in self.mapper.stairs_from(s.floor_id) if math.dist(st.center_xy_m, xy) < 1.5]
        return near[0] if near else None

    def _climb(self, ctx: _Step) -> tuple[Action | None, str | None]:
        s, c = self.state, self.config
        stair = s.climb
        assert stair is not None
        s.climb_steps += 1
        foot_z = float(ctx.observation.pose.xyz_world[2])
        arrived = (s.floor_id is not None and s.floor_id != s.climb_from_floor
                   and abs(foot_z - self.mapper.floor_registry.get(s.floor_id).z_m) < 0.1)
        # Re-read the stair: the map refines it while the agent climbs.
        fresh = [st for st in self.mapper.stairs if math.dist(st.center_xy_m, stair.center_xy_m) < 1.5]
        if fresh:
            stair = s.climb = fresh[0]
        going_up = s.climb_from_floor == stair.lower_floor_id
        line = self._climb_line(stair, going_up)
        s.climb_level_steps = s.climb_level_steps + 1 if arrived else 0
        if arrived and (math.dist(ctx.xy, line[-1]) <= 0.4 or s.climb_level_steps > c.climb_level_max_steps):
            if s.climb_pitch != 0:
                s.climb_pitch += 1
                return Action.LOOK_UP, None
            if going_up and s.floor_id is not None:  # the hole it came up through is no new stairwell
                s.came_up_at[s.floor_id] = (float(ctx.xy[0]), float(ctx.xy[1]))
            return None, "new_floor"
        if not going_up and s.climb_pitch == 0 and s.climb_steps == 1:
            s.climb_pitch = -1
            return Action.LOOK_DOWN, None
        if s.climb_steps > c.climb_max_steps:
            if s.climb_pitch < 0:
                s.climb_pitch += 1
                return Action.LOOK_UP, None
            s.failed_stairs.append(tuple(stair.center_xy_m))
            return None, "climb_failed"
        # Follow the tread line: aim at the first point of the line ahead of the agent. Seen
        # from one side, treads give a line off the flight's centre: each blocked step shifts
        # the aim sideways (0, +0.15, −0.15, +0.3, … m) until the walkable strip is found.
        if s.climb_steps == 1:
            s.climb_bumps = 0
        elif ctx.observation.collided and s.records and s.records[-1].action == Action.MOVE_FORWARD.name:
            s.climb_bumps += 1
        d = np.linalg.norm(line - ctx.xy, axis=1)
        k = int(np.argmin(d))
        passed = k + 1 < len(line) and float(np.dot(ctx.xy - line[k], line[k + 1] - line[k])) > 0
        aim = line[min(k + 1, len(line) - 1)] if d[k] < 0.35 or passed else line[k]  # never aim back at a passed point
        if arrived and math.dist(ctx.xy, line[-1]) > 0.4:
            aim = line[-1]
        elif (not arrived and k == len(line) - 1 and len(line) >= 2
              and (d[k] < 0.35 or float(np.dot(ctx.xy - line[-1], line[-1] - line[-2])) > 0)):
            # At or past the line's end but not on the new floor (the treads were mapped only part
            # way up): walk on in the flight's direction instead of turning back to the end point.
            ahead = line[-1] - line[-2]
            aim = ctx.xy + ahead / max(float(np.linalg.norm(ahead)), 1e-9)
        along = line[min(k + 1, len(line) - 1)] - line[max(k - 1, 0)]
        along = along / max(float(np.linalg.norm(along)), 1e-9)
        offset = _CLIMB_OFFSETS_M[s.climb_bumps % len(_CLIMB_OFFSETS_M)]
        aim = aim + offset * np.array([-along[1], along[0]])
        bearing = _bearing_rad(ctx, aim)
        half_turn = 0.5 * math.radians(self.body.turn_angle_deg)
        if abs(bearing) > half_turn:
            return (Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT), None
        return Action.MOVE_FORWARD, None

    def _climb_line(self, stair: StairDetection, going_up: bool) -> NDArray[np.float64]:
        """World xy points to walk through: entry, tread centres, past the far end."""
        treads = stair.treads_xyz_m[:, :2] if stair.treads_xyz_m is not None else stair.footprint_xy_m.mean(axis=0)[None]
        start = stair.bottom_entry_xyz_m if going_up else stair.top_entry_xyz_m
        end = stair.top_entry_xyz_m if going_up else stair.bottom_entry_xyz_m
        pts = treads if going_up else treads[::-1]
        line = [np.array(start[:2])] if start is not None else []
        line += list(pts)
        if end is not None:
            line.append(np.array(end[:2]))
        else:
            direction = pts[-1] - pts[-2] if len(pts) >= 2 else np.array([math.cos(stair.top_yaw_rad), math.sin(stair.top_yaw_rad)])
            direction = direction / max(np.linalg.norm(direction), 1e-9)
            line.append(pts[-1] + direction * (self.config.climb_overshoot_m + stair.run_m))
        return np.array(line)

    def _done(self, ctx: _Step) -> tuple[Action | None, str | None]:
        return Action.STOP, None

    def _add_open_view_keypoint(self, ctx: _Step) -> None:
        s, layers = self.state, ctx.layers
        if layers is None or s.floor_id is None:
            return
        area = float(fov_cells(layers, ctx.xy, ctx.yaw, ctx.hfov, 5.0).sum()) * layers.frame.cell_m**2
        room, _ = self.rooms.classify(ctx.observation)
        objects = self.tagger.tags(ctx.observation)
        self.keypoints.add_open_view(s.floor_id, ctx.xy, ctx.yaw, area, s.step, rgb=ctx.observation.rgb,
                                     description=f"{room}: {', '.join(objects[:6])}", objects=tuple(objects))
