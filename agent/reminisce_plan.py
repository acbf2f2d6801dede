"""The places S_rem visits (paper Sec. 3.6), as typed queue items, and the plan that orders them.

Stage 1 (verify): unconfirmed sightings of the target, then the keypoints the reasoner ranks
most likely to show it. Stage 2 (find stairs): a mapped staircase to an unexplored floor;
without one, a stair sighting and the keypoints the reasoner ranks most likely to lead to
stairs.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.reasoner import Reasoner, keypoint_summaries
from aerrnav.agent.stair_search import StairSearch
from aerrnav.agent.step_context import StepContext, xy_tuple
from aerrnav.agent.targets import TargetMemory
from aerrnav.planning.keypoints import KeypointGraph


class VisitKind(enum.Enum):
    SIGHTING = "sighting"  # stage 1: an unconfirmed sighting of the target
    KEYPOINT = "keypoint"  # stage 1: a keypoint the reasoner ranks for the target
    STAIRS = "stairs"  # stage 2: a mapped staircase to climb
    STAIR_SIGHTING = "stair_sighting"  # stage 2: stairs detected but not mapped yet
    STAIR_KEYPOINT = "stair_keypoint"  # stage 2: a keypoint the reasoner ranks for stairs
    STAIR_FRONTIER = "stair_frontier"  # stage 2: a frontier beside a stair sighting
    LOOK = "look"  # a look around where a visit ended


STAIR_SEARCH = frozenset({VisitKind.STAIR_SIGHTING, VisitKind.STAIR_KEYPOINT, VisitKind.STAIR_FRONTIER})
LOOK_AFTER = frozenset({VisitKind.KEYPOINT, *STAIR_SEARCH})  # visited, then looked around


@dataclass
class Visit:
    """A queued place (world xy, m); `going_down`: a stair sighting at a flight's head."""

    kind: VisitKind
    xy: tuple[float, float]
    going_down: bool = False


def _ranked_keypoints(reasoner: Reasoner, keypoints: KeypointGraph, target: str, floor_id: int, purpose: str,
                      count: int) -> list[tuple[float, float]]:
    summaries = keypoint_summaries(keypoints, floor_id)
    if not summaries:
        return []
    ranked, _ = reasoner.choose_keypoints(target, summaries, purpose)
    return [xy_tuple(keypoints.keypoint(kp_id).xy_m) for kp_id in ranked[:count]]


def reminisce_plan(ctx: StepContext, config: AerrConfig, targets: TargetMemory, keypoints: KeypointGraph,
                   reasoner: Reasoner, stairs: StairSearch, floor_budget_spent: bool) -> list[Visit]:
    """The visits of one reminiscing pass, in order. A floor left on its budget skips the stage-1
    keypoints (it keeps its steps for the next floor)."""
    plan: list[Visit] = []
    floor, c = ctx.floor_id, config
    if c.use_reminiscing:
        plan += [Visit(VisitKind.SIGHTING, xy_tuple(t.center_xyz)) for t in targets.unconfirmed(floor)]
        if c.use_reasoner and floor is not None and not floor_budget_spent:
            plan += [Visit(VisitKind.KEYPOINT, xy) for xy in _ranked_keypoints(
                reasoner, keypoints, ctx.target, floor, "verify_target", c.reminisce.keypoints)]
    to_try = stairs.stairs_to_try(ctx, finish_left_floors=not floor_budget_spent)
    plan += [Visit(VisitKind.STAIRS, xy_tuple(st.center_xy_m)) for st in to_try[:1]]
    if not to_try and (sighting := stairs.stair_sighting(floor)) is not None:
        plan.append(Visit(VisitKind.STAIR_SIGHTING, sighting.xy_m, sighting.going_down))
    if c.use_reminiscing and c.use_reasoner and not to_try and floor is not None:
        plan += [Visit(VisitKind.STAIR_KEYPOINT, xy) for xy in _ranked_keypoints(
            reasoner, keypoints, ctx.target, floor, "find_stairs", c.reminisce.stair_keypoints)]
    return plan
