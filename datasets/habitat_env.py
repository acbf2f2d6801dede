"""The `Env` protocol on habitat-sim: Habitat renders and moves the agent, we keep the ground truth.

habitat-sim is an optional dependency (conda, not PyPI); this is the only module of the
project that imports it (and `magnum`, which comes with it), and only when a `HabitatEnv`
is made, so everything else runs without it. Without it a `HabitatSimMissingError` names the
package.

The agent is the benchmark's (REFERENCE.md, "The ObjectNav protocol"), built from the same
`SimConfig` as the embedded simulator: RGB, depth and semantic pinhole sensors of
`width_px` x `height_px` and `hfov_deg`, `body.camera_height_m` above the agent's base;
MOVE_FORWARD `body.forward_step_m`, TURN_LEFT/RIGHT `body.turn_angle_deg`, LOOK_UP/DOWN
`body.tilt_angle_deg` clamped at `body.max_tilt_deg`; no sliding along walls unless
`HabitatConfig.allow_sliding`. STOP is no habitat-sim action: it ends the episode here.

Frames: habitat-sim works in its y-up world ("hab", `mapping3d.frames`); every position and
rotation crosses into our z-up world there (`points_world_from_hab`, `yaw_world_from_quat_hab`,
`pitch_world_from_quat_hab`, and back for the start). An `Observation` is what the embedded
simulator gives: `pose.xyz_world` the agent's base on the navmesh (world, m), yaw about +z,
camera pitch from the RGB sensor's rotation; `T_world_cam` from them (OpenCV camera axes);
depth planar metres with readings outside [min_depth_m, max_depth_m] set to 0 (invalid);
semantic ids as int32 (HM3D: the `.semantic.txt` ids, as `load_scene` numbers instances).

Ground truth stays ours: the scene as `load_scene` reads it and an `EmbeddedSim` over it (the
"twin", never stepped) give the navigation graph, the floors and the instances that the
metrics, floor relations, the oracle and the embedded perception read. Habitat's navmesh and
our graph agree on the body but not cell for cell (README, "how our navigation graph differs").
"""

from __future__ import annotations

import logging
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from aerrnav.datasets.env import Action, AgentBody, Observation, Pose
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.navgraph import NavGraph
from aerrnav.datasets.scene import Scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig, SimState, UnreachableStartError
from aerrnav.mapping3d.frames import (
    T_world_cam_from_pose,
    pitch_world_from_quat_hab,
    points_hab_from_world,
    points_world_from_hab,
    quat_hab_from_yaw_world,
    wrap_angle_rad,
    yaw_world_from_quat_hab,
)
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

log = logging.getLogger(__name__)

RGB_UUID, DEPTH_UUID, SEMANTIC_UUID = "rgb", "depth", "semantic"
# Our actions -> habitat-sim's default controls (habitat_sim/agent/default_controls.py).
ACTION_NAMES: dict[Action, str] = {
    Action.MOVE_FORWARD: "move_forward",
    Action.TURN_LEFT: "turn_left",
    Action.TURN_RIGHT: "turn_right",
    Action.LOOK_UP: "look_up",
    Action.LOOK_DOWN: "look_down",
}
INSTALL_HINT = ("install habitat-sim (conda install habitat-sim -c conda-forge -c aihabitat; it is not on PyPI), "
                "or use env.backend: embedded")


class HabitatSimMissingError(ImportError):
    """habitat-sim (or its magnum bindings) cannot be imported."""


class HabitatConfig(BaseModel):
    """habitat-sim settings beyond the sensors and body (those come from `SimConfig`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    scene_dataset_config: Path | None = Field(
        None, description="Habitat scene dataset config (e.g. hm3d_annotated_basis.scene_dataset_config.json), "
                          "which the semantic annotations of HM3D come through; None: the scene file alone.")
    gpu_device_id: int = Field(0, ge=-1, description="CUDA device habitat-sim renders on (-1: none).")
    allow_sliding: bool = Field(False, description="Slide along walls on a blocked MOVE_FORWARD (the benchmark: no).")
    semantic_sensor: bool = Field(True, description="Add the semantic sensor (the embedded perception reads it).")


def import_habitat_sim() -> tuple[ModuleType, ModuleType]:
    """`habitat_sim` and `magnum`, or a `HabitatSimMissingError` naming what is missing."""
    try:
        import habitat_sim
        import magnum
    except ImportError as error:
        missing = error.name or "habitat_sim"
        raise HabitatSimMissingError(f"the Habitat adapter (datasets/habitat_env.py) needs the {missing!r} "
                                     f"package, which cannot be imported ({error}); {INSTALL_HINT}") from error
    return habitat_sim, magnum


def sensor_specs(habitat_sim: ModuleType, magnum: ModuleType, sim_config: SimConfig,
                 semantic: bool = True) -> list[Any]:
    """The RGB, depth (and semantic) pinhole sensor specs of the benchmark agent, level at zero tilt."""
    kinds = [(RGB_UUID, habitat_sim.SensorType.COLOR), (DEPTH_UUID, habitat_sim.SensorType.DEPTH)]
    if semantic:
        kinds.append((SEMANTIC_UUID, habitat_sim.SensorType.SEMANTIC))
    specs = []
    for uuid, sensor_type in kinds:
        spec = habitat_sim.CameraSensorSpec()
        spec.uuid = uuid
        spec.sensor_type = sensor_type
        spec.sensor_subtype = habitat_sim.SensorSubType.PINHOLE
        spec.resolution = [sim_config.height_px, sim_config.width_px]  # rows, columns
        spec.position = [0.0, sim_config.body.camera_height_m, 0.0]  # hab: y up from the agent's base
        spec.hfov = magnum.Deg(sim_config.hfov_deg)
        specs.append(spec)
    return specs


def agent_configuration(habitat_sim: ModuleType, body: AgentBody, specs: list[Any]) -> Any:
    """The agent: body cylinder, sensors and the discrete action space in habitat-sim's units (m, deg)."""
    agent = habitat_sim.agent.AgentConfiguration()
    agent.height = body.height_m
    agent.radius = body.radius_m
    agent.sensor_specifications = specs
    spec, actuation = habitat_sim.agent.ActionSpec, habitat_sim.agent.ActuationSpec
    agent.action_space = {
        "move_forward": spec("move_forward", actuation(amount=body.forward_step_m)),
        "turn_left": spec("turn_left", actuation(amount=body.turn_angle_deg)),
        "turn_right": spec("turn_right", actuation(amount=body.turn_angle_deg)),
        "look_up": spec("look_up", actuation(amount=body.tilt_angle_deg, constraint=body.max_tilt_deg)),
        "look_down": spec("look_down", actuation(amount=body.tilt_angle_deg, constraint=body.max_tilt_deg)),
    }
    return agent


def quat_xyzw(rotation: Any) -> NDArray[np.float64]:
    """[x, y, z, w] of a habitat-sim rotation (a numpy-quaternion, or already coefficients)."""
    if all(hasattr(rotation, axis) for axis in ("x", "y", "z", "w")):
        return np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=float)
    coefficients = np.asarray(rotation, dtype=float).reshape(-1)
    if coefficients.shape != (4,):
        raise ValueError(f"habitat-sim rotation: expected a quaternion or 4 coefficients, got {rotation!r}")
    return coefficients


def pose_world_from_agent_state(position_hab: Any, rotation_hab: Any, camera_rotation_hab: Any | None) -> Pose:
    """Our pose (z-up world) of a Habitat agent state: base position, body yaw, camera tilt (0 without a camera)."""
    x, y, z = (float(v) for v in points_world_from_hab(np.asarray(position_hab, dtype=float)))
    yaw_rad = wrap_angle_rad(yaw_world_from_quat_hab(quat_xyzw(rotation_hab)))
    pitch_rad = 0.0 if camera_rotation_hab is None else pitch_world_from_quat_hab(quat_xyzw(camera_rotation_hab))
    return Pose((x, y, z), yaw_rad, round(pitch_rad, 9))


def sensed_depth_m(depth: NDArray[Any], min_depth_m: float, max_depth_m: float) -> NDArray[np.float32]:
    """(H,W) float32 planar depth (m) from habitat-sim's (H,W) or (H,W,1) metres; outside the range or not
    finite: 0 (invalid)."""
    depth_m = np.asarray(depth, dtype=np.float32)
    if depth_m.ndim == 3 and depth_m.shape[2] == 1:
        depth_m = depth_m[:, :, 0]
    valid = np.isfinite(depth_m) & (depth_m >= min_depth_m) & (depth_m <= max_depth_m)
    return np.where(valid, depth_m, np.float32(0.0)).astype(np.float32)


def habitat_scene_path(scene_id: str, scenes_dir: Path | None, resolved: Path) -> Path:
    """The file habitat-sim opens: `scene_id` under `scenes_dir` as habitat-lab joins them (a `.basis.glb`
    stays basis, which Habitat decodes), else the file our own lookup found."""
    candidate = Path(scene_id) if scenes_dir is None else scenes_dir / scene_id
    return candidate if candidate.is_file() else resolved


class HabitatEnv:
    """`Env` on habitat-sim (module docstring); the evaluation loop reads `scene`, `navgraph`, `config`
    and `state` as it does the embedded simulator's."""

    def __init__(self, scene_path: str | Path, scene: Scene, config: SimConfig | None = None,
                 habitat: HabitatConfig | None = None, navgraph: NavGraph | None = None, seed: int = 0) -> None:
        self._habitat_sim, magnum = import_habitat_sim()
        self.config = config or SimConfig()
        self.habitat = habitat or HabitatConfig()
        if self.config.odometry_noise.forward_std_m or self.config.odometry_noise.lateral_std_m or \
                self.config.odometry_noise.turn_std_deg or self.config.depth_noise.enabled:
            log.warning("habitat: the embedded simulator's odometry and depth noise models are not applied")
        self.twin = EmbeddedSim(scene, self.config, navgraph=navgraph, seed=seed)  # ground truth, never stepped
        self.scene, self.navgraph, self.K = self.twin.scene, self.twin.navgraph, self.twin.K
        self.scene_path = Path(scene_path)
        self.render_images = True  # Habitat renders every step either way; kept for the evaluation loop
        self.state: SimState | None = None
        self.episode: Episode | None = None
        self._last: dict[str, Any] = {}

        hs = self._habitat_sim
        backend = hs.SimulatorConfiguration()
        backend.scene_id = str(self.scene_path)
        if self.habitat.scene_dataset_config is not None:
            backend.scene_dataset_config_file = str(self.habitat.scene_dataset_config)
        backend.gpu_device_id = self.habitat.gpu_device_id
        backend.allow_sliding = self.habitat.allow_sliding
        backend.enable_physics = False
        backend.random_seed = seed
        specs = sensor_specs(hs, magnum, self.config, self.habitat.semantic_sensor)
        agent = agent_configuration(hs, self.config.body, specs)
        self.sim = hs.Simulator(hs.Configuration(backend, [agent]))
        log.info("habitat: %s, %dx%d px, hfov %.0f deg", self.scene_path, self.config.width_px, self.config.height_px,
                 self.config.hfov_deg)

    # -- Env protocol -------------------------------------------------------------------
    def reset(self, episode: Episode) -> Observation:
        start = np.array(episode.start_xyz_world, dtype=float)
        if start.shape != (3,) or not np.isfinite(start).all():
            raise UnreachableStartError(f"episode {episode.episode_id}: start_position {tuple(start.tolist())} "
                                        "is not a finite (x, y, z) point")
        state = self._habitat_sim.agent.AgentState()
        state.position = points_hab_from_world(start).astype(np.float32)
        state.rotation = quat_hab_from_yaw_world(episode.start_yaw_rad)  # [x, y, z, w]; set_state converts a list
        self.sim.get_agent(0).set_state(state, reset_sensors=True)
        self._last = dict(self.sim.get_sensor_observations())
        pose = self._agent_pose()
        self.episode = episode
        self.state = SimState(pose=pose, estimate=pose, trajectory_xyz=[pose.xyz_world])
        return self._observe(collided=False)

    def step(self, action: Action) -> Observation:
        state = self._require_state()
        if self.episode_over:
            raise RuntimeError("step() after the episode is over; call reset()")
        state.steps += 1
        collided = False
        if action == Action.STOP:
            state.stop_called = True
        elif action in ACTION_NAMES:
            self._last = dict(self.sim.step(ACTION_NAMES[action]))
            collided = bool(self.sim.previous_step_collided) and action == Action.MOVE_FORWARD
            state.collisions += int(collided)
            state.pose = state.estimate = self._agent_pose()
        else:
            raise ValueError(f"unknown action {action!r}")
        state.trajectory_xyz.append(state.pose.xyz_world)
        return self._observe(collided)

    @property
    def episode_over(self) -> bool:
        state = self._require_state()
        return state.stop_called or state.steps >= self.config.max_steps

    def close(self) -> None:
        """Release habitat-sim's renderer."""
        self.sim.close()

    # -- helpers ------------------------------------------------------------------------
    def _agent_pose(self) -> Pose:
        agent_state = self.sim.get_agent(0).get_state()
        camera = agent_state.sensor_states.get(RGB_UUID)
        return pose_world_from_agent_state(agent_state.position, agent_state.rotation,
                                           None if camera is None else camera.rotation)

    def _observe(self, collided: bool) -> Observation:
        state = self._require_state()
        pose = state.pose
        T_world_cam = T_world_cam_from_pose(pose.xyz_array(), pose.yaw_rad, pose.pitch_rad,
                                            self.config.body.camera_height_m)
        rgb = np.ascontiguousarray(np.asarray(self._last[RGB_UUID])[:, :, :3], dtype=np.uint8)  # RGBA -> RGB
        depth_m = sensed_depth_m(self._last[DEPTH_UUID], self.config.min_depth_m, self.config.max_depth_m)
        semantic = self._last.get(SEMANTIC_UUID)
        semantic_ids = None if semantic is None else np.asarray(semantic).astype(np.int32)
        return Observation(rgb, depth_m, self.K, T_world_cam, pose, state.steps, semantic_ids, collided,
                           extras={"true_pose": pose})

    def _require_state(self) -> SimState:
        if self.state is None:
            raise RuntimeError("call reset(episode) first")
        return self.state

