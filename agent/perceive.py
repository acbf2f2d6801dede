"""The perception step (paper Sec. 3.3): value map, target and stair detections, doorway keypoints."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.noisy_perception import DoorframeNoiser
from aerrnav.agent.perception import Detector, ImageTextScorer, ObjectTagger, RoomClassifier
from aerrnav.agent.reasoner import Reasoner
from aerrnav.agent.stair_sightings import StairSightings
from aerrnav.agent.step_context import StepContext
from aerrnav.agent.targets import TargetMemory
from aerrnav.mapping3d.doors import DoorDetection
from aerrnav.planning.information import fov_window
from aerrnav.planning.keypoints import KeypointGraph
from aerrnav.planning.value_map import fuse_frame_in_place

STAIR_CUES = ("stairs", "railing")  # detections kept by StairSightings (a railing fences a flight going down)


@dataclass
class Backends:
    """The perception and reasoning backends (paper: Grounding-DINO/SAM, BLIP-2, RAM, Places365, GPT-4o).

    instance_categories: instance id -> category of the semantic sensor, for the embedded
    backends and the doorframe split (empty when no semantic sensor exists); doorframes: the
    doorframe split's noise (missed and false doorframes; none by default)."""

    detector: Detector
    scorer: ImageTextScorer
    rooms: RoomClassifier
    tagger: ObjectTagger
    reasoner: Reasoner
    instance_categories: dict[int, str]
    doorframes: DoorframeNoiser = field(default_factory=DoorframeNoiser)


def perceive(ctx: StepContext, config: AerrConfig, backends: Backends, targets: TargetMemory,
             sightings: StairSightings, keypoints: KeypointGraph, new_doors: list[DoorDetection]) -> None:
    """Fuse the frame's target score into the value map, file the detections (targets; stairs and
    railings for the stair search), confirm or refute targets in view, follow the agent's room and
    vote its type, add doorway keypoints (in that room)."""
    obs, layers = ctx.observation, ctx.layers
    if layers is not None:
        visible, origin = fov_window(layers.obstacle, layers.frame, ctx.xy, ctx.yaw, ctx.hfov, config.information.range_m)
        score = float(backends.scorer.score(obs, ctx.target))
        fuse_frame_in_place(layers.value, layers.confidence, layers.frame, ctx.xy, ctx.yaw, ctx.hfov, score, visible,
                            origin, config.value_map)
    # One detector call for the target and, for the stair search, stairs and railings.
    stairs_wanted = (config.use_reminiscing and config.reminisce.stair_sightings and layers is not None
                     and ctx.floor_id is not None)
    for detection in backends.detector.detect(obs, [ctx.target, *STAIR_CUES] if stairs_wanted else [ctx.target]):
        if detection.mask is None:
            continue
        if stairs_wanted and detection.category in STAIR_CUES and ctx.target not in STAIR_CUES:
            add = sightings.add if detection.category == "stairs" else sightings.add_railing
            add(detection.mask, obs.depth_m, obs.K, obs.T_world_cam, ctx.floor_id, layers.z_m)
            continue
        tagged = (detection.category in backends.tagger.tags(obs, detection.mask)
                  if config.targets.tag_check else None)
        targets.add_detection(detection.mask, obs.depth_m, obs.K, obs.T_world_cam, detection.category,
                              detection.score, ctx.step, ctx.floor_id, tagged)
    targets.observe(obs.depth_m, obs.K, obs.T_world_cam, ctx.step)
    if ctx.floor_id is not None:
        keypoints.add_floor(ctx.floor_id)
        room = follow_rooms(ctx, ctx.floor_id, backends, keypoints)
        for door in new_doors:
            keypoints.add_entrance(ctx.floor_id, np.array(door.center_xy_m), door.normal_yaw_rad, ctx.step, rgb=obs.rgb,
                                   room_id=room, description="doorway")


def follow_rooms(ctx: StepContext, floor_id: int, backends: Backends, keypoints: KeypointGraph) -> int:
    """Fill the room graph (paper Sec. 3.7): keypoints taken since the last step go into the room
    the agent was in, the agent follows through the doors to its room now, and the room classifier's
    answer for the view is a vote on that room's type. Returns the agent's room."""
    keypoints.tracker.place_keypoints()
    room = keypoints.tracker.follow(floor_id, ctx.xy)
    room_type, score = backends.rooms.classify(ctx.observation)
    keypoints.tracker.vote(room, room_type, score)
    return room
