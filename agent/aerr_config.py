"""The AERR agent's configuration: every symbol of the paper's Sections 3.2–3.7 as a field.

Ablations and baselines are presets of this one config (`PRESETS`), never copied policies:
- `aerr`: the full method (EXP with fast/slow thinking + REC + REM);
- `exp`, `exp_rec`, `exp_rem`: the paper's Table 3 strategy combinations;
- `fixed_no_mllm`, `dynamic_no_mllm`: Table 4 (α = β = 0.5 / dynamic α(k), β(k), reasoner off);
- `nearest_frontier`: the closest frontier, stairs when the floor is exhausted;
- `greedy_value`: VLFM-like, the frontier of highest semantic value, stairs when exhausted.
"""

from __future__ import annotations

from typing import Literal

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


def _agent_mapper() -> MapperConfig:
    # The agent reads only the floors, stairs, doors and layers: the TSDF is not fused (it
    # costs ~6 ms a step and nothing downstream reads it). `aerr-nav map` keeps it.
    return MapperConfig(fuse_tsdf=False)


class AerrConfig(BaseModel):
    """The agent. Units in every field; the paper's symbols where it names them."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    selection: Literal["aerr", "nearest_frontier", "greedy_value"] = Field(
        default="aerr", description="Frontier choice: J(f) (paper), nearest geodesic, or highest value V(f)."
    )
    use_reasoner: bool = Field(default=True, description="Slow thinking at doorframes and reasoner calls (MLLM role).")
    use_recovery: bool = Field(default=True, description="S_rec: recovery when stuck.")
    use_reminiscing: bool = Field(
        default=True, description="S_rem: target verification over keypoints and keypoint-guided stair search."
    )
    mapper: MapperConfig = Field(default_factory=_agent_mapper)
    frontiers: FrontierConfig = Field(default_factory=FrontierConfig)
    value_map: ValueMapConfig = Field(default_factory=ValueMapConfig)
    information: InformationConfig = Field(default_factory=InformationConfig)
    objective: ObjectiveConfig = Field(default_factory=ObjectiveConfig)
    recovery: RecoveryConfig = Field(default_factory=RecoveryConfig)
    follower: FollowerConfig = Field(default_factory=FollowerConfig)
    targets: TargetConfig = Field(default_factory=TargetConfig)
    stair_sightings: StairSightingConfig = Field(
        default_factory=StairSightingConfig,
        description="Detected stairs the geometry has not confirmed: S_rem's stage 2 goes to look (with reminiscing on).",
    )
    initial_spin_turns: int = Field(default=12, ge=0, description="Turns in place at the start and on a new floor (12 × 30°).")
    stop_radius_m: float = Field(
        default=0.75, gt=0,
        description="STOP this close (horizontal) to the target's nearest point; view points lie within 1.0 m.",
    )
    approach_side_max_deg: float = Field(
        default=60.0, gt=0, le=180,
        description="A target is approached, and STOP called, only from within this angle (about its centre) of "
                    "a camera that detected it, while such a cell is walkable: its seen side. A TV against a "
                    "wall was approached from behind the wall (unmapped behind it) at 89° off the cameras.",
    )
    frontier_reached_m: float = Field(default=0.5, gt=0, description="A frontier goal this close is reached (m).")
    max_steps_per_goal: int = Field(default=80, ge=1, description="Steps toward one frontier before it is dropped.")
    max_frontier_failures: int = Field(default=2, ge=1, description="Recoveries on one frontier before it is dropped.")
    max_bumps_per_goal: int = Field(
        default=6, ge=1,
        description="Bumps (blocked steps, and paths the follower refused) around one spot before the current "
                    "goal is given up.",
    )
    bump_area_m: float = Field(
        default=0.5, gt=0,
        description="A forward step ending farther than this from where the bumps began starts a new count (m); "
                    "two side-step lengths, so side-stepping back and forth stays one count.",
    )
    dropped_radius_m: float = Field(default=0.4, gt=0, description="Frontiers this close to a dropped one stay dropped (m).")
    slow_thinking_cooldown_steps: int = Field(
        default=15, ge=1, description="Steps between two slow-thinking calls (a doorframe stays in view a while)."
    )
    slow_thinking_max_distance_m: float = Field(
        default=6.0, gt=0,
        description="Frontiers farther than this (m, geodesic) are no region's candidate in slow thinking: a region "
                    "seen through a doorframe is the next room, and a far frontier in its bearing sent the agent "
                    "across the house and back.",
    )
    slow_thinking_hold_steps: int = Field(default=20, ge=1, description="Steps the reasoner's chosen frontier is kept.")
    navigate_max_steps: int = Field(default=80, ge=1, description="Steps to reach a target before it is rejected.")
    climb_max_steps: int = Field(default=70, ge=1, description="Steps on a staircase before the climb counts as failed.")
    climb_level_max_steps: int = Field(
        default=6, ge=0,
        description="Steps on the new floor's level spent walking toward the climbing line's end before the climb "
                    "counts as done anyway: an end extrapolated past the last tread seen can lie in a wall.",
    )
    stairs_visit_max_steps: int = Field(
        default=160, ge=1,
        description="Steps to reach a staircase's entry before trying other stairs: a house's far side is 15 m "
                    "(60 steps of 0.25 m) away, twice that with turns and detours.",
    )
    stairs_entry_keep_m: float = Field(
        default=1.0, gt=0,
        description="A staircase visit keeps walking to the entry it aimed at while the mapped entry moves less "
                    "than this (m): each frame re-estimates the flight, and a few cm can move the goal to the "
                    "other side of an obstacle.",
    )
    stairs_near_m: float = Field(default=1.0, gt=0, description="Within this of a staircase's entry (m) the agent is near it.")
    stairs_near_max_steps: int = Field(
        default=6, ge=1,
        description="Steps near an entry without reaching it (an entry mapped against a wall, bumps) before CLIMB "
                    "takes over and aligns with the tread line.",
    )
    keypoint_visit_max_steps: int = Field(default=60, ge=1, description="Steps to reach a keypoint being revisited.")
    climb_overshoot_m: float = Field(default=1.0, ge=0, description="Walk this far past the last tread onto the new floor (m).")
    min_drop_area_m2: float = Field(
        default=0.1, ge=0, description="Holes in the floor (drop cells) smaller than this (m²) are not inspected."
    )
    inspected_radius_m: float = Field(default=1.5, gt=0, description="A hole this close to an inspected one counts as inspected (m).")
    inspect_distance_m: float = Field(
        default=1.0, gt=0, description="Look down into a hole from this close to its nearest cell (m); a 30° tilt "
        "sees the treads from 0.4 m out to past a storey's flight.",
    )
    inspect_max_steps: int = Field(default=90, ge=2, description="Steps to reach, face and look into a hole before giving up.")
    inspect_looks: int = Field(
        default=2, ge=1, description="Looks into one hole, from spots apart, until a staircase down is found there."
    )
    reopen_min_steps_left: int = Field(
        default=60, ge=0,
        description="A floor with nothing left to visit has its dropped frontiers and failed stairs reopened once, "
                    "if at least this many steps remain (60 steps reach 15 m); STOP only after that.",
    )
    reminisce_keypoints: int = Field(default=2, ge=0, description="Keypoints revisited in stage 1 (target verification).")
    floor_budget_steps: int = Field(
        default=150, ge=0,
        description="Exploration steps on a floor after which, once a staircase to an unexplored floor is known, "
                    "the agent reminisces and changes floors (0: only when no frontiers remain, as the paper "
                    "states; in a 500-step budget that leaves too little for the next floor).",
    )
    floor_change_min_steps_left: int = Field(
        default=100, ge=0,
        description="The floor budget sends the agent to another floor only while this many steps remain: the "
                    "walk to the stairs, the climb and the look around on arrival take 60–100 steps, so later the "
                    "floor is explored on (house 206 episode 8 left its floor with 69 steps left, 6 m from the goal).",
    )
    railing_focus_radius_m: float = Field(
        default=2.0, gt=0,
        description="Once the floor budget is spent with no flight known but a railing seen, only frontiers this "
                    "close to a railing cell are chosen (m): the gap into the well it fences lies at an end of it, "
                    "and the railing seen may be the far side of the well, a flight's width (about 1 m) away.",
    )
    railing_focus_max_choices: int = Field(
        default=20, ge=0,
        description="Frontier choices beside a railing per floor at most (a railing may fence a landing, not a "
                    "flight): choices come every replan_every_steps, so 20 are about 80 steps.",
    )
    replan_every_steps: int = Field(
        default=4, ge=1,
        description="Steps a frontier choice and its path are kept before J(f) and the path are computed again "
                    "(1 = every step, as VLFM; 4 steps move the agent at most 1 m, a fraction of the 5 m view).",
    )
    pinch_lookahead_m: float = Field(
        default=1.0, gt=0,
        description="A path the follower refuses (too little clearance) marks its first too-narrow point within "
                    "this distance ahead as a refused passage of the floor (m).",
    )
    pinch_radius_m: float = Field(
        default=0.15, gt=0,
        description="Radius of the disc later paths avoid around a refused passage (m); they still go through "
                    "it when it is the only way. It covers the planner's width of a passage the follower's "
                    "clearance (radius + margin + a cell) closes.",
    )
    K_max: int = Field(default=500, ge=1, description="Step budget; STOP is issued at the last step.")
    search_radius_m: float = Field(default=25.0, gt=0, description="Geodesic search radius for frontier distances (m).")


def _preset(**fields: object) -> AerrConfig:
    return AerrConfig.model_validate(fields)


PRESETS: dict[str, AerrConfig] = {
    "aerr": AerrConfig(),
    "exp": _preset(use_recovery=False, use_reminiscing=False),
    "exp_rec": _preset(use_reminiscing=False),
    "exp_rem": _preset(use_recovery=False),
    "fixed_no_mllm": _preset(use_reasoner=False, objective={"mode": "fixed"}),
    "dynamic_no_mllm": _preset(use_reasoner=False),
    "nearest_frontier": _preset(selection="nearest_frontier", use_reasoner=False, use_recovery=False,
                                use_reminiscing=False, floor_budget_steps=0),
    "greedy_value": _preset(selection="greedy_value", use_reasoner=False, use_recovery=False, use_reminiscing=False,
                            floor_budget_steps=0),
}
