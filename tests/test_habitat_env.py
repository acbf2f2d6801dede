"""The Habitat adapter: only it imports habitat-sim; against a fake `habitat_sim` it builds the
benchmark's sensors and action space, converts observations and poses (Habitat y-up -> our z-up);
with the real package installed, one short episode."""

from __future__ import annotations

import ast
import enum
import importlib.util
import math
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from aerrnav.agent.config import RunConfig
from aerrnav.agent.scene_group import open_scene
from aerrnav.datasets.env import Action
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.habitat_env import (
    HabitatConfig,
    HabitatEnv,
    HabitatSimMissingError,
    pose_world_from_agent_state,
    sensed_depth_m,
)
from aerrnav.datasets.simulator import SimConfig
from aerrnav.mapping3d.frames import (
    T_world_cam_from_pose,
    intrinsics_from_hfov,
    points_hab_from_world,
    quat_hab_from_yaw_world,
)

from .synthetic import staircase_scene

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agent", "datasets", "mapping3d", "planning")
ADAPTER = Path("datasets/habitat_env.py")
SMALL = SimConfig(width_px=40, height_px=30)
HABITAT_INSTALLED = importlib.util.find_spec("habitat_sim") is not None


# -- who imports habitat -----------------------------------------------------------------------


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_only_the_adapter_imports_habitat() -> None:
    importers = set()
    files = [p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))]
    assert len(files) > 50
    for path in files:
        roots = {name.split(".")[0] for name in _imported_modules(path)}
        if roots & {"habitat_sim", "habitat"}:
            importers.add(path.relative_to(ROOT))
    assert importers == {ADAPTER}


# -- a fake habitat_sim ---------------------------------------------------------------------


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of [x, y, z, w] quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def _axis_quat(axis: tuple[float, float, float], angle_rad: float) -> np.ndarray:
    return np.array([*(np.array(axis) * math.sin(angle_rad / 2)), math.cos(angle_rad / 2)])


@dataclass
class FakeQuat:  # numpy-quaternion's attribute names
    x: float
    y: float
    z: float
    w: float


@dataclass
class FakeAgentState:
    position: Any = field(default_factory=lambda: np.zeros(3))
    rotation: Any = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])
    sensor_states: dict[str, Any] = field(default_factory=dict)


@dataclass
class FakeSixDOF:
    position: np.ndarray
    rotation: FakeQuat


class FakeAgent:
    """A point on the plane y_hab = 0 with a yaw about +y and a camera pitch about its x axis; a wall at
    x_hab = `wall_x` blocks forward moves."""

    def __init__(self, config: Any, wall_x: float) -> None:
        self.config = config
        self.position = np.zeros(3)
        self.rotation = np.array([0.0, 0.0, 0.0, 1.0])
        self.pitch_rad = 0.0
        self.wall_x = wall_x

    def set_state(self, state: FakeAgentState, reset_sensors: bool = True) -> None:
        self.position = np.asarray(state.position, float).copy()
        self.rotation = np.asarray(state.rotation, float)  # a list, as the adapter gives it
        if reset_sensors:
            self.pitch_rad = 0.0

    def get_state(self) -> FakeAgentState:
        camera = _quat_mul(self.rotation, _axis_quat((1.0, 0.0, 0.0), self.pitch_rad))
        return FakeAgentState(self.position.copy(), FakeQuat(*self.rotation),
                              {"rgb": FakeSixDOF(self.position + np.array([0, 0.88, 0]), FakeQuat(*camera))})

    def act(self, name: str) -> bool:
        actuation = self.config.action_space[name].actuation
        if name == "move_forward":
            x, y, z, w = self.rotation
            forward = -np.array([2 * (x * z + w * y), 0.0, 1 - 2 * (x * x + y * y)])  # rotated -z
            moved = self.position + actuation.amount * forward
            if moved[0] > self.wall_x:
                return True
            self.position = moved
        elif name in ("turn_left", "turn_right"):
            sign = 1.0 if name == "turn_left" else -1.0
            self.rotation = _quat_mul(_axis_quat((0.0, 1.0, 0.0), sign * math.radians(actuation.amount)), self.rotation)
        else:
            sign = 1.0 if name == "look_up" else -1.0
            limit = math.radians(actuation.constraint)
            self.pitch_rad = float(np.clip(self.pitch_rad + sign * math.radians(actuation.amount), -limit, limit))
        return False


class FakeSimulator:
    instances: ClassVar[list[FakeSimulator]] = []  # every one made, newest last

    def __init__(self, configuration: Any) -> None:
        self.configuration = configuration
        self.backend, (agent_config,) = configuration.sim_cfg, configuration.agents
        self.agent = FakeAgent(agent_config, wall_x=1.0)
        self.actions: list[str] = []
        self.previous_step_collided = False
        self.closed = False
        FakeSimulator.instances.append(self)

    def get_agent(self, index: int) -> FakeAgent:
        assert index == 0
        return self.agent

    def get_sensor_observations(self) -> dict[str, np.ndarray]:
        observations = {}
        for spec in self.agent.config.sensor_specifications:
            h, w = spec.resolution
            if spec.uuid == "rgb":
                observations["rgb"] = np.full((h, w, 4), (10, 20, 30, 255), np.uint8)
            elif spec.uuid == "depth":
                observations["depth"] = np.tile(np.linspace(0.1, 8.0, w, dtype=np.float32), (h, 1))  # metres
            else:
                observations["semantic"] = np.full((h, w), 7, np.uint32)
        return observations

    def step(self, name: str) -> dict[str, np.ndarray]:
        self.actions.append(name)
        self.previous_step_collided = self.agent.act(name)
        return self.get_sensor_observations()

    def close(self) -> None:
        self.closed = True


class _Bag:
    """A config object: any attribute may be set."""

    def __init__(self, **kwargs: Any) -> None:
        self.__dict__.update(kwargs)


class FakeSensorType(enum.Enum):
    COLOR = 1
    DEPTH = 2
    SEMANTIC = 3


class FakeSensorSubType(enum.Enum):
    PINHOLE = 1


def _fake_modules() -> dict[str, types.ModuleType]:
    hs, agent, magnum = (types.ModuleType(n) for n in ("habitat_sim", "habitat_sim.agent", "magnum"))
    vars(agent).update(
        AgentConfiguration=_Bag, AgentState=FakeAgentState,
        ActionSpec=lambda name, actuation: _Bag(name=name, actuation=actuation),
        ActuationSpec=lambda amount, constraint=None: _Bag(amount=amount, constraint=constraint))
    vars(hs).update(
        SensorType=FakeSensorType, SensorSubType=FakeSensorSubType, CameraSensorSpec=_Bag,
        SimulatorConfiguration=_Bag, Configuration=lambda sim_cfg, agents: _Bag(sim_cfg=sim_cfg, agents=agents),
        Simulator=FakeSimulator, agent=agent)
    vars(magnum).update(Deg=lambda degrees: ("deg", float(degrees)))
    return {"habitat_sim": hs, "habitat_sim.agent": agent, "magnum": magnum}


@pytest.fixture
def fake_habitat(monkeypatch: pytest.MonkeyPatch) -> type[FakeSimulator]:
    for name, module in _fake_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    FakeSimulator.instances = []
    return FakeSimulator


@pytest.fixture(scope="module")
def scene():
    return staircase_scene("straight")


def _episode(xyz_world: tuple[float, float, float], yaw_rad: float) -> Episode:
    return Episode("e0", "stairs.glb", xyz_world, yaw_rad, "chair", (), math.inf, 0.0)


def _start(env: HabitatEnv) -> tuple[float, float, float]:
    x, y, z = env.navgraph.node_xyz[env.navgraph.n_nodes // 3]
    return float(x), float(y), float(z)


# -- the adapter against the fake -------------------------------------------------------------


def test_missing_habitat_sim_is_named(monkeypatch: pytest.MonkeyPatch, scene) -> None:
    monkeypatch.setitem(sys.modules, "habitat_sim", None)  # import raises ImportError
    with pytest.raises(HabitatSimMissingError, match=r"'habitat_sim' package.*habitat-sim"):
        HabitatEnv("house.glb", scene, SMALL)


def test_sensor_spec_and_agent_are_the_benchmarks(fake_habitat, scene, tmp_path: Path) -> None:
    dataset = tmp_path / "hm3d.scene_dataset_config.json"
    env = HabitatEnv("house.basis.glb", scene, SMALL, HabitatConfig(scene_dataset_config=dataset, gpu_device_id=1))
    (sim,) = fake_habitat.instances
    assert sim.backend.scene_id == "house.basis.glb" and sim.backend.scene_dataset_config_file == str(dataset)
    assert sim.backend.allow_sliding is False and sim.backend.gpu_device_id == 1
    agent = sim.agent.config
    assert (agent.height, agent.radius) == (0.88, 0.18)
    specs = {s.uuid: s for s in agent.sensor_specifications}
    assert {u: s.sensor_type.name for u, s in specs.items()} == {"rgb": "COLOR", "depth": "DEPTH", "semantic": "SEMANTIC"}
    for spec in specs.values():
        assert spec.resolution == [30, 40]  # rows, columns
        assert spec.position == [0.0, 0.88, 0.0]  # y up
        assert spec.hfov == ("deg", 79.0) and spec.sensor_subtype.name == "PINHOLE"
    actions = {name: (a.name, a.actuation.amount, a.actuation.constraint) for name, a in agent.action_space.items()}
    assert actions == {"move_forward": ("move_forward", 0.25, None), "turn_left": ("turn_left", 30.0, None),
                       "turn_right": ("turn_right", 30.0, None), "look_up": ("look_up", 30.0, 60.0),
                       "look_down": ("look_down", 30.0, 60.0)}
    np.testing.assert_allclose(env.K, intrinsics_from_hfov(40, 30, 79.0))
    env.close()
    assert sim.closed
    HabitatEnv("house.glb", scene, SMALL, HabitatConfig(semantic_sensor=False))
    assert [s.uuid for s in fake_habitat.instances[-1].agent.config.sensor_specifications] == ["rgb", "depth"]


def test_actions_map_onto_habitat_names_and_stop_ends_the_episode(fake_habitat, scene) -> None:
    env = HabitatEnv("house.glb", scene, SMALL.model_copy(update={"max_steps": 8}))
    env.reset(_episode(_start(env), 0.0))
    for action in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.LOOK_UP, Action.LOOK_DOWN):
        env.step(action)
    (sim,) = fake_habitat.instances
    assert sim.actions == ["move_forward", "turn_left", "turn_right", "look_up", "look_down"]
    assert not env.episode_over
    env.step(Action.STOP)
    assert sim.actions[-1] == "look_down"  # STOP is ours, not habitat-sim's
    assert env.episode_over and env.state is not None and env.state.stop_called and env.state.steps == 6
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(Action.MOVE_FORWARD)
    env.reset(_episode(_start(env), 0.0))
    for _ in range(8):
        env.step(Action.TURN_LEFT)
    assert env.episode_over and not env.state.stop_called  # the step budget


def test_observations_have_the_projects_shapes_dtypes_and_units(fake_habitat, scene) -> None:
    env = HabitatEnv("house.glb", scene, SMALL)
    observation = env.reset(_episode(_start(env), 0.0))
    assert observation.rgb.shape == (30, 40, 3) and observation.rgb.dtype == np.uint8
    assert observation.rgb[0, 0].tolist() == [10, 20, 30]  # alpha dropped
    assert observation.depth_m.shape == (30, 40) and observation.depth_m.dtype == np.float32
    row = observation.depth_m[0]
    raw = np.linspace(0.1, 8.0, 40, dtype=np.float32)
    inside = (raw >= 0.5) & (raw <= 5.0)
    np.testing.assert_array_equal(row[inside], raw[inside])  # metres, as habitat-sim gives them
    assert (row[~inside] == 0).all()  # outside 0.5-5.0 m: invalid
    assert observation.semantic_ids is not None and observation.semantic_ids.dtype == np.int32
    assert (observation.semantic_ids == 7).all() and observation.step == 0


@pytest.mark.parametrize(("depth", "expected"), [
    (np.array([[0.4, 0.5, 5.0, 5.1]], np.float32), [[0.0, 0.5, 5.0, 0.0]]),
    (np.array([[[np.nan], [np.inf], [2.0], [-1.0]]], np.float32), [[0.0, 0.0, 2.0, 0.0]]),  # (H, W, 1)
])  # fmt: skip
def test_sensed_depth(depth: np.ndarray, expected: list[list[float]]) -> None:
    np.testing.assert_array_equal(sensed_depth_m(depth, 0.5, 5.0), np.array(expected, np.float32))


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -120.0, 180.0])
def test_poses_cross_from_habitat_y_up_to_our_z_up_world(fake_habitat, scene, yaw_deg: float) -> None:
    env = HabitatEnv("house.glb", scene, SMALL)
    start = _start(env)
    yaw = math.radians(yaw_deg)
    observation = env.reset(_episode(start, yaw))
    agent = fake_habitat.instances[-1].agent
    np.testing.assert_allclose(agent.position, points_hab_from_world(np.array(start)), atol=1e-6)  # (x, z, -y)
    np.testing.assert_allclose(agent.position, [start[0], start[2], -start[1]], atol=1e-6)
    np.testing.assert_allclose(agent.rotation, quat_hab_from_yaw_world(yaw))
    np.testing.assert_allclose(observation.pose.xyz_world, start, atol=1e-6)
    assert math.cos(observation.pose.yaw_rad - yaw) == pytest.approx(1.0)
    np.testing.assert_allclose(observation.T_world_cam, T_world_cam_from_pose(np.array(start), yaw, 0.0, 0.88),
                               atol=1e-6)
    agent.wall_x = math.inf
    moved = env.step(Action.MOVE_FORWARD)  # 0.25 m along the world heading, height unchanged
    step = np.array(moved.pose.xyz_world) - np.array(start)
    np.testing.assert_allclose(step, [0.25 * math.cos(yaw), 0.25 * math.sin(yaw), 0.0], atol=1e-6)
    assert not moved.collided
    turned = env.step(Action.TURN_LEFT)
    assert math.cos(turned.pose.yaw_rad - yaw - math.radians(30.0)) == pytest.approx(1.0)  # counter-clockwise
    looked = env.step(Action.LOOK_UP)
    assert looked.pose.pitch_rad == pytest.approx(math.radians(30.0))
    forward = looked.T_world_cam[:3, 2]
    assert forward[2] == pytest.approx(math.sin(math.radians(30.0)))  # the optical axis tilts up (z)
    env.step(Action.LOOK_UP)
    assert env.step(Action.LOOK_UP).pose.pitch_rad == pytest.approx(math.radians(60.0))  # clamped
    assert env.state is not None and len(env.state.trajectory_xyz) == 6


def test_a_blocked_move_is_a_collision(fake_habitat, scene) -> None:
    env = HabitatEnv("house.glb", scene, SMALL)
    _, y, z = _start(env)
    env.reset(_episode((0.9, y, z), 0.0))  # facing world +x = hab +x, the wall at x_hab = 1
    observation = env.step(Action.MOVE_FORWARD)
    assert observation.collided and observation.pose.xyz_world[0] == pytest.approx(0.9)
    assert env.state is not None and env.state.collisions == 1
    assert not env.step(Action.TURN_LEFT).collided


@pytest.mark.parametrize(("quat", "pitch_deg"), [
    ([0.0, 0.0, 0.0, 1.0], 0.0), (list(_axis_quat((1.0, 0.0, 0.0), math.radians(30.0))), 30.0),
    (list(_axis_quat((1.0, 0.0, 0.0), math.radians(-60.0))), -60.0),
])  # fmt: skip
def test_pose_from_agent_state(quat: list[float], pitch_deg: float) -> None:
    pose = pose_world_from_agent_state([1.0, 2.0, 3.0], FakeQuat(0.0, 0.0, 0.0, 1.0), quat)
    assert pose.xyz_world == pytest.approx((1.0, -3.0, 2.0))  # hab (x, y, z) -> world (x, -z, y)
    assert pose.yaw_rad == pytest.approx(math.pi / 2)  # identity faces -z_hab = +y world
    assert pose.pitch_rad == pytest.approx(math.radians(pitch_deg))


# -- the config switch -----------------------------------------------------------------------


def test_run_config_selects_the_habitat_backend(fake_habitat, scene, tmp_path: Path, monkeypatch) -> None:
    from aerrnav.datasets.scene import save_scene

    path = save_scene(scene, tmp_path / "scenes")
    config = RunConfig(sim=SMALL, env={"backend": "habitat"})
    env = open_scene(path.name, path.parent, config)
    assert isinstance(env, HabitatEnv) and env.scene_path == path
    assert isinstance(open_scene(path.name, path.parent, RunConfig(sim=SMALL)), type(env.twin))  # embedded
    monkeypatch.setitem(sys.modules, "habitat_sim", None)
    with pytest.raises(HabitatSimMissingError):  # not a per-scene "scene_unreadable"
        open_scene(path.name, path.parent, config)


# -- the real thing ------------------------------------------------------------------------------


@pytest.mark.skipif(not HABITAT_INSTALLED, reason="habitat-sim not installed")
def test_real_habitat_episode(tmp_path: Path) -> None:  # pragma: no cover - needs habitat-sim and a GPU/EGL
    from aerrnav.datasets.hm3d_export import export_hm3d_scene
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.mesh_scene import load_scene

    house = generate_house(3, HouseConfig(n_floors=(1, 1), floor_area_m2=(40.0, 50.0)))
    glb = export_hm3d_scene(house, tmp_path).glb
    env = HabitatEnv(glb, load_scene(glb), SimConfig(width_px=160, height_px=120))
    x, y, z = (float(v) for v in env.navgraph.node_xyz[env.navgraph.n_nodes // 2])
    start = (x, y, z)
    try:
        observation = env.reset(_episode(start, 0.0))
        for action in (Action.TURN_LEFT, Action.MOVE_FORWARD, Action.LOOK_DOWN, Action.LOOK_UP, Action.STOP):
            observation = env.step(action)
        assert observation.rgb.shape == (120, 160, 3) and observation.depth_m.shape == (120, 160)
        assert observation.depth_m.dtype == np.float32 and (observation.depth_m > 0).any()
        assert env.episode_over and abs(observation.pose.xyz_world[2] - start[2]) < 0.3
    finally:
        env.close()
