"""The agent's components for one episode, built by a factory and handed in (kiss-icp style).

`build_episode_parts` makes the memory of one episode (map, targets, stair sightings,
keypoint graph, floor ledger), the shared locomotion and the modes wired to them. An agent
calls it on every reset; tests call it to drive one mode through its public interface.
"""

from __future__ import annotations

from dataclasses import dataclass

from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.handoff import Handoff
from aerrnav.agent.keypoint_views import KeypointViews
from aerrnav.agent.mode_climb import ClimbMode
from aerrnav.agent.mode_explore import ExploreMode
from aerrnav.agent.mode_inspect import HoleFinder, InspectMode
from aerrnav.agent.mode_navigate import NavigateMode
from aerrnav.agent.mode_recover import RecoverMode
from aerrnav.agent.mode_reminisce import ReminisceMode
from aerrnav.agent.mode_spin import SpinMode
from aerrnav.agent.modes import DoneMode, Mode, ModeHandler
from aerrnav.agent.motion import Motion
from aerrnav.agent.perceive import Backends
from aerrnav.agent.slow_thinking import SlowThinking
from aerrnav.agent.stair_search import StairSearch
from aerrnav.agent.stair_sightings import StairSightings
from aerrnav.agent.targets import TargetMemory
from aerrnav.datasets.env import AgentBody
from aerrnav.mapping3d.mapper import Mapper
from aerrnav.planning.follower import WaypointFollower
from aerrnav.planning.keypoints import KeypointGraph


@dataclass
class EpisodeParts:
    """Everything one episode builds and forgets."""

    mapper: Mapper
    targets: TargetMemory
    sightings: StairSightings
    keypoints: KeypointGraph
    ledger: FloorLedger
    motion: Motion
    stairs: StairSearch
    handoff: Handoff
    modes: dict[Mode, ModeHandler]


def build_episode_parts(config: AerrConfig, backends: Backends, body: AgentBody) -> EpisodeParts:
    mapper, targets, sightings = Mapper(config.mapper), TargetMemory(config.targets), StairSightings(config.stair_sightings)
    keypoints, ledger, handoff = KeypointGraph(), FloorLedger(), Handoff()
    motion = Motion(config.motion, WaypointFollower(config.follower, body), body)
    stairs = StairSearch(config, mapper, ledger, sightings)
    holes = HoleFinder(config.inspect, ledger, stairs)
    views = KeypointViews(keypoints, backends)
    turn = body.turn_angle_deg
    modes: dict[Mode, ModeHandler] = {
        Mode.SPIN: SpinMode(config.spin, targets, views, handoff),
        Mode.EXPLORE: ExploreMode(config, targets, ledger, motion, stairs, holes,
                                  SlowThinking(config.slow_thinking, backends), views, handoff),
        Mode.RECOVER: RecoverMode(config, targets, ledger, motion, backends.reasoner, handoff, body),
        Mode.REMINISCE: ReminisceMode(config, targets, keypoints, ledger, motion, stairs, backends, handoff, turn),
        Mode.CLIMB: ClimbMode(config.climb, mapper, ledger, motion, handoff, turn),
        Mode.INSPECT: InspectMode(config.inspect, targets, motion, stairs, holes, handoff, turn),
        Mode.NAVIGATE: NavigateMode(config, targets, motion, config.follower),
        Mode.DONE: DoneMode(),
    }
    return EpisodeParts(mapper, targets, sightings, keypoints, ledger, motion, stairs, handoff, modes)
