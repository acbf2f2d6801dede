"""The survey on scenes without a room list (and without a staircase list): coverage targets on
every floor and the staircases of the walkable graph, on a generated house stripped of its lists and
on the same house exported in HM3D layout; the recording and `aerr-nav record` on such a mesh."""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from aerrnav.agent.cli import app
from aerrnav.datasets.hm3d_export import export_hm3d_scene
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.mesh_scene import load_scene
from aerrnav.datasets.navgraph import build_navgraph
from aerrnav.datasets.scene import Scene
from aerrnav.datasets.simulator import SimConfig
from aerrnav.datasets.survey import SurveyConfig, start_survey
from aerrnav.datasets.survey_coverage import coverage_nodes, staircases_from_navgraph
from scipy import sparse
from scipy.sparse import csgraph
from typer.testing import CliRunner

SEED = 3
SMALL_TWO_FLOORS = HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0))
FRAMES = SimConfig(width_px=160, height_px=120)
ENTRY_REACHED_M = 0.5  # the walk passes this close to each end of a true staircase


# -- coverage on a synthetic grid ----------------------------------------------------------


def _grid_graph(mask: np.ndarray, cell_m: float = 0.1) -> tuple[sparse.csr_matrix, np.ndarray]:
    """4-connected graph of the True cells of `mask`, edge length `cell_m`; node positions (m)."""
    ids = -np.ones(mask.shape, int)
    ids[mask] = np.arange(int(mask.sum()))
    rows, cols = [], []
    for di, dj in ((1, 0), (0, 1)):
        a = mask[: mask.shape[0] - di, : mask.shape[1] - dj] & mask[di:, dj:]
        rows.append(ids[: mask.shape[0] - di, : mask.shape[1] - dj][a])
        cols.append(ids[di:, dj:][a])
    r, c = np.concatenate(rows), np.concatenate(cols)
    n = int(mask.sum())
    graph = sparse.csr_matrix((np.full(len(r) * 2, cell_m), (np.r_[r, c], np.r_[c, r])), shape=(n, n))
    return graph, np.argwhere(mask) * cell_m


def _two_rooms_and_an_island() -> np.ndarray:
    """Two 3 x 3 m rooms joined by a 0.5 m door in a 0.2 m wall, and a separate 0.5 m square."""
    mask = np.zeros((32, 80), bool)
    mask[:30, :30] = mask[:30, 32:62] = True
    mask[12:17, 30:32] = True  # the door
    mask[:5, 70:75] = True  # an island no path reaches
    return mask


@pytest.mark.parametrize("radius_m", [1.0, 2.0, 4.0])
def test_coverage_nodes_put_every_cell_within_the_radius(radius_m: float) -> None:
    graph, xy = _grid_graph(_two_rooms_and_an_island())
    clearance = np.ones(len(xy))
    chosen = coverage_nodes(graph, xy, clearance, radius_m)
    distance = csgraph.dijkstra(graph, directed=False, indices=chosen, min_only=True)
    assert distance.max() <= radius_m + 1e-9
    assert chosen == coverage_nodes(graph, xy, clearance, radius_m)  # deterministic
    island = xy[:, 1] >= 7.0
    assert island[chosen].sum() == 1
    rooms = {"left": xy[:, 1] < 3.0, "right": (xy[:, 1] >= 3.2) & (xy[:, 1] < 6.2)}
    assert all(mask[chosen].any() for mask in rooms.values())


def test_coverage_nodes_move_off_the_walls() -> None:
    """One room, one viewpoint: k-means moves the cover's corner seed to the middle."""
    graph, xy = _grid_graph(np.ones((30, 30), bool))
    (only,) = coverage_nodes(graph, xy, np.ones(len(xy)), 6.0)
    assert np.linalg.norm(xy[only] - xy.mean(axis=0)) < 0.2
    (corner,) = coverage_nodes(graph, xy, np.ones(len(xy)), 6.0, refine_iterations=0)
    assert np.linalg.norm(xy[corner] - xy.mean(axis=0)) > 1.5


@pytest.mark.parametrize(("radius_m", "n_xy", "message"), [(0.0, 900, "radius_m"), (1.0, 10, "positions")])
def test_coverage_nodes_reject_bad_input(radius_m: float, n_xy: int, message: str) -> None:
    graph, xy = _grid_graph(np.ones((30, 30), bool))
    with pytest.raises(ValueError, match=message):
        coverage_nodes(graph, xy[:n_xy], np.ones(n_xy), radius_m)


# -- a 2-floor house without its lists --------------------------------------------------------


@pytest.fixture(scope="module")
def house() -> Scene:
    return generate_house(SEED, SMALL_TWO_FLOORS)


@pytest.fixture(scope="module")
def hm3d_glb(house: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_hm3d_scene(house, tmp_path_factory.mktemp("hm3d")).glb


def _stripped(house: Scene, rooms: bool, stairs: bool) -> Scene:
    """A fresh copy of the house without its room list and/or its staircase list."""
    scene = generate_house(SEED, SMALL_TWO_FLOORS)
    assert len(scene.rooms) == len(house.rooms)
    return dataclasses.replace(scene, rooms=scene.rooms if rooms else [], stairs=scene.stairs if stairs else [])


def _without_regions(path: Path) -> Scene:
    """The HM3D-layout scene with its instances' region ids dropped: no rooms can be made."""
    scene = load_scene(path)
    scene.instances = {k: dataclasses.replace(v, room_id=None) for k, v in scene.instances.items()}
    return scene


def _scene(case: str, house: Scene, hm3d_glb: Path) -> Scene:
    return {
        "house_no_rooms": lambda: _stripped(house, rooms=False, stairs=True),
        "house_no_rooms_no_stairs": lambda: _stripped(house, rooms=False, stairs=False),
        "hm3d_regions_as_rooms": lambda: load_scene(hm3d_glb),
        "hm3d_no_regions": lambda: _without_regions(hm3d_glb),
    }[case]()


def test_staircase_of_the_walkable_graph_is_the_house_staircase(house: Scene) -> None:
    graph = build_navgraph(house)
    (true_stair,) = house.stairs
    everywhere = np.ones(graph.n_nodes, bool)
    (found,) = staircases_from_navgraph(graph, house.floors, everywhere, band_m=0.1, entry_offset_m=0.5)
    assert found.floors == (0, 1) and found.n_cells > 100
    bottom, top = graph.node_xyz[found.bottom_node], graph.node_xyz[found.top_node]
    assert bottom[2] == pytest.approx(house.floors[0].z_m, abs=0.05)
    assert top[2] == pytest.approx(house.floors[1].z_m, abs=0.05)
    assert np.linalg.norm(bottom - true_stair.bottom_entry_xyz) < 0.8
    assert np.linalg.norm(top - true_stair.top_entry_xyz) < 0.8
    assert graph.component[found.bottom_node] == graph.component[found.top_node]
    one_floor = [house.floors[0]]
    assert staircases_from_navgraph(graph, one_floor, everywhere, band_m=0.1, entry_offset_m=0.5) == []


@pytest.mark.parametrize("case", ["house_no_rooms", "house_no_rooms_no_stairs", "hm3d_regions_as_rooms",
                                  "hm3d_no_regions"])
def test_survey_without_a_room_list_walks_every_floor_and_both_stair_ends(case: str, house: Scene,
                                                                          hm3d_glb: Path) -> None:
    scene = _scene(case, house, hm3d_glb)
    session = start_survey(scene, SimConfig(width_px=16, height_px=12), SurveyConfig(seed=0, max_steps=1500))
    session.sim.render_images = False  # the walker reads the true pose only; frames are tested below
    trajectory = np.array([o.extras["true_pose"].xyz_world for o in session.observations()])
    route, state = session.route, session.agent.state
    assert state.skipped == [] and state.reached == list(range(len(route)))
    floors = [house.floor_of_height(float(z)) for z in trajectory[:, 2]]
    assert [floors[0]] + [b for a, b in itertools.pairwise(floors) if b != a] == [0, 1, 0]
    (stair,) = house.stairs
    for entry in (stair.bottom_entry_xyz, stair.top_entry_xyz):
        assert np.linalg.norm(trajectory - np.array(entry), axis=1).min() < ENTRY_REACHED_M, entry
    stair_targets = [(t.kind, t.floor) for t in route if t.kind.startswith("stair")]
    assert stair_targets == [("stair_bottom", 0), ("stair_top", 1), ("stair_top", 1), ("stair_bottom", 0)]
    spots = {t.kind for t in route} - {"stair_bottom", "stair_top"}
    assert spots == ({"room"} if case == "hm3d_regions_as_rooms" else {"area"})
    assert {t.floor for t in route if t.kind in spots} == {0, 1}
    assert session.sim.state.collisions <= 5


def test_a_house_with_its_rooms_keeps_the_room_survey(house: Scene) -> None:
    session = start_survey(generate_house(SEED, SMALL_TWO_FLOORS), FRAMES, SurveyConfig(seed=0, max_steps=5))
    assert {t.kind for t in session.route} == {"room", "stair_bottom", "stair_top"}
    assert {t.room_id for t in session.route if t.kind == "room"} <= {r.room_id for r in house.rooms}


def test_record_sequence_of_a_mesh_without_rooms(hm3d_glb: Path, tmp_path: Path) -> None:
    from aerrnav.agent.record import ROUTE_FILE, record_sequence
    from aerrnav.datasets.sequences import RgbdSequence

    out = tmp_path / "survey"
    summary = record_sequence(_without_regions(hm3d_glb), out, FRAMES, SurveyConfig(max_steps=30), seed=0)
    assert summary.frames == 31
    sequence = RgbdSequence.open(out)
    assert len(sequence) == 31
    route = json.loads((out / ROUTE_FILE).read_text())
    kinds = [t["kind"] for t in route["targets"]]
    assert "area" in kinds and kinds.count("stair_bottom") == 2 and kinds.count("stair_top") == 2


def test_cli_record_on_a_bare_mesh(hm3d_glb: Path, tmp_path: Path) -> None:
    """A mesh with nothing beside it (no semantics, no regions, no rooms, no staircases)."""
    bare = tmp_path / "bare" / "house.glb"
    bare.parent.mkdir()
    shutil.copy(hm3d_glb, bare)
    out = tmp_path / "seq"
    result = CliRunner().invoke(app, ["record", "--scene", str(bare), "--out", str(out), "--steps", "25",
                                      "--width", "160", "--height", "120"])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output and "error" not in result.output
    assert "26 frames" in result.output
    assert (out / "rgb.txt").is_file()


def test_cli_record_and_map_of_a_bare_mesh_give_both_floors_and_the_whole_staircase(
        house: Scene, hm3d_glb: Path, tmp_path: Path) -> None:
    """Issue 18's acceptance on the tiny scene: `record` + `map` on a mesh without any lists (about 30 s)."""
    bare = tmp_path / "bare" / "house.glb"
    bare.parent.mkdir()
    shutil.copy(hm3d_glb, bare)
    runner, seq, out = CliRunner(), tmp_path / "seq", tmp_path / "map"
    result = runner.invoke(app, ["record", "--scene", str(bare), "--out", str(seq), "--steps", "1500",
                                 "--width", "160", "--height", "120"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["map", str(seq), "--out", str(out)])
    assert result.exit_code == 0, result.output
    floors = json.loads((out / "floors.json").read_text())
    assert [round(f["z_m"], 1) for f in floors] == [round(f.z_m, 1) for f in house.floors]
    (mapped,) = json.loads((out / "stairs.json").read_text())
    (true_stair,) = house.stairs
    assert (mapped["lower_floor_id"], mapped["upper_floor_id"]) == (0, 1)
    assert np.linalg.norm(np.subtract(mapped["bottom_entry_xyz_m"], true_stair.bottom_entry_xyz)) < 0.5
    assert np.linalg.norm(np.subtract(mapped["top_entry_xyz_m"], true_stair.top_entry_xyz)) < 0.5
    assert mapped["n_treads"] >= true_stair.n_risers - 2
