"""Record a whole-house survey as a TUM RGB-D sequence (for the mapping benchmark).

`record_sequence` runs the privileged survey walker (`datasets.survey`) in the embedded
simulator and writes, in one folder:

    rgb.txt, depth.txt, rgb/, depth/, groundtruth.txt, intrinsics.json   (datasets.sequences layout)
    survey_route.json        the resolved configs, the start pose and the ordered targets
    survey_trajectory.json   per frame: step, timestamp, true pose, target index, action taken

Frame k (the k-th observation, 0 = after reset) has timestamp k * 0.1 s; groundtruth.txt
holds the true camera pose T_world_cam of every frame.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from aerrnav.datasets.env import Pose
from aerrnav.datasets.scene import Scene
from aerrnav.datasets.sequences import SequenceWriter, check_sequence_folder
from aerrnav.datasets.simulator import SimConfig
from aerrnav.datasets.survey import SurveyConfig, start_survey
from aerrnav.mapping3d.frames import T_world_cam_from_pose

log = logging.getLogger(__name__)

FRAME_PERIOD_S = 0.1  # timestamp step between consecutive frames (s)
ROUTE_FILE = "survey_route.json"
TRAJECTORY_FILE = "survey_trajectory.json"


@dataclass(frozen=True)
class RecordedSurvey:
    """What `record_sequence` wrote: the folder, frames, actions, targets reached and skipped."""

    path: Path
    frames: int
    steps: int
    targets: int
    reached: int
    skipped: tuple[int, ...]
    route_finished: bool


def _pose_dict(pose: Pose) -> dict[str, object]:
    return {"xyz_world": list(pose.xyz_world), "yaw_rad": pose.yaw_rad, "pitch_rad": pose.pitch_rad}


def record_sequence(scene: Scene, out_dir: str | Path, sim_config: SimConfig | None = None,
                    survey_config: SurveyConfig | None = None, seed: int = 0) -> RecordedSurvey:
    """Survey `scene` and write the frames, route and true trajectory to `out_dir` (module docstring).

    `seed` seeds the simulator; the start pose and spins follow `survey_config.seed`. A
    folder that already holds a sequence is not overwritten (FileExistsError).
    """
    out = Path(out_dir)
    check_sequence_folder(out)
    survey_config = survey_config or SurveyConfig()
    session = start_survey(scene, sim_config, survey_config, seed)
    sim_config = session.sim.config
    body = sim_config.body
    frames: list[dict[str, object]] = []
    with SequenceWriter(out, session.sim.K, sim_config.width_px, sim_config.height_px) as writer:
        for k, observation in enumerate(session.observations()):
            true_pose = observation.extras["true_pose"]
            assert isinstance(true_pose, Pose)
            T_world_cam = T_world_cam_from_pose(true_pose.xyz_array(), true_pose.yaw_rad, true_pose.pitch_rad,
                                                body.camera_height_m)
            timestamp_s = round(k * FRAME_PERIOD_S, 6)
            writer.write(timestamp_s, observation.rgb, observation.depth_m, T_world_cam)
            if k > 0:  # the action taken after frame k-1 led here
                frames[-1]["action"] = session.actions[k - 1].name
                frames[-1]["target_index"] = session.agent.state.records[k - 1].target_index
            frames.append({"step": observation.step, "timestamp_s": timestamp_s, "true_pose": _pose_dict(true_pose),
                           "collided": observation.collided, "action": None, "target_index": None})
    state = session.agent.state
    route_finished = state.target_index >= len(session.route)
    (out / ROUTE_FILE).write_text(json.dumps({
        "scene": scene.name,
        "seed": seed,
        "survey_config": survey_config.model_dump(mode="json"),
        "sim_config": sim_config.model_dump(mode="json"),
        "frame_period_s": FRAME_PERIOD_S,
        "start": _pose_dict(session.start),
        "targets": [t.to_dict() for t in session.route],
        "reached": state.reached,
        "skipped": state.skipped,
        "route_finished": route_finished,
    }, indent=1) + "\n", encoding="utf-8")
    (out / TRAJECTORY_FILE).write_text(json.dumps({"scene": scene.name, "frames": frames}) + "\n", encoding="utf-8")
    log.info("%s: survey of %s, %d frames, %d of %d targets reached%s", out, scene.name, len(frames),
             len(state.reached), len(session.route), "" if route_finished else " (route not finished)")
    return RecordedSurvey(out, len(frames), state.steps, len(session.route), len(state.reached),
                          tuple(state.skipped), route_finished)
