"""The AERR agent's configuration: the paper's symbols (Sections 3.2–3.7) as fields, one section a mode.

Sections: `spin`, `explore` (fast thinking), `slow_thinking`, `recover`, `reminisce` (stages
1 and 2), `climb`, `inspect`, `navigate`, `motion` (locomotion shared by the modes), and the
planning and mapping algorithms' own configs. Every heuristic beyond the paper has a switch
here and a description naming the class of failure it addresses.

Ablations and baselines are presets of this one config (`PRESETS`), never copied policies:
- `aerr`: the full method (EXP with fast/slow thinking + REC + REM), Table 4 (f);
- `exp`, `exp_rec`, `exp_rem`: the paper's Table 3 strategy combinations;
- `semantic_only`, `uncertainty_only`, `fixed_no_mllm`, `fixed_mllm`, `dynamic_no_mllm`: Table 4 (a)–(e);
- `nearest_frontier` (the closest frontier) and `greedy_value` (VLFM-like: the frontier of highest
  semantic value), each taking stairs when its floor is exhausted.
"""

from __future__ import annotations

from typing import Literal

from aerrnav.agent.climb_config import ClimbConfig
from aerrnav.agent.doorframes import MapDoorView
from aerrnav.agent.stair_sightings import StairSightingConfig
from aerrnav.agent.targets import TargetConfig
from aerrnav.mapping3d.mapper import MapperConfig
from aerrnav.planning.follower import FollowerConfig
from aerrnav.planning.frontiers import FrontierConfig
from aerrnav.planning.information import InformationConfig
from aerrnav.planning.objective import ObjectiveConfig
from aerrnav.planning.recovery import RecoveryConfig
from aerrnav.planning.value_map import ValueMapConfig
from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


def _agent_mapper() -> MapperConfig:
    # The agent reads only the floors, stairs, doors and layers: the TSDF is not fused (it
    # costs ~6 ms a step and nothing downstream reads it). `aerr-nav map` keeps it. The layers
    # get a 320-px-wide image's points at any camera width (the protocol's is 640).
    return MapperConfig(fuse_tsdf=False, stride_reference_width_px=320)


class SpinConfig(_Section):
    """SPIN: the look around at the start and on arrival on a floor."""

    turns: int = Field(default=12, ge=0, description="Turns in place (12 × 30°: a full turn, as VLFM starts).")


class MotionConfig(_Section):
    """Locomotion shared by the modes: paths, bumps, side-steps, refused passages."""

    replan_every_steps: int = Field(
        default=4, ge=1,
        description="A path is kept this many steps while the agent stays on it and its cells stay free (1 = "
                    "plan every step; 4 steps move at most 1 m, a fraction of the 5 m view).",
    )
    snap_m: float = Field(default=0.6, gt=0, description="Start and goal snap to a traversable cell within this (m).")
    max_bumps_per_goal: int = Field(
        default=6, ge=1,
        description="Bumps (blocked steps, and paths the follower refused) around one spot before the current goal "
                    "is given up: an obstacle the map does not show cannot be planned around.",
    )
    bump_area_m: float = Field(
        default=0.5, gt=0,
        description="A forward step ending farther than this from where the bumps began starts a new count (m); "
                    "two side-step lengths, so side-stepping back and forth stays one count.",
    )
    turning_window_steps: int = Field(
        default=12, ge=2,
        description="That many turns in a row that cancel out, with no step, give the goal up (a goal the follower "
                    "cannot face from here).",
    )
    avoid_refused_passages: bool = Field(
        default=True,
        description="Remember where the follower refused a path (a gap only the planner's thinner inflation "
                    "allows) and plan around it while another way exists: addresses oscillation between a plain "
                    "plan into the gap and a wider plan away from it.",
    )
    pinch_lookahead_m: float = Field(
        default=1.0, gt=0,
        description="A refused path marks its first too-narrow point within this distance ahead (m).",
    )
    pinch_radius_m: float = Field(
        default=0.15, gt=0,
        description="Radius of the disc later paths avoid around a refused passage (m); they still go through it "
                    "when it is the only way.",
    )
    contact_max_detour_m: float | None = Field(
        default=4.0, gt=0,
        description="Beyond the paper. A path longer by more than this (m) than with the bump contacts forgotten "
                    "clears them, as no path does (None: only then). Addresses a doorway sealed by a contact at "
                    "its jamb, the detour running through unknown space that turns out to be walls.",
    )


class ExploreConfig(_Section):
    """EXPLORE: fast thinking over the floor's frontiers."""

    frontier_reached_m: float = Field(default=0.5, gt=0, description="A frontier goal this close is reached (m).")
    max_steps_per_goal: int = Field(default=80, ge=1, description="Steps toward one frontier before it is dropped.")
    max_frontier_failures: int = Field(default=2, ge=1, description="Recoveries on one frontier before it is dropped.")
    dropped_radius_m: float = Field(default=0.4, gt=0, description="Frontiers this close to a dropped one stay dropped (m).")
    keep_choice_steps: int = Field(
        default=4, ge=1,
        description="Steps a frontier choice is kept before J(f) is evaluated again, while it is still a frontier.",
    )
    floor_budget_steps: int = Field(
        default=150, ge=0,
        description="Beyond the paper. Exploration steps on a floor after which, a staircase to an unexplored floor "
                    "(or a stair sighting) known, the agent reminisces and changes floors; 0: only with no frontier "
                    "left, as in the paper. Addresses the step budget spent on the start floor of an inter-floor one.",
    )
    floor_change_min_steps_left: int = Field(
        default=100, ge=0,
        description="The floor budget sends the agent to another floor only while this many steps remain: the walk "
                    "to the stairs, the climb and the look around on arrival take 60–100 steps. Addresses leaving a "
                    "floor too late to search the next.",
    )
    floor_budget_share_of_steps_left: float | None = Field(
        default=0.5, gt=0, le=1,
        description="Beyond the paper. A floor's budget is at most this share of the steps left after its first "
                    "exploration step, less floor_change_min_steps_left (None: floor_budget_steps everywhere): "
                    "addresses a floor reached late, whose full budget ends after the last floor change could start.",
    )
    stair_frontiers: bool = Field(
        default=True,
        description="With reminiscing off, EXPLORE walks to a stair frontier (F_stair, paper Sec. 3.3) once the "
                    "floor has no frontier left or its budget is spent, and climbs: the paper's EXP row changes "
                    "floors this way. With reminiscing on, S_rem's stage 2 goes to the same stairs.",
    )
    railing_focus: bool = Field(
        default=True,
        description="Beyond the paper. Once the floor budget is spent with no flight or stair sighting known but a "
                    "railing seen, explore beside the railing: addresses stairs going down, whose treads a level "
                    "camera sees only through the railing's gap.",
    )
    railing_focus_radius_m: float = Field(
        default=2.0, gt=0,
        description="Frontiers this close to a railing cell are beside it (m): the gap lies at an end of the "
                    "railing, which may be the far side of the well, a flight's width away.",
    )
    railing_focus_max_choices: int = Field(
        default=20, ge=0,
        description="Frontier choices beside a railing per floor at most (a railing may fence a landing): about "
                    "80 steps at one choice every keep_choice_steps.",
    )


class SlowThinkingConfig(_Section):
    """Slow thinking: at a doorframe the reasoner picks the region (and its frontier) to explore."""

    cooldown_steps: int = Field(default=15, ge=1, description="Steps between two calls (a doorframe stays in view a while).")
    max_distance_m: float = Field(
        default=6.0, gt=0,
        description="Frontiers farther than this (m, geodesic) are no region's candidate: a region seen through a "
                    "doorframe is the next room, and a far frontier in its bearing lies in a room behind it.",
    )
    hold_steps: int = Field(default=20, ge=1, description="Steps the reasoner's chosen frontier is kept.")
    trigger: Literal["door_pixels", "map_doors"] = Field(
        default="door_pixels",
        description="Where the doorframes splitting the view come from. door_pixels: the semantic image's door-frame "
                    "pixels (`split_by_doorframes`); map_doors: this floor's geometric doors (mapping3d/doors.py) "
                    "projected into the image (`split_by_map_doors`; with any perception backend).",
    )
    map_doors: MapDoorView = Field(
        default_factory=MapDoorView, description="When a map door is in view (trigger map_doors).",
    )


class RecoverConfig(_Section):
    """RECOVER: far (OMPL path cut into waypoints) and near (fine-grained actions) recovery."""

    waypoint_walk_max_steps: int = Field(default=40, ge=1, description="Steps spent walking the far recovery's waypoints.")


class ReminisceConfig(_Section):
    """REMINISCE: stage 1 (verify sightings and keypoints), stage 2 (find stairs, change floors)."""

    keypoints: int = Field(default=2, ge=0, description="Keypoints revisited in stage 1 (target verification).")
    stair_keypoints: int = Field(default=2, ge=0, description="Keypoints visited in stage 2 when no staircase is known.")
    keypoint_visit_max_steps: int = Field(default=60, ge=1, description="Steps to reach a keypoint being revisited.")
    look_turns: int = Field(default=12, ge=0, description="Turns of the look around at a revisited keypoint.")
    reject_radius_m: float = Field(
        default=2.0, gt=0, description="Unconfirmed sightings this close to a visited place are rejected (m)."
    )
    stair_sightings: bool = Field(
        default=True,
        description="Beyond the paper. Stairs the detector saw but the geometry has not mapped are visited and "
                    "looked at (tilted down at a flight's head): addresses flights seen from afar or from above.",
    )
    sighting_look_distance_m: float = Field(default=1.2, gt=0, description="A stair sighting is looked at from this close (m).")
    sighting_frontiers: bool = Field(
        default=True,
        description="Beyond the paper. Stage 2 without a mapped flight walks to the floor frontiers beside the stair "
                    "sightings, nearest first, and looks around: addresses flights seen only side-on or from behind "
                    "(a U flight hides the other's treads), whose foot lies at the edge of the unknown stairwell.",
    )
    sighting_frontier_radius_m: float = Field(
        default=1.0, gt=0, description="Unknown cells this close to a stair sighting start its stairwell (m)."
    )
    sighting_frontier_visits: int = Field(default=3, ge=0, description="Frontiers beside stair sightings visited per floor.")
    reopen_exhausted_floor: bool = Field(
        default=True,
        description="Beyond the paper. A floor with nothing left to visit has its dropped frontiers and failed "
                    "stairs reopened once: addresses frontiers dropped for a path the map has since opened.",
    )
    reopen_min_steps_left: int = Field(
        default=60, ge=0, description="Reopen only while this many steps remain (60 steps reach 15 m)."
    )
    rearm_floor_budget: bool = Field(
        default=True,
        description="Beyond the paper. When the floor budget's errand finds no staircase that works and the "
                    "agent explores its floor on, the floor is no longer counted as left, so the budget fires "
                    "again once another staircase or stair sighting is known: addresses a flight mapped after "
                    "the errand that is never climbed while frontiers remain.",
    )


class StairVisitConfig(_Section):
    """Walking to a staircase's entry (REMINISCE stage 2, or EXPLORE by F_stair) until CLIMB takes over."""

    max_steps: int = Field(
        default=160, ge=1,
        description="Steps to reach a staircase's entry before trying other stairs: a house's far side is 15 m "
                    "(60 steps) away, twice that with turns and detours.",
    )
    entry_keep_m: float = Field(
        default=1.0, gt=0,
        description="A staircase visit keeps its goal while the mapped entry moves less than this (m): each frame "
                    "re-estimates the flight, and a few cm can move a goal snapped to the map behind a wall.",
    )
    near_m: float = Field(default=1.0, gt=0, description="Within this of a staircase's entry (m) the agent is near it.")
    near_max_steps: int = Field(
        default=6, ge=1,
        description="Steps near an entry without reaching it (an entry mapped against a wall) before CLIMB takes "
                    "over and aligns with the tread line.",
    )


class InspectConfig(_Section):
    """INSPECT (beyond the paper): look down into a hole in the floor, where a flight going down shows."""

    enabled: bool = Field(
        default=True,
        description="Walk to holes in the floor and look into them: addresses stairs going down, whose treads a "
                    "level camera never sees (only rays passing through the floor, `FloorLayers.drops`).",
    )
    min_drop_area_m2: float = Field(default=0.1, ge=0, description="Holes smaller than this (m²) are not inspected.")
    inspected_radius_m: float = Field(default=1.5, gt=0, description="A hole this close to an inspected one counts as inspected (m).")
    distance_m: float = Field(
        default=1.0, gt=0,
        description="Look down into a hole from this close to its nearest cell (m); a 30° tilt sees the treads "
                    "from 0.4 m out to past a storey's flight.",
    )
    max_steps: int = Field(default=90, ge=2, description="Steps to reach, face and look into a hole before giving up.")
    looks: int = Field(default=2, ge=1, description="Looks into one hole, from spots apart, until a staircase down is found.")


class NavigateConfig(_Section):
    """NAVIGATE: approach a confirmed target and STOP."""

    stop_radius_m: float = Field(
        default=0.75, gt=0,
        description="STOP this close (horizontal) to the target's nearest point; view points lie within 1.0 m.",
    )
    approach_side_max_deg: float = Field(
        default=60.0, gt=0, le=180,
        description="A target is approached, and STOP called, only from within this angle (about its centre) of a "
                    "camera that detected it, while such a cell is walkable: addresses approaching an object "
                    "against a wall from the unmapped side behind the wall.",
    )
    stop_needs_clear_line: bool = Field(
        default=True,
        description="Beyond the paper. STOP within stop_radius_m only where the line to the target's nearest point "
                    "crosses no mapped obstacle: addresses a STOP beside the target on the far side of a wall, "
                    "passed on the way to the approach cell.",
    )
    max_steps: int = Field(default=80, ge=1, description="Steps to reach a target before it is rejected.")
    keep_approach_steps: int = Field(default=4, ge=1, description="Steps the chosen approach cell is kept.")
    reach_m: float = Field(
        default=1.0, gt=0, description="With no path left, a target this close (m) counts as reached: a view point's reach."
    )
    unreachable_retries: int = Field(
        default=2, ge=0,
        description="Beyond the paper. A confirmed target with no way to it (no path, or locomotion gave up) is set "
                    "aside for `retry_after_steps` steps, this many times, before it is rejected (0: rejected at "
                    "once): addresses targets confirmed across a room or through a doorway before the way there is "
                    "mapped, which were never chased again.",
    )
    retry_after_steps: int = Field(default=30, ge=1, description="Steps a target without a way to it is set aside.")


class AerrConfig(BaseModel):
    """The agent. Units in every field; the paper's symbols where it names them."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    selection: Literal["aerr", "nearest_frontier", "greedy_value"] = Field(
        default="aerr", description="Frontier choice: J(f) (paper), nearest geodesic, or highest value V(f)."
    )
    use_reasoner: bool = Field(default=True, description="Slow thinking at doorframes and reasoner calls (MLLM role).")
    use_recovery: bool = Field(default=True, description="S_rec: the stuck test and far/near recovery.")
    use_reminiscing: bool = Field(
        default=True,
        description="S_rem: both reminiscing stages (target verification over keypoints, stair search), the floor "
                    "budget's reminiscing and the stair sightings. Off, exploration still changes floors by F_stair.",
    )
    strict: bool = Field(
        default=False,
        description="An exception inside a mode is raised (tests) instead of counted, logged with its traceback in "
                    "the step record, and answered with a turn.",
    )
    K_max: int = Field(default=500, ge=1, description="Step budget; STOP is issued at the last step.")
    search_radius_m: float = Field(default=25.0, gt=0, description="Geodesic search radius for frontier distances (m).")
    mapper: MapperConfig = Field(default_factory=_agent_mapper)
    frontiers: FrontierConfig = Field(default_factory=FrontierConfig)
    value_map: ValueMapConfig = Field(default_factory=ValueMapConfig)
    information: InformationConfig = Field(default_factory=InformationConfig)
    objective: ObjectiveConfig = Field(default_factory=ObjectiveConfig)
    recovery: RecoveryConfig = Field(default_factory=RecoveryConfig, description="The recovery algorithms (N_rec, D_rec, …).")
    follower: FollowerConfig = Field(default_factory=FollowerConfig)
    targets: TargetConfig = Field(default_factory=TargetConfig)
    stair_sightings: StairSightingConfig = Field(default_factory=StairSightingConfig)
    spin: SpinConfig = Field(default_factory=SpinConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    explore: ExploreConfig = Field(default_factory=ExploreConfig)
    slow_thinking: SlowThinkingConfig = Field(default_factory=SlowThinkingConfig)
    recover: RecoverConfig = Field(default_factory=RecoverConfig)
    reminisce: ReminisceConfig = Field(default_factory=ReminisceConfig)
    stair_visit: StairVisitConfig = Field(default_factory=StairVisitConfig)
    climb: ClimbConfig = Field(default_factory=ClimbConfig)
    inspect: InspectConfig = Field(default_factory=InspectConfig)
    navigate: NavigateConfig = Field(default_factory=NavigateConfig)


def _preset(**fields: object) -> AerrConfig:
    return AerrConfig.model_validate(fields)


_BASELINE = {"use_reasoner": False, "use_recovery": False, "use_reminiscing": False, "explore": {"floor_budget_steps": 0},
             "targets": {"tag_check": False}}  # VLFM-like: the detector's word alone

PRESETS: dict[str, AerrConfig] = {
    "aerr": AerrConfig(),
    "exp": _preset(use_recovery=False, use_reminiscing=False),
    "exp_rec": _preset(use_reminiscing=False),
    "exp_rem": _preset(use_recovery=False),
    "semantic_only": _preset(use_reasoner=False, objective={"mode": "semantic_only"}),
    "uncertainty_only": _preset(use_reasoner=False, objective={"mode": "uncertainty_only"}),
    "fixed_no_mllm": _preset(use_reasoner=False, objective={"mode": "fixed"}),
    "fixed_mllm": _preset(objective={"mode": "fixed"}),
    "dynamic_no_mllm": _preset(use_reasoner=False),
    "nearest_frontier": _preset(selection="nearest_frontier", **_BASELINE),
    "greedy_value": _preset(selection="greedy_value", **_BASELINE),
}
