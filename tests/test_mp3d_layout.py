"""A tiny two-level scene in Habitat's MP3D layout (`X.glb`, `X.house`, `X_semantic.ply`), written
here: levels -> floors, regions -> rooms, portals -> doors, objects -> instances, per-face object ids
-> triangle ids,
and clear errors for truncated or malformed files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from aerrnav.datasets.glb import write_glb
from aerrnav.datasets.mesh_scene import load_scene, resolve_up_axis
from aerrnav.datasets.mp3d_house import HousePortal, read_house, read_semantic_ply, region_room_type
from aerrnav.datasets.mp3d_portals import portal_door
from aerrnav.datasets.scene import Door, Floor, Room, SceneFileError

SCAN = "tinyScan01"
UPPER_Z = 3.0

# Level 0 is the upper storey on purpose: floors are numbered from the lowest.
HOUSE_LINES = [
    "ASCII 1.1",
    f"H {SCAN} house 0 1 4 1 0 6 5 4 3 2  0 0 0 0 0  0 0 0 8 5 5.8  0 0 0 0 0",
    "L 0 2 -  4 2.5 3  0 0 3 8 5 5.8  0 0 0 0 0",
    "L 1 2 -  4 2.5 0  0 0 0 8 5 2.8  0 0 0 0 0",
    "R 0 1 0 0 k  2 2.5 0  0 0 0 4 5 2.8  2.8  0 0 0 0",
    "R 1 1 0 0 l  6 2.5 0  4 0 0 8 5 2.8  2.8  0 0 0 0",
    "R 2 0 0 0 b  4 2.5 3  0 0 3 6 5 5.8  2.6  0 0 0 0",
    "R 3 0 0 0 Z  7 2.5 3  6 0 3 8 5 5.8  2.6  0 0 0 0",
    "P 0 0 1 door  4 0 0 4 1 2  0 0 0 0",  # kitchen -> living room: a 1 m door in the wall x = 4
    "P 1 2 3 -  6 2 3 6 3 5  0 0 0 0",  # to the junk region: no door
    "P 2 1 0 -  4 4 0 4 4.2 2  0 0 0 0",  # 0.2 m wide: no opening
    "S 0 2 0 floor  3 2.5 3  0 0 1  0 0 3 6 5 3  0 0 0 0 0",
    # The bedroom's outline, clockwise: read back counter-clockwise.
    "V 0 0 -  0 0 3  0 0 1  0 0 0",
    "V 1 0 -  0 5 3  0 0 1  0 0 0",
    "V 2 0 -  6 5 3  0 0 1  0 0 0",
    "V 3 0 -  6 0 3  0 0 1  0 0 0",
    "P a1b2c3 0 2 0  3 2.5 4.5  0 0 0 0 0",  # a panorama: also a P record, after the portals
    "C 0 5 dining#chair 3 chair 0 0 0 0 0",
    "C 1 7 tv 22 tv_monitor 0 0 0 0 0",
    "C 2 9 bed 11 bed 0 0 0 0 0",
    "C 3 11 dresser 13 chest_of_drawers 0 0 0 0 0",
    "C 4 1 wall 1 wall 0 0 0 0 0",
    "O 0 0 0  1 1 0.45  1 0 0  0 1 0  0.25 0.25 0.45  0 0 0 0 0 0 0 0",
    "O 1 1 1  7 4 1.2  1 0 0  0 0 1  0.6 0.3 0.05  0 0 0 0 0 0 0 0",
    "O 2 2 2  2 2 3.3  1 0 0  0 1 0  1.0 1.1 0.3  0 0 0 0 0 0 0 0",
    "O 3 3 3  7 1 3.5  1 0 0  0 1 0  0.4 0.3 0.5  0 0 0 0 0 0 0 0",
    "O 4 -1 4  0 2.5 1.4  0 1 0  0 0 1  2.5 1.4 0.05  0 0 0 0 0 0 0 0",
    "O 5 1 -1  5 1 0.2  1 0 0  0 1 0  0.1 0.1 0.2  0 0 0 0 0 0 0 0",
    "E 0 0 7 0.5  1 1 0.45  0.8 0.8 0 1.2 1.2 0.9  0 0 0 0 0",
]


def _quad(x0: float, y0: float, x1: float, y1: float, z: float) -> np.ndarray:
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)


# (quad corners, MP3D object id of its two faces; -1 = none)
QUADS = [
    (_quad(0, 0, 8, 5, 0.0), -1), (_quad(0, 0, 8, 5, UPPER_Z), -1), (_quad(0.75, 0.75, 1.25, 1.25, 0.9), 0),
    (_quad(6.4, 3.7, 7.6, 4.3, 1.2), 1), (_quad(1, 0.9, 3, 3.1, 3.6), 2), (_quad(6.6, 0.7, 7.4, 1.3, 4.0), 3),
]  # fmt: skip


def mesh_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (N,3) z up, triangles (M,3), MP3D object id of each face (M,))."""
    vertices = np.concatenate([q for q, _ in QUADS])
    triangles = np.concatenate([np.array([[0, 1, 2], [0, 2, 3]]) + 4 * k for k in range(len(QUADS))])
    object_ids = np.repeat([o for _, o in QUADS], 2)
    return vertices, triangles.astype(np.int32), object_ids.astype(np.int32)


def write_semantic_ply(path: Path, vertices: np.ndarray, triangles: np.ndarray, object_ids: np.ndarray,
                       fmt: str = "binary_little_endian", face_ids: bool = True, corners: int = 3) -> Path:
    """A PLY as Habitat's `_semantic.ply`: float xyz, uchar rgb; faces with an int `object_id`."""
    endian = ">" if fmt == "binary_big_endian" else "<"
    header = ["ply", f"format {fmt} 1.0", "comment written by test_mp3d_layout", f"element vertex {len(vertices)}",
              "property float x", "property float y", "property float z", "property uchar red",
              "property uchar green", "property uchar blue", f"element face {len(triangles)}",
              "property list uchar int vertex_indices", *(["property int object_id"] if face_ids else []),
              "end_header"]  # fmt: skip
    tri = np.column_stack([triangles, triangles[:, :1]])[:, :corners]
    if fmt == "ascii":
        rows = [f"{x} {y} {z} 200 200 200" for x, y, z in vertices]
        for t, o in zip(tri, object_ids, strict=True):
            rows.append(" ".join(map(str, [corners, *t, *([o] if face_ids else [])])))
        path.write_text("\n".join(header + rows) + "\n")
        return path
    vdt = np.dtype([("xyz", endian + "f4", (3,)), ("rgb", "u1", (3,))])
    v = np.zeros(len(vertices), vdt)
    v["xyz"], v["rgb"] = vertices, 200
    fields = [("n", "u1"), ("idx", endian + "i4", (corners,))]
    fields += [("object_id", endian + "i4")] if face_ids else []
    f = np.zeros(len(triangles), np.dtype(fields))
    f["n"], f["idx"] = corners, tri
    if face_ids:
        f["object_id"] = object_ids
    path.write_bytes(("\n".join(header) + "\n").encode() + v.tobytes() + f.tobytes())
    return path


@pytest.fixture
def scan(tmp_path: Path) -> Path:
    """The scan folder; the semantic mesh holds the faces shuffled, corners rotated."""
    folder = tmp_path / "mp3d" / SCAN
    folder.mkdir(parents=True)
    vertices, triangles, object_ids = mesh_arrays()
    write_glb(folder / f"{SCAN}.glb", vertices, triangles, np.full((len(vertices), 3), 180, np.uint8))
    (folder / f"{SCAN}.house").write_text("\n".join(HOUSE_LINES) + "\n")
    order = np.random.default_rng(0).permutation(len(triangles))
    write_semantic_ply(folder / f"{SCAN}_semantic.ply", vertices, np.roll(triangles[order], 1, axis=1),
                       object_ids[order])
    return folder


def test_glb_beside_a_house_is_z_up(scan: Path) -> None:
    glb = scan / f"{SCAN}.glb"
    assert resolve_up_axis(glb) == "z"
    scene = load_scene(glb)
    assert np.allclose(scene.vertices_world, mesh_arrays()[0], atol=1e-6)
    assert scene.metadata["up_axis"] == "z" and scene.metadata["house"] == f"{SCAN}.house"
    (scan / f"{SCAN}.house").unlink()
    assert resolve_up_axis(glb) == "y"


def test_levels_become_floors_from_the_lowest(scan: Path) -> None:
    scene = load_scene(scan / f"{SCAN}.glb")
    assert scene.floors == [Floor(0, 0.0, UPPER_Z), Floor(1, UPPER_Z, 2.6)]


def test_regions_become_rooms_with_types_and_floors(scan: Path) -> None:
    rooms = {r.room_id: r for r in load_scene(scan / f"{SCAN}.glb").rooms}
    assert sorted(rooms) == [0, 1, 2]  # region 3 is junk
    assert [(rooms[k].room_type, rooms[k].floor) for k in (0, 1, 2)] == [
        ("kitchen", 0), ("living_room", 0), ("bedroom", 1)]  # fmt: skip
    assert rooms[0].polygon_xy == ((0.0, 0.0), (4.0, 0.0), (4.0, 5.0), (0.0, 5.0))  # its box
    assert rooms[2].polygon_xy == ((6.0, 0.0), (6.0, 5.0), (0.0, 5.0), (0.0, 0.0))  # its surface, counter-clockwise


def test_objects_become_instances_with_objectnav_categories(scan: Path) -> None:
    scene = load_scene(scan / f"{SCAN}.glb")
    got = {k: (v.category, v.floor, v.room_id, v.name) for k, v in scene.instances.items()}
    assert got == {
        1: ("chair", 0, 0, "dining_chair_0"), 2: ("tv_monitor", 0, 1, "tv_1"), 3: ("bed", 1, 2, "bed_2"),
        4: ("chest_of_drawers", 1, None, "dresser_3"), 5: ("wall", 0, None, "wall_4"), 6: ("void", 0, 1, "void_5"),
    }  # fmt: skip
    assert scene.instances_of("tv_monitor") == [2]


def test_portals_between_two_rooms_become_doors(scan: Path) -> None:
    (door,) = load_scene(scan / f"{SCAN}.glb").doors  # the junk region's and the 0.2 m one are left out
    assert door == Door(0, (4.0, 0.5), 1.0, 2.0, 0.0, (0, 1))  # normal from the kitchen to the living room


@pytest.mark.parametrize(("lo", "hi", "normal_yaw_rad"), [
    ((4, 0, 0), (4, 1, 2), 0.0), ((0, 2, 0), (1, 2, 2), math.pi / 2),
])  # fmt: skip
def test_a_portal_door_faces_from_its_first_room_to_its_second(lo: tuple, hi: tuple, normal_yaw_rad: float) -> None:
    west = Room(0, 0, "kitchen", ((0, 0), (4, 0), (4, 2), (0, 2)))
    east = Room(1, 0, "hallway", ((4, 0), (8, 0), (8, 2), (4, 2)) if lo[0] == 4 else ((0, 2), (4, 2), (4, 4), (0, 4)))
    portal = HousePortal(0, 0, 1, "door", lo, hi)
    forth, back = portal_door(portal, west, east), portal_door(portal, east, west)
    assert forth is not None and back is not None
    assert forth.normal_yaw_rad == pytest.approx(normal_yaw_rad)
    assert math.cos(back.normal_yaw_rad - normal_yaw_rad) == pytest.approx(-1.0)  # the other way


def test_faces_object_ids_become_triangle_ids(scan: Path) -> None:
    scene = load_scene(scan / f"{SCAN}.glb")
    object_ids = mesh_arrays()[2]
    assert scene.triangle_instance_ids.tolist() == np.where(object_ids >= 0, object_ids + 1, 0).tolist()
    assert scene.metadata["semantic_mesh"] == f"{SCAN}_semantic.ply"


def test_without_a_semantic_ply_triangles_stay_unlabelled(scan: Path) -> None:
    (scan / f"{SCAN}_semantic.ply").unlink()
    scene = load_scene(scan / f"{SCAN}.glb")
    assert not scene.triangle_instance_ids.any() and len(scene.instances) == 6 and len(scene.floors) == 2


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_semantic_ply_reads_in_every_format(tmp_path: Path, fmt: str) -> None:
    vertices, triangles, object_ids = mesh_arrays()
    v, t, o = read_semantic_ply(write_semantic_ply(tmp_path / "s.ply", vertices, triangles, object_ids, fmt))
    assert np.allclose(v, vertices) and np.array_equal(t, triangles) and np.array_equal(o, object_ids)


@pytest.mark.parametrize(("code", "room_type"), [
    ("a", "bathroom"), ("t", "bathroom"), ("b", "bedroom"), ("k", "kitchen"), ("l", "living_room"),
    ("f", "living_room"), ("d", "dining_room"), ("h", "hallway"), ("j", "laundry"), ("o", "office"),
    ("w", "gym"), ("s", "stairs"), ("-", "unknown"), ("?", "unknown"),
])  # fmt: skip
def test_region_codes_become_room_types(code: str, room_type: str) -> None:
    assert region_room_type(code) == room_type


def _replace(line_start: str, new: str | None) -> list[str]:
    out = []
    for line in HOUSE_LINES:
        if line.startswith(line_start):
            if new is not None:
                out.append(new)
        else:
            out.append(line)
    return out


@pytest.mark.parametrize(("lines", "message"), [
    (["ASCII 1.0", *HOUSE_LINES[1:]], "line 1: expected 'ASCII 1.1'"),
    (HOUSE_LINES[:-6], r"H line announces 6 objects, the file has 1 \(truncated\?\)"),
    (_replace("O 5", "O 5 1 -1  5 1 0.2  1 0 0  0 1"), r"line 28: O record: a1z: missing \(expected at least 15"),
    (_replace("R 2", "R 2 x 0 0 b  4 2.5 3  0 0 3 6 5 5.8  2.6"), "line 7: R record: level_index: not an integer: 'x'"),
    (_replace("R 2", "R 2 0 0 0 b  4 2.5 3  0 0 nan 6 5 5.8  2.6"), "line 7: R record: zlo: not finite"),
    (_replace("O 1", "O 1 1 9  7 4 1.2  1 0 0  0 0 1  0.6 0.3 0.05"), "line 24: O record: category_index: 9 is not defined"),
    (_replace("R 1", "R 7 1 0 0 l  6 2.5 0  4 0 0 8 5 2.8  2.8"), "line 6: R record: region_index: expected 1"),
    (_replace("H ", None), "line 2: L record before the H"),
    (_replace("P 2", None), r"line 16: P record: H line announces 3 portals, the file has 2 before its first panorama"),
    (_replace("P 1", "P 1 2 7 -  6 2 3 6 3 5  0 0 0 0"), "line 10: P record: region1_index: 7 is not defined"),
])  # fmt: skip
def test_malformed_house_files_name_file_line_and_field(tmp_path: Path, lines: list[str], message: str) -> None:
    path = tmp_path / "bad.house"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(SceneFileError, match=message) as err:
        read_house(path)
    assert str(path) in str(err.value)


def test_malformed_semantic_plys_are_clear_errors(tmp_path: Path) -> None:
    vertices, triangles, object_ids = mesh_arrays()
    path = write_semantic_ply(tmp_path / "s.ply", vertices, triangles, object_ids)
    path.write_bytes(path.read_bytes()[:-60])
    with pytest.raises(SceneFileError, match=r"s\.ply: truncated: 12 face records declared, 8 present"):
        read_semantic_ply(path)
    write_semantic_ply(path, vertices, triangles, object_ids, face_ids=False)
    with pytest.raises(SceneFileError, match="face element: no 'object_id' property"):
        read_semantic_ply(path)
    write_semantic_ply(path, vertices, triangles, object_ids, corners=4)
    with pytest.raises(SceneFileError, match="face 0: vertex_indices holds 4 items; only triangles"):
        read_semantic_ply(path)
    path.write_bytes(b"not a ply")
    with pytest.raises(SceneFileError, match="not a PLY file"):
        read_semantic_ply(path)


def test_an_object_id_the_house_lacks_is_an_error(scan: Path) -> None:
    vertices, triangles, object_ids = mesh_arrays()
    object_ids[5] = 42
    write_semantic_ply(scan / f"{SCAN}_semantic.ply", vertices, triangles, object_ids)
    message = r"_semantic\.ply: face 5: object_id 42 is not an object of tinyScan01\.house"
    with pytest.raises(SceneFileError, match=message):
        load_scene(scan / f"{SCAN}.glb")
