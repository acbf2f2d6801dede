"""CLIMB's configuration (a section of `AerrConfig`): following a flight's tread line to the next floor."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ClimbConfig(BaseModel):
    """CLIMB: follow the flight's tread line to the next floor."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_steps: int = Field(
        default=70, ge=1,
        description="Steps on a staircase without reaching a new height before the climb counts as failed.",
    )
    max_total_steps: int = Field(default=150, ge=1, description="Steps on a staircase before the climb counts as failed.")
    walk_to_foot: bool = Field(
        default=True,
        description="Beyond the paper. On the floor it leaves and over foot_reach_m from the line's entry, the agent "
                    "walks there by a path off the flight first. Addresses a climb begun beside a flight (its "
                    "entry moved as the map refined it), heading for the next tread into the flight's side.",
    )
    foot_reach_m: float = Field(default=0.35, gt=0, description="The entry counts as reached this close (m).")
    follow_refined_flight: bool = Field(
        default=True,
        description="Beyond the paper. The flight climbed is, each step, the mapped staircase of the floor left with "
                    "a tread nearest the agent's feet (3D, within refined_flight_reach_m), before the one with its "
                    "centre within 1.5 m of the first's. Addresses an L or U flight mapped part by part as the "
                    "agent climbs: a stale partial line, extrapolated into the landing's wall.",
    )
    refined_flight_reach_m: float = Field(default=1.0, gt=0, description="See follow_refined_flight (m).")
    level_max_steps: int = Field(
        default=6, ge=0,
        description="Steps on the new floor's level spent walking toward the line's end before the climb counts "
                    "as done anyway: an end extrapolated past the last tread seen can lie in a wall.",
    )
    overshoot_m: float = Field(default=1.0, ge=0, description="Walk this far past the last tread onto the new floor (m).")
    run_direction_treads: int = Field(
        default=4, ge=1,
        description="Beyond the paper. Past the last tread mapped, the climb goes on in the direction of this many "
                    "treads back (not across a landing); 1: the last two treads' direction. Addresses a climb pressed "
                    "into a side wall: a top tread seen in part has its centre off the flight's axis, and the last "
                    "two centres then point sideways.",
    )
    landing_scan: bool = Field(
        default=True,
        description="Beyond the paper. Blocked on the flight with no mapped tread beyond the agent's height, it turns "
                    "in place (once per height) until the map shows one: addresses L and U staircases, whose next "
                    "flight, beside or behind the landing, is out of view while the agent faces the first's way.",
    )
    landing_scan_turns: int = Field(default=12, ge=1, description="Turns of a landing scan at most (12 × 30°: a full turn).")


__all__ = ["ClimbConfig"]
