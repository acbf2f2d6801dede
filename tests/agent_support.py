"""Helpers for the agent's tests: a small 2-floor house, a warmed agent, a step context, fixtures."""

from __future__ import annotations

import numpy as np
from aerrnav.agent.aerr import AerrAgent
from aerrnav.agent.factory import make_aerr_agent
from aerrnav.agent.step_context import StepContext
from aerrnav.agent.targets import TargetCandidate
from aerrnav.datasets.env import Observation
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers, LayerConfig, hfov_rad_from_K
from aerrnav.mapping3d.stairs import StairDetection


def small_world():
    """A 2-floor house, its simulator (160×120) and an episode starting in a big ground-floor room."""
    scene = generate_house(1, HouseConfig(n_floors=(2, 2)))
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120))
    room = max((r for r in scene.rooms if r.floor == 0), key=lambda r: len(r.polygon_xy))
    centre = np.mean(np.array(room.polygon_xy), axis=0)
    graph = sim.navgraph
    on_floor = np.flatnonzero(np.abs(graph.node_xyz[:, 2] - scene.floors[0].z_m) < 0.05)
    start = graph.node_xyz[on_floor[np.argmin(np.linalg.norm(graph.node_xyz[on_floor, :2] - centre, axis=1))]]
    episode = Episode("t0", scene.name, tuple(float(v) for v in start), 0.0, "piano", (), 10.0, 10.0)
    return scene, sim, episode


def warmed_agent(world, preset: str = "aerr", steps: int = 0) -> tuple[AerrAgent, Observation]:
    """A strict agent that has looked around until its floor is seen, then acted `steps` more steps."""
    scene, sim, episode = world
    agent = make_aerr_agent(scene, preset, strict=True)
    assert isinstance(agent, AerrAgent)
    agent.reset(episode)
    observation = sim.reset(episode)
    while agent.parts.mapper.floor_id is None and agent.step < 12:
        observation = sim.step(agent.act(observation))
    for _ in range(steps):
        observation = sim.step(agent.act(observation))
    return agent, observation


def context(agent: AerrAgent, observation: Observation) -> StepContext:
    """The step context after mapping one more frame (what a mode sees)."""
    update = agent.parts.mapper.step(observation.depth_m, observation.K, observation.T_world_cam, observation.rgb)
    floor_map = agent.parts.mapper.map
    layers = floor_map[update.floor_id] if floor_map is not None and update.floor_id is not None else None
    return StepContext(observation, agent.step, agent.target, update.floor_id, np.array(observation.pose.xyz_world[:2]),
                       observation.pose.yaw_rad, layers, hfov_rad_from_K(observation.K, observation.depth_m.shape[1]))


def synthetic_context(observation: Observation, layers: FloorLayers, xy, yaw: float = 0.0, step: int = 50,
                      target: str = "piano") -> StepContext:
    """A step context on hand-made layers, at `xy` (m) facing `yaw` (rad)."""
    return StepContext(observation, step, target, layers.floor_id, np.array(xy, float), yaw, layers, 1.4)


def empty_layers(shape: tuple[int, int] = (200, 200), origin=(0.0, 0.0)) -> FloorLayers:
    """Floor 0's layers at 5 cm cells, nothing seen yet."""
    return FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame(origin, 0.05, shape), config=LayerConfig(),
                       door_config=DoorConfig())


def stair_at(xy, lower: int | None, upper: int | None) -> StairDetection:
    """A 1 m × 1 m staircase with its bottom entry at `xy` (m) joining floors `lower` and `upper`."""
    x, y = float(xy[0]), float(xy[1])
    return StairDetection(lower, upper, np.array([[x, y], [x + 1, y], [x + 1, y + 1], [x, y + 1]]), np.zeros((0, 2), int),
                          (x, y, 0.0), (x + 0.1, y, 3.0), 0.0, 0.0, 0.17, 0.28, 10, (0.17, 2.8), 0.9,
                          np.array([[x + 0.05, y, 0.17]]))


def confirmed_target(agent: AerrAgent, xy, distance_m: float, floor_id: int | None) -> TargetCandidate:
    """A confirmed piano `distance_m` east of `xy`."""
    candidate = TargetCandidate(0, "piano", np.array([[xy[0] + distance_m, xy[1], 0.5]]), floor_id, {1, 2}, 0.9)
    agent.parts.targets.candidates.append(candidate)
    return candidate


def put_sighting(agent: AerrAgent, floor_id: int, xy: tuple[float, float], direction: int, top_m: float) -> float:
    """This floor's only stair sighting: a cell at `xy` (10 points from 2 detections, highest `top_m`); returns
    the cell size."""
    sightings = agent.parts.sightings
    cell = sightings.config.cell_m
    sightings.cells[floor_id] = {(int(xy[0] // cell), int(xy[1] // cell), direction): [10, top_m, 2]}
    return cell
