"""Floors and geometric stairs on synthetic staircases, clutter and rendered views."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.datasets.env import Pose
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
from aerrnav.mapping3d.floors import FloorConfig, FloorRegistry, levels_from_surfaces
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.mapper import Mapper
from aerrnav.mapping3d.stairs import StairConfig, detect_stairs
from aerrnav.mapping3d.surfaces import SurfaceGrid

from tests.synthetic import STOREY_M, clutter_scene, staircase_scene, visible_up_facing_points


def _map_points(points: np.ndarray):
    centre = 0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0))
    surfaces = SurfaceGrid(GridFrame.centred(centre, 16.0, 0.1), -2.0, 8.0, 0.05)
    surfaces.add(points)
    registry = FloorRegistry(FloorConfig())
    levels = levels_from_surfaces(surfaces.area_m2, surfaces.z_sum_m, surfaces.z_points,
                                  surfaces.z_of_bin(np.arange(surfaces.n_z)), surfaces.z_bin_m, registry.config)
    registry.update(sorted(levels))
    return surfaces, registry


def _floor_id_at(registry: FloorRegistry, z_m: float) -> int:
    return min(registry.floors, key=lambda f: abs(f.z_m - z_m)).floor_id


@pytest.mark.parametrize("kind", ["straight", "L", "U"])
@pytest.mark.parametrize("riser_m", [0.15, 0.18, 0.2])
def test_staircases_found_with_floors_and_entries(kind: str, riser_m: float) -> None:
    scene = staircase_scene(kind, riser_m=riser_m, tread_m=0.28)
    surfaces, registry = _map_points(visible_up_facing_points(scene))
    truth = scene.stairs[0]
    found = detect_stairs(surfaces, registry.floors, StairConfig())
    assert len(found) == 1, [(s.lower_floor_id, s.upper_floor_id, s.n_treads) for s in found]
    stair = found[0]
    assert stair.lower_floor_id == _floor_id_at(registry, 0.0)
    assert stair.upper_floor_id == _floor_id_at(registry, STOREY_M)
    assert stair.bottom_entry_xyz_m is not None and stair.top_entry_xyz_m is not None
    assert np.linalg.norm(np.subtract(stair.bottom_entry_xyz_m, truth.bottom_entry_xyz)) < 0.3
    assert np.linalg.norm(np.subtract(stair.top_entry_xyz_m, truth.top_entry_xyz)) < 0.3
    assert stair.rise_m == pytest.approx(truth.riser_m, abs=0.02)
    assert stair.direction_from(stair.lower_floor_id) == "up"
    assert stair.direction_from(stair.upper_floor_id) == "down"


def test_two_slabs_give_two_floors() -> None:
    surfaces, registry = _map_points(visible_up_facing_points(staircase_scene(with_stairs=False)))
    levels = sorted(f.z_m for f in registry.floors)
    assert levels == pytest.approx([0.0, STOREY_M], abs=0.03)
    assert detect_stairs(surfaces, registry.floors) == []


@pytest.mark.parametrize("items", [("shelf",), ("step",), ("bed",), ("table",), ("sofa",), ("boxes",),
                                   ("shelf", "step", "bed", "table", "sofa", "boxes")])
@pytest.mark.parametrize("two_storeys", [False, True])
def test_no_false_stairs_from_furniture(items: tuple[str, ...], two_storeys: bool) -> None:
    surfaces, registry = _map_points(visible_up_facing_points(clutter_scene(items, two_storeys)))
    assert len(registry.floors) == (2 if two_storeys else 1)
    assert detect_stairs(surfaces, registry.floors) == []


def _views(sim: EmbeddedSim, xy: tuple[float, float], z: float, yaw: float, pitch_deg: float, n: int = 3):
    for k in range(n):
        pose = Pose((xy[0], xy[1], z), yaw + math.radians(15.0 * (k - n // 2)), math.radians(pitch_deg))
        yield sim.render_pose(pose)


def test_mapper_sees_stairs_from_below_and_from_above() -> None:
    scene = staircase_scene("straight", riser_m=0.175)
    truth = scene.stairs[0]
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    bottom, top = np.array(truth.bottom_entry_xyz), np.array(truth.top_entry_xyz)
    up_yaw = math.atan2(*(top[:2] - bottom[:2])[::-1])

    below = Mapper()
    for pitch_deg in (0.0, -30.0):  # at the foot of the stairs, level and looking down
        for obs in _views(sim, (bottom[0], bottom[1] - 0.3), 0.0, up_yaw, pitch_deg):
            below.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
    stairs = below.stairs_from(below.floor_id)
    assert len(stairs) == 1 and stairs[0].direction_from(below.floor_id) == "up"
    assert np.linalg.norm(np.subtract(stairs[0].bottom_entry_xyz_m, truth.bottom_entry_xyz)) < 0.3

    above = Mapper()  # on the upper floor at the head of the stairs, looking down the flight
    for obs in _views(sim, (top[0], top[1] + 0.3), STOREY_M, up_yaw + math.pi, -30.0):
        above.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
    stairs = above.stairs_from(above.floor_id)
    assert len(stairs) == 1 and stairs[0].direction_from(above.floor_id) == "down"
    assert np.linalg.norm(np.subtract(stairs[0].top_entry_xyz_m, truth.top_entry_xyz)) < 0.3


def _mapped_along_flight(from_top: bool, into_flight_m: float, pitch_deg: float):
    """A mapper fed three views from an entry of a straight flight, `into_flight_m` toward the
    other end and facing it; with the staircase truth."""
    scene = staircase_scene("straight", riser_m=0.175)
    truth = scene.stairs[0]
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    bottom, top = np.array(truth.bottom_entry_xyz), np.array(truth.top_entry_xyz)
    start, end = (top, bottom) if from_top else (bottom, top)
    heading = (end[:2] - start[:2]) / np.linalg.norm(end[:2] - start[:2])
    spot = start[:2] + into_flight_m * heading
    mapper = Mapper()
    for obs in _views(sim, (float(spot[0]), float(spot[1])), float(start[2]), math.atan2(heading[1], heading[0]), pitch_deg):
        mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
    return mapper, truth


def test_stairs_seen_level_from_their_foot_miss_the_first_tread() -> None:
    """Level camera at the first tread: the tread lies under the lowest ray (one riser more to
    the floor), the treads above are seen, the place of the missing one is unseen."""
    mapper, truth = _mapped_along_flight(False, 0.2, 0.0)
    lowest = mapper.surfaces.z_of_bin(np.flatnonzero(mapper.surfaces.counts.reshape(-1, mapper.surfaces.n_z).any(0)))
    assert not np.any((lowest > 0.1) & (lowest < 0.25)), "the first tread should be unseen from here"
    stairs = mapper.stairs_from(mapper.floor_id)
    assert len(stairs) == 1 and stairs[0].direction_from(mapper.floor_id) == "up"
    assert np.linalg.norm(np.subtract(stairs[0].bottom_entry_xyz_m, truth.bottom_entry_xyz)) < 0.35


def test_stairs_seen_from_past_their_head_miss_two_top_treads() -> None:
    """Tilted 30° down, 0.6 m past the top entry: the two top treads lie under the camera (three
    risers from the last seen tread to the floor); the flight is still found going down."""
    mapper, truth = _mapped_along_flight(True, 0.6, -30.0)
    stairs = mapper.stairs_from(mapper.floor_id)
    assert len(stairs) == 1 and stairs[0].direction_from(mapper.floor_id) == "down"
    assert STOREY_M - stairs[0].z_range_m[1] == pytest.approx(3 * truth.riser_m, abs=0.05)
    assert np.linalg.norm(np.subtract(stairs[0].top_entry_xyz_m, truth.top_entry_xyz)) < 0.35


def test_empty_nan_and_malformed_frames() -> None:
    from aerrnav.mapping3d.frame_check import FrameError

    mapper = Mapper()
    K = np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]])
    T = np.eye(4)
    update = mapper.step(np.zeros((120, 160), np.float32), K, T)
    assert not update.used and mapper.frames_skipped == 1
    update = mapper.step(np.full((120, 160), np.nan, np.float32), K, T)
    assert not update.used and mapper.nonfinite_pixels == 120 * 160
    depth = np.full((120, 160), 2.0, np.float32)
    depth[::7] = np.inf
    assert mapper.step(depth, K, T).used
    with pytest.raises(FrameError, match="depth_m"):
        mapper.step(np.zeros((120,), np.float32), K, T)
    with pytest.raises(FrameError, match="rgb"):
        mapper.step(depth, K, T, rgb=np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(FrameError, match="T_world_cam"):
        mapper.step(depth, K, np.full((4, 4), np.nan))


def test_the_back_projection_stride_can_follow_the_image_width() -> None:
    from aerrnav.mapping3d.mapper import Mapper, MapperConfig

    scaled = Mapper(MapperConfig(fuse_tsdf=False, stride_reference_width_px=320))
    assert [scaled.stride_px(w) for w in (160, 320, 640, 1280)] == [3, 3, 6, 12]
    assert Mapper(MapperConfig(fuse_tsdf=False)).stride_px(640) == 3


@pytest.mark.parametrize("kind", ["L", "U"])
def test_a_flight_split_at_its_landing_is_one_staircase(kind: str) -> None:
    """The landing's cells next to the upper flight unseen (under the camera on the landing): the two
    parts chain into one staircase with both entries."""
    scene = staircase_scene(kind, riser_m=0.18, tread_m=0.28)
    truth = scene.stairs[0]
    points = visible_up_facing_points(scene)
    above = points[(points[:, 2] > 0.05) & (points[:, 2] < STOREY_M - 0.05)]
    levels, counts = np.unique(np.round(above[:, 2] / truth.riser_m).astype(int), return_counts=True)
    landing = int(levels[np.argmax(counts)])  # the level with the largest area
    level = np.round(points[:, 2] / truth.riser_m).astype(int)
    next_tread = points[level == landing + 1][:, :2]
    near_next = np.hypot(*(points[:, None, :2] - next_tread[None, ::20]).transpose(2, 0, 1)).min(axis=1) < 0.4
    surfaces, registry = _map_points(points[~((level == landing) & near_next)])
    found = detect_stairs(surfaces, registry.floors, StairConfig())
    assert len(found) == 1, [(s.lower_floor_id, s.upper_floor_id, s.n_treads) for s in found]
    stair = found[0]
    assert stair.bottom_entry_xyz_m is not None and stair.top_entry_xyz_m is not None
    assert np.linalg.norm(np.subtract(stair.bottom_entry_xyz_m, truth.bottom_entry_xyz)) < 0.3
    assert np.linalg.norm(np.subtract(stair.top_entry_xyz_m, truth.top_entry_xyz)) < 0.3


@pytest.mark.parametrize("kind", ["L", "U"])
def test_a_landing_split_in_two_between_its_flights_is_one_staircase(kind: str) -> None:
    """A band across the landing unseen: each flight keeps a part of the landing at the same level, so
    neither part lies a riser above the other; they chain (`chain_split_landings`), and without that
    setting the flights stay apart."""
    scene = staircase_scene(kind, riser_m=0.18, tread_m=0.28)
    truth = scene.stairs[0]
    points = visible_up_facing_points(scene)
    above = points[(points[:, 2] > 0.05) & (points[:, 2] < STOREY_M - 0.05)]
    levels, counts = np.unique(np.round(above[:, 2] / truth.riser_m).astype(int), return_counts=True)
    landing = int(levels[np.argmax(counts)])
    level = np.round(points[:, 2] / truth.riser_m).astype(int)
    below, next_up = (points[level == k][:, :2].mean(axis=0) for k in (landing - 1, landing + 1))
    axis = (next_up - below) / np.linalg.norm(next_up - below)
    along = (points[:, :2] - below) @ axis / np.linalg.norm(next_up - below)
    band = (level == landing) & (along > 0.25) & (along < 0.75)
    surfaces, registry = _map_points(points[~band])
    found = detect_stairs(surfaces, registry.floors, StairConfig())
    assert len(found) == 1, [(s.lower_floor_id, s.upper_floor_id, s.n_treads) for s in found]
    assert _both_entries_right(found[0], truth)
    apart = detect_stairs(surfaces, registry.floors, StairConfig(chain_split_landings=False))
    assert not any(_both_entries_right(s, truth) for s in apart)


def _both_entries_right(stair, truth, tolerance_m: float = 0.3) -> bool:
    ends = ((stair.bottom_entry_xyz_m, truth.bottom_entry_xyz), (stair.top_entry_xyz_m, truth.top_entry_xyz))
    return all(seen is not None and np.linalg.norm(np.subtract(seen, true)) < tolerance_m for seen, true in ends)


def test_a_bed_top_seen_before_the_floor_around_it_is_no_floor() -> None:
    """The floor is seeded at the agent's feet with no area; the first frames' surface histogram
    holds only a 2.6 m² bed top 0.52 m up. That is no new floor; a level a storey up is."""
    registry = FloorRegistry(FloorConfig())
    registry.update([(0.0, 0.0)])
    assert registry.update([(0.52, 2.6)]) == []
    assert [f.z_m for f in registry.update([(0.01, 40.0), (STOREY_M, 30.0)])] == [STOREY_M]
    assert sorted(f.z_m for f in registry.floors) == pytest.approx([0.01, STOREY_M])


def test_a_few_cells_between_two_treads_do_not_break_the_flight() -> None:
    """A 0.3 m × 0.2 m patch 7 cm above the fourth tread, at its edge (a nosing seen at a grazing angle):
    `drop_minor_levels` leaves the patch's level out and the flight is found; without it the rises are
    irregular and nothing is."""
    scene = staircase_scene("straight", riser_m=0.18, tread_m=0.28)
    truth = scene.stairs[0]
    points = visible_up_facing_points(scene)
    level = np.round(points[:, 2] / truth.riser_m).astype(int)
    corner = points[level == 4][:, :2].min(axis=0)
    in_patch = ((level == 4) & (points[:, 0] < corner[0] + 0.3) & (points[:, 1] < corner[1] + 0.2))
    points[in_patch, 2] += 0.07
    surfaces, registry = _map_points(points)
    found = detect_stairs(surfaces, registry.floors, StairConfig())
    assert len(found) == 1 and _both_entries_right(found[0], truth)
    assert detect_stairs(surfaces, registry.floors, StairConfig(drop_minor_levels=False)) == []
