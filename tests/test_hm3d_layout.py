"""A generated 2-floor house exported in HM3D layout and run as a real scene: semantics, floors,
floor relations, scene lookup, the basis-texture fallback and a short AERR batch."""

from __future__ import annotations

import gzip
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from aerrnav.agent.batch import run_batch
from aerrnav.agent.config import RunConfig
from aerrnav.agent.scene_group import resolve_scene_path
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.floor_levels import (
    FloorLevelConfig,
    complete_scene_levels,
    floor_heights,
    with_floor_relation,
)
from aerrnav.datasets.glb import write_glb
from aerrnav.datasets.habitat_io import load_episode_set
from aerrnav.datasets.hm3d_export import Hm3dLayout, export_hm3d_layout, instance_color
from aerrnav.datasets.hm3d_semantics import ids_from_colors, project_category, transfer_triangle_ids
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.mesh_scene import load_scene
from aerrnav.datasets.scene import Scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

SEED = 3
SMALL = SimConfig(width_px=32, height_px=24)


@dataclass
class World:
    house: Scene
    generated: list[Episode]
    layout: Hm3dLayout
    loaded: Scene
    sim: EmbeddedSim
    episodes: list[Episode]  # as read back from the official-format file


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    house = generate_house(SEED, HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0)))
    generated = generate_episodes(EmbeddedSim(house, SMALL), EpisodeGenConfig(episodes_per_scene=8), SEED, "x.ply")
    layout = export_hm3d_layout(house, generated, tmp_path_factory.mktemp("data"))
    assert layout.episodes is not None
    episodes = load_episode_set(layout.episodes).episodes
    loaded = load_scene(resolve_scene_path(episodes[0].scene_id, layout.root))
    return World(house, generated, layout, loaded, EmbeddedSim(loaded, SMALL), episodes)


def test_files_follow_the_hm3d_layout(world: World) -> None:
    layout = world.layout
    assert layout.glb.parent == layout.root / "scene_datasets/hm3d/val/00000-house_00003"
    assert [p.name for p in (layout.glb, layout.semantic_glb, layout.semantic_txt)] == [
        "house_00003.glb", "house_00003.semantic.glb", "house_00003.semantic.txt"]  # fmt: skip
    assert layout.scene_id == "hm3d/val/00000-house_00003/house_00003.basis.glb"
    lines = layout.semantic_txt.read_text().splitlines()
    assert lines[0] == "HM3D Semantic Annotations" and len(lines) == len(world.house.instances) + 1
    tv = next(k for k, v in world.house.instances.items() if v.category == "tv_monitor")
    r, g, b = instance_color(tv)
    assert f'{tv},{r:02X}{g:02X}{b:02X},"tv",' in layout.semantic_txt.read_text()
    assert layout.episodes is not None
    with gzip.open(layout.episodes.parent / "content" / "house_00003.json.gz", "rt") as f:
        shard = json.load(f)
    assert set(shard) == {"goals_by_category", "episodes", "category_to_task_category_id",
                          "category_to_scene_annotation_category_id"}  # no goal floors
    assert all(set(e["info"]) == {"geodesic_distance", "euclidean_distance", "closest_goal_object_id"}
               for e in shard["episodes"])
    assert all(e.inter_floor is None and e.start_floor is None for e in world.episodes)


def test_semantics_come_from_the_semantic_glb(world: World) -> None:
    house, loaded = world.house, world.loaded
    assert loaded.triangles.shape == house.triangles.shape
    assert np.array_equal(loaded.triangle_instance_ids, house.triangle_instance_ids)
    assert np.array_equal(loaded.colors_per_triangle(), house.colors_per_triangle())
    assert {k: (v.category, v.room_id) for k, v in loaded.instances.items()} == {
        k: (v.category, v.room_id) for k, v in house.instances.items()}  # fmt: skip
    frame = world.sim.render_pose(world.sim.reset(world.episodes[0]).extras["true_pose"])
    seen = set(np.unique(frame.semantic_ids)) - {0}
    assert seen and seen <= set(house.instances)


@pytest.mark.parametrize(("raw", "category"), [
    ("tv", "tv_monitor"), ("TV", "tv_monitor"), ("potted plant", "plant"), ("couch", "sofa"), ("Chair", "chair"),
    ("chest of drawers", "chest_of_drawers"), ("door frame", "door_frame"), ("kitchen cabinet", "kitchen_cabinet"),
    ("tv, monitor", "tv_monitor"), ("stair", "stairs"),
])  # fmt: skip
def test_raw_names_map_onto_project_categories(raw: str, category: str) -> None:
    assert project_category(raw) == category


@pytest.mark.parametrize(("rgb", "expected"), [
    ((0x12, 0x34, 0x56), 7), ((0x13, 0x36, 0x55), 7), ((0x12, 0x34, 0x5A), 0), ((0, 0, 0), 0), ((255, 0, 0), 9),
])  # fmt: skip
def test_colours_become_instance_ids(rgb: tuple[int, int, int], expected: int) -> None:
    colors = np.array([rgb], np.uint8)
    assert ids_from_colors(colors, {"7": "123456", "9": "FF0000"}).tolist() == [expected]


def test_ids_transfer_to_a_differently_ordered_mesh(world: World) -> None:
    """Shuffled triangles with rotated corners match by corners; a split triangle goes to the closest."""
    house = world.house
    order = np.random.default_rng(0).permutation(len(house.triangles))
    semantic_triangles = np.roll(house.triangles[order], 1, axis=1)
    ids = transfer_triangle_ids(house.vertices_world, house.triangles, house.vertices_world,
                                semantic_triangles, house.triangle_instance_ids[order])
    assert np.array_equal(ids, house.triangle_instance_ids)
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 5], [6, 5, 5], [5, 6, 5]], float)
    split = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5], [6, 7, 8]])  # the big triangle in four, and another
    ids = transfer_triangle_ids(v, np.array([[0, 1, 2], [6, 7, 8]]), v, split, np.array([4, 4, 4, 4, 9], np.int32))
    assert ids.tolist() == [4, 9]


def test_textured_semantic_glb_and_basis_fallback(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """HM3D-style semantic textures (nearest texel) give ids; an undecodable basis texture gives geometry."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 1], [2, 0, 1], [2, 0, 0]], float)
    t = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]])
    uv = np.array([[0.25, 0.75]] * 4 + [[0.75, 0.25]] * 4)  # top-left texel, bottom-right texel
    image = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    png = cv2.imencode(".png", image[:, :, ::-1])[1].tobytes()
    write_glb(tmp_path / "q.glb", v, t, np.full((8, 3), 90, np.uint8))
    write_glb(tmp_path / "q.semantic.glb", v, t, uvs=uv, image=png)
    (tmp_path / "q.semantic.txt").write_text('HM3D Semantic Annotations\n1,FF0000,"floor",0\n2,FFFFFF,"rug",-1\n')
    scene = load_scene(tmp_path / "q.glb")
    assert scene.triangle_instance_ids.tolist() == [1, 1, 2, 2] and scene.instances[2].room_id is None
    write_glb(tmp_path / "b.basis.glb", v, t, uvs=uv, image=b"\0" * 64, image_mime="image/ktx2", basisu=True)
    with caplog.at_level(logging.WARNING, logger="aerrnav.datasets.mesh_scene"):
        basis = load_scene(tmp_path / "b.basis.glb")
    assert basis.triangles.shape == (4, 3) and (basis.vertex_colors == 128).all()
    assert "no texture could be decoded" in caplog.text


def test_scene_lookup_as_habitat(world: World, tmp_path: Path) -> None:
    root, scene_id, glb = world.layout.root, world.layout.scene_id, world.layout.glb
    for scenes_dir in (root, root / "scene_datasets", root / "scene_datasets" / "hm3d", glb.parent):
        assert resolve_scene_path(scene_id, scenes_dir) == glb
    assert resolve_scene_path("hm3d_v0.2/minival/00000-house_00003/house_00003.basis.glb", root / "scene_datasets") == glb
    (tmp_path / "X.basis.glb").write_bytes(b"")
    assert resolve_scene_path("a/X.basis.glb", tmp_path) == tmp_path / "X.basis.glb"
    (tmp_path / "X.glb").write_bytes(b"")
    assert resolve_scene_path("a/X.basis.glb", tmp_path) == tmp_path / "X.glb"
    with pytest.raises(FileNotFoundError, match=r"looked in .*scene_datasets"):
        resolve_scene_path("hm3d/val/00001-Y/Y.basis.glb", root)


def test_floors_come_from_the_walkable_surfaces(world: World) -> None:
    house, loaded = world.house, world.loaded
    assert len(loaded.floors) == len(house.floors) == 2  # the roof is no floor
    for mine, true in zip(loaded.floors, house.floors, strict=True):
        assert mine.index == true.index and abs(mine.z_m - true.z_m) < 0.02
    # An object stands on the floor of its lowest point; a railing from the ground floor up the stairs
    # to the upper landing is the generator's upper floor's: those spanning both storeys are left out.
    z = {k: house.vertices_world[house.triangles[house.triangle_instance_ids == k]][..., 2] for k in house.instances}
    upper = house.floors[1].z_m
    within = [k for k in house.instances if not (z[k].min() < upper - 0.1 and z[k].max() > upper + 0.1)]
    assert len(within) >= len(house.instances) - 2
    assert {k: loaded.instances[k].floor for k in within} == {k: house.instances[k].floor for k in within}
    true_rooms = {r.room_id: r.floor for r in house.rooms}
    regions = {v.room_id for v in house.instances.values() if v.room_id is not None}
    assert {r.room_id for r in loaded.rooms} == regions
    assert all(true_rooms[r.room_id] == r.floor for r in loaded.rooms)


def test_a_generated_house_keeps_its_levels() -> None:
    house = generate_house(SEED, HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0)))
    before = (list(house.floors), dict(house.instances), list(house.rooms))
    complete_scene_levels(house, None, None)  # never reached: the house has floors
    assert (house.floors, house.instances, house.rooms) == before


@pytest.mark.parametrize(("z", "expected"), [
    ([0.0] * 2000, [0.0]),
    ([0.0] * 2000 + [2.8] * 2000, [0.0, 2.8]),
    ([0.0] * 2000 + [2.8] * 2000 + [1.4] * 1500, [0.0, 2.8]),  # a landing within a storey
    ([0.0] * 2000 + [0.45] * 300, [0.0]),  # a bed top
    ([0.0] * 500 + [3.0] * 2000, [3.0]),  # under 2.5 m² of the lower level
    ([], []),
])  # fmt: skip
def test_floor_heights(z: list[float], expected: list[float]) -> None:
    levels = floor_heights(np.array(z), 0.05**2, FloorLevelConfig())
    assert [round(h, 3) for h, _ in levels] == expected


def test_loaded_episodes_get_the_generated_floor_relation(world: World) -> None:
    relations = [with_floor_relation(e, world.loaded, world.sim.navgraph) for e in world.episodes]
    got = [(e.start_floor, e.goal_floor, e.inter_floor) for e in relations]
    assert got == [(e.start_floor, e.goal_floor, e.inter_floor) for e in world.generated]
    assert {e.inter_floor for e in relations} == {True, False}


def test_batch_on_the_hm3d_layout(world: World, tmp_path: Path) -> None:
    """The AERR agent finds an intra-floor target; the oracle climbs for an inter-floor one."""
    by_id = {e.episode_id: e for e in world.generated}
    intra = min((e for e in world.episodes if not by_id[e.episode_id].inter_floor), key=lambda e: e.geodesic_distance_m)
    inter = min((e for e in world.episodes if by_id[e.episode_id].inter_floor), key=lambda e: e.geodesic_distance_m)
    config = RunConfig(agent="aerr", sim=SimConfig(width_px=160, height_px=120))
    summary = run_batch([intra], world.layout.root, tmp_path / "aerr", config, show_progress=False)
    assert summary["sr"] == 1.0 and summary["intra_floor_episodes"] == 1 and summary["unknown_floor_episodes"] == 0
    oracle = RunConfig(agent="oracle", sim=SMALL)
    summary = run_batch([inter, intra], world.layout.root, tmp_path / "oracle", oracle, show_progress=False)
    assert (summary["inter_floor_episodes"], summary["intra_floor_episodes"], summary["sr"]) == (1, 1, 1.0)
    rows = [json.loads(line) for line in (tmp_path / "oracle" / "episodes.jsonl").read_text().splitlines()]
    assert {r["episode_id"]: r["floors_visited"] for r in rows} == {inter.episode_id: 2, intra.episode_id: 1}
