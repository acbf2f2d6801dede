"""Scene bundles on disk and mesh scene loading (datasets/scene.py, datasets/mesh_scene.py)."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import logging
import re
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.mesh_scene import load_scene, resolve_up_axis, triangle_colors_from_textures
from aerrnav.datasets.scene import Scene, SceneFileError, save_scene
from aerrnav.mapping3d.frames import points_world_from_hab

o3d = pytest.importorskip("open3d")

ARRAY_FIELDS = ("vertices_world", "triangles", "vertex_colors", "triangle_instance_ids")
RECORD_FIELDS = ("name", "instances", "rooms", "floors", "stairs", "doors", "metadata")


def assert_same_scene(a: Scene, b: Scene) -> None:
    for name in ARRAY_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    for name in RECORD_FIELDS:
        assert getattr(a, name) == getattr(b, name), name


def bundle_bytes(ply_path: Path) -> tuple[bytes, bytes]:
    return ply_path.read_bytes(), ply_path.with_suffix(".json").read_bytes()


@pytest.fixture(scope="module")
def house() -> Scene:
    return generate_house(11, HouseConfig(n_floors=(2, 2)))


@pytest.fixture(scope="module")
def bundle(house: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_scene(house, tmp_path_factory.mktemp("bundle"))


@pytest.fixture()
def bundle_copy(bundle: Path, tmp_path: Path) -> Path:
    """A private copy of the bundle (PLY + sidecar) that a test may break."""
    for path in (bundle, bundle.with_suffix(".json")):
        shutil.copy(path, tmp_path / path.name)
    return tmp_path / bundle.name


def box_mesh() -> Any:
    """A 1 x 2 x 3 m box away from the origin, so that y-up vs z-up changes every vertex."""
    box = o3d.geometry.TriangleMesh.create_box(1.0, 2.0, 3.0)
    box.translate((1.0, 2.0, 5.0))
    return box


def write_glb(path: Path, gltf: dict[str, Any], binary: bytes) -> None:
    """A binary glTF: JSON chunk plus BIN chunk (buffer 0, no uri)."""
    js = json.dumps(gltf).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    path.write_bytes(
        b"glTF"
        + struct.pack("<II", 2, total)
        + struct.pack("<I", len(js))
        + b"JSON"
        + js
        + struct.pack("<I", len(binary))
        + b"BIN\0"
        + binary
    )


def gltf_to_glb(gltf_path: Path, glb_path: Path) -> None:
    """Repack Open3D's .gltf (one base64 data-URI buffer) as a .glb.

    Open3D 0.20 writes .glb files with the buffer still as a data URI and no BIN chunk,
    which its own (assimp) reader rejects, so the test builds the .glb itself.
    """
    gltf = json.loads(gltf_path.read_text())
    (buffer,) = gltf["buffers"]
    binary = base64.b64decode(buffer.pop("uri").split(",", 1)[1])
    write_glb(glb_path, gltf, binary)


# ---------------------------------------------------------------- round trip and determinism


def test_round_trip_is_exact(house: Scene, bundle: Path) -> None:
    loaded = load_scene(bundle)
    assert_same_scene(loaded, house)
    assert loaded.triangle_colors is None  # derived from the vertex colours, as for the original
    assert np.array_equal(loaded.colors_per_triangle(), dataclasses.replace(house).colors_per_triangle())


def test_round_trip_every_colour_value(tmp_path: Path) -> None:
    """All 256 uchar levels and arbitrary float64 coordinates survive PLY writing and reading."""
    rng = np.random.default_rng(0)
    n = 256
    scene = Scene(
        name="colours",
        vertices_world=rng.normal(scale=50.0, size=(3 * n, 3)),
        triangles=np.arange(3 * n, dtype=np.int32).reshape(n, 3),
        vertex_colors=np.repeat(np.arange(256, dtype=np.uint8), 9).reshape(-1, 3),
        triangle_instance_ids=rng.integers(0, 4, n).astype(np.int32),
    )
    assert_same_scene(load_scene(save_scene(scene, tmp_path)), scene)


def test_second_save_is_byte_identical(house: Scene, bundle: Path, tmp_path: Path) -> None:
    again = save_scene(house, tmp_path / "again")
    assert bundle_bytes(again) == bundle_bytes(bundle)
    resaved = save_scene(load_scene(bundle), tmp_path / "resaved")
    assert bundle_bytes(resaved) == bundle_bytes(bundle)


def test_generate_house_is_deterministic(tmp_path: Path) -> None:
    a, b = generate_house(7), generate_house(7)
    assert_same_scene(a, b)
    assert bundle_bytes(save_scene(a, tmp_path / "a")) == bundle_bytes(save_scene(b, tmp_path / "b"))


def test_different_seeds_differ() -> None:
    a, b = generate_house(7), generate_house(8)
    assert a.vertices_world.shape != b.vertices_world.shape or not np.array_equal(
        a.vertices_world, b.vertices_world
    )
    assert a.metadata["footprint_m"] != b.metadata["footprint_m"]


# ---------------------------------------------------------------- other formats


@pytest.mark.parametrize("suffix", [".gltf", ".glb"])
def test_gltf_is_converted_from_y_up(tmp_path: Path, suffix: str) -> None:
    box = box_mesh()
    gltf_path = tmp_path / "box.gltf"
    assert o3d.io.write_triangle_mesh(str(gltf_path), box)
    path = gltf_path
    if suffix == ".glb":
        path = tmp_path / "box.glb"
        gltf_to_glb(gltf_path, path)
    scene = load_scene(path)
    vertices_hab = np.asarray(box.vertices)
    triangles = np.asarray(box.triangles)
    # assimp joins identical vertices and renumbers them in order of first use; triangle
    # order and corner order are kept, so compare corners.
    assert np.array_equal(scene.triangles.shape, triangles.shape)
    assert np.array_equal(
        scene.vertices_world[scene.triangles], points_world_from_hab(vertices_hab)[triangles]
    )
    assert np.array_equal(
        np.unique(scene.vertices_world, axis=0), np.unique(points_world_from_hab(vertices_hab), axis=0)
    )
    lo, hi = scene.bounds_world()
    assert (lo.tolist(), hi.tolist()) == ([1.0, -8.0, 2.0], [2.0, -5.0, 4.0])  # world (x, -z_hab, y_hab)
    assert not scene.triangle_instance_ids.any() and scene.instances == {} and scene.floors == []
    assert (scene.vertex_colors == 128).all()  # no colours in the file: neutral grey
    raw = load_scene(path, up_axis="z")
    assert np.array_equal(raw.vertices_world[raw.triangles], vertices_hab[triangles])


def test_textured_glb_gets_one_colour_per_triangle(tmp_path: Path) -> None:
    """Each triangle samples its quadrant of a 2x2 texture (glTF UV (0, 0) = image top-left)."""
    from PIL import Image

    image = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], dtype=np.uint8)
    png = io.BytesIO()
    Image.fromarray(image).save(png, format="PNG")
    centres_uv = [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)]  # TL, TR, BL, BR
    positions = np.array(
        [[k + dx, dy, 0.0] for k in range(4) for dx, dy in ((0, 0), (0.5, 0), (0, 0.5))], np.float32
    )
    uvs = np.array(
        [[u + du, v + dv] for u, v in centres_uv for du, dv in ((-0.1, -0.1), (0.1, -0.05), (-0.05, 0.1))],
        np.float32,
    )
    indices = np.arange(12, dtype=np.uint16)
    views = [indices.tobytes(), positions.tobytes(), uvs.tobytes(), png.getvalue()]
    binary, buffer_views = b"", []
    for view in views:
        binary += b"\0" * (-len(binary) % 4)
        buffer_views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(view)})
        binary += view
    gltf = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": [0.0, 0.0, 10.0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1, "TEXCOORD_0": 2}, "indices": 0, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"source": 0}],
        "images": [{"bufferView": 3, "mimeType": "image/png"}],
        "buffers": [{"byteLength": len(binary) + (-len(binary) % 4)}],
        "bufferViews": buffer_views,
        "accessors": [
            {"bufferView": 0, "componentType": 5123, "count": 12, "type": "SCALAR"},
            {"bufferView": 1, "componentType": 5126, "count": 12, "type": "VEC3",
             "min": positions.min(axis=0).tolist(), "max": positions.max(axis=0).tolist()},
            {"bufferView": 2, "componentType": 5126, "count": 12, "type": "VEC2"},
        ],
    }  # fmt: skip
    path = tmp_path / "textured.glb"
    write_glb(path, gltf, binary)
    scene = load_scene(path)
    assert scene.triangle_colors is not None
    assert scene.triangle_colors.tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]
    assert np.array_equal(scene.vertex_colors[scene.triangles[:, 0]], scene.triangle_colors)
    # The node's translation (hab z = 10) is applied, then y-up -> z-up (world y = -10).
    assert np.allclose(scene.vertices_world[:, 1], -10.0)


def test_texture_sampling_wraps_and_falls_back() -> None:
    texture = np.array([[[10, 20, 30], [40, 50, 60]]], dtype=np.uint8)  # one row, two texels
    uvs = np.array([[[1.1, 0.5]] * 3, [[-0.2, 0.5]] * 3, [[0.2, 0.5]] * 3])
    colors = triangle_colors_from_textures(uvs, np.array([0, 0, 1], dtype=np.int32), [texture, None])
    assert colors.tolist() == [[10, 20, 30], [40, 50, 60], [128, 128, 128]]


def test_obj_loads_in_z_up(tmp_path: Path) -> None:
    box = box_mesh()
    rng = np.random.default_rng(1)
    colors_u8 = rng.integers(0, 256, (8, 3)).astype(np.uint8)
    box.vertex_colors = o3d.utility.Vector3dVector(colors_u8 / 255.0)
    path = tmp_path / "box.obj"
    assert o3d.io.write_triangle_mesh(str(path), box)
    assert resolve_up_axis(path) == "z"
    scene = load_scene(path)
    triangles = np.asarray(box.triangles)
    assert scene.triangles.shape == triangles.shape
    assert np.allclose(scene.vertices_world[scene.triangles], np.asarray(box.vertices)[triangles], atol=1e-6)
    assert np.array_equal(scene.vertex_colors[scene.triangles], colors_u8[triangles])
    assert scene.name == "box" and not scene.triangle_instance_ids.any()


def test_obj_polygons_are_triangulated(tmp_path: Path) -> None:
    path = tmp_path / "quad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nf 1 2 3 4\nf 2 5 6\n")
    scene = load_scene(path)
    assert scene.triangles.shape == (3, 3)  # the quad as two triangles, plus the triangle


def test_missing_sidecar_gives_unlabelled_scene(
    house: Scene, bundle_copy: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bundle_copy.with_suffix(".json").unlink()
    with caplog.at_level(logging.INFO, logger="aerrnav.datasets.mesh_scene"):
        scene = load_scene(bundle_copy)
    assert "no sidecar" in caplog.text
    assert np.array_equal(scene.vertices_world, house.vertices_world)
    assert scene.triangle_instance_ids.dtype == np.int32 and not scene.triangle_instance_ids.any()
    assert scene.instances == {} and scene.rooms == [] and scene.floors == [] and scene.stairs == []


def test_hm3d_semantic_txt_gives_instance_table(bundle_copy: Path) -> None:
    bundle_copy.with_suffix(".json").unlink()
    semantic = bundle_copy.with_name(f"{bundle_copy.stem}.semantic.txt")
    semantic.write_text(
        'HM3D Semantic Annotations\n1,9A6E5F,"wall",0\n2,1F2E3D,"Chair",3\n7,ABCDEF,"tv, monitor",-1\n'
    )
    scene = load_scene(bundle_copy)
    assert {k: (v.category, v.room_id, v.name) for k, v in scene.instances.items()} == {
        1: ("wall", 0, "wall_1"), 2: ("chair", 3, "Chair_2"), 7: ("tv_monitor", None, "tv, monitor_7"),
    }  # fmt: skip
    assert not scene.triangle_instance_ids.any()
    assert scene.metadata["semantic_colors_hex"] == {"1": "9A6E5F", "2": "1F2E3D", "7": "ABCDEF"}


# ---------------------------------------------------------------- errors


def _edit_sidecar(ply_path: Path, **changes: Any) -> None:
    sidecar = ply_path.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    data.update(changes)
    sidecar.write_text(json.dumps(data))


def test_truncated_sidecar(bundle_copy: Path) -> None:
    sidecar = bundle_copy.with_suffix(".json")
    sidecar.write_bytes(sidecar.read_bytes()[: sidecar.stat().st_size // 2])
    with pytest.raises(SceneFileError, match=re.escape(sidecar.name)):
        load_scene(bundle_copy)


def test_wrong_schema_version(bundle_copy: Path) -> None:
    _edit_sidecar(bundle_copy, schema_version=99)
    with pytest.raises(SceneFileError, match=r"house_00011\.json: schema_version"):
        load_scene(bundle_copy)


def test_n_triangles_mismatch(house: Scene, bundle_copy: Path) -> None:
    _edit_sidecar(bundle_copy, n_triangles=len(house.triangles) + 1)
    with pytest.raises(SceneFileError, match=r"house_00011\.json: n_triangles"):
        load_scene(bundle_copy)


@pytest.mark.parametrize("bad_run", [[0, 5], [0, "5", 1], [0, 10**9, 1], [5, 2, 1]])
def test_bad_triangle_instance_run(bundle_copy: Path, bad_run: list[Any]) -> None:
    _edit_sidecar(bundle_copy, triangle_instance_runs=[[0, 1, 1], bad_run])
    with pytest.raises(SceneFileError, match=r"house_00011\.json: triangle_instance_runs\[1\]"):
        load_scene(bundle_copy)


def test_bad_record_names_the_field(bundle_copy: Path) -> None:
    _edit_sidecar(bundle_copy, floors=[{"index": 0, "z_m": 0.0}])  # storey_height_m missing
    with pytest.raises(SceneFileError, match=r"floors\[0\]"):
        load_scene(bundle_copy)


def test_explicit_sidecar_must_exist(bundle: Path, tmp_path: Path) -> None:
    with pytest.raises(SceneFileError, match=r"nowhere\.json: sidecar not found"):
        load_scene(bundle, sidecar=tmp_path / "nowhere.json")


def test_missing_mesh_file(tmp_path: Path) -> None:
    with pytest.raises(SceneFileError, match=r"absent\.ply: mesh file not found"):
        load_scene(tmp_path / "absent.ply")


def test_empty_ply(tmp_path: Path) -> None:
    path = tmp_path / "empty.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 0\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with pytest.raises(SceneFileError, match=r"empty\.ply: no triangles"):
        load_scene(path)


def test_point_cloud_ply_has_no_triangles(tmp_path: Path) -> None:
    path = tmp_path / "points.ply"
    header = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    path.write_text(header + "0 0 0\n1 1 1\n")
    with pytest.raises(SceneFileError, match=r"points\.ply: no triangles"):
        load_scene(path)


@pytest.mark.parametrize("name", ["corrupt.ply", "corrupt.glb", "corrupt.obj", "corrupt.xyz1"])
def test_corrupt_or_unknown_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty double x\nend_header\n\x00"
    )
    with pytest.raises(SceneFileError, match=re.escape(name)):
        load_scene(path)


def test_out_of_range_triangle_index(tmp_path: Path) -> None:
    path = tmp_path / "oob.ply"
    header = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    path.write_text(header + "0 0 0\n1 0 0\n1 1 0\n3 0 1 7\n")
    with pytest.raises(SceneFileError, match="outside"):
        load_scene(path)


def test_bad_up_axis(bundle: Path) -> None:
    with pytest.raises(ValueError, match="up_axis"):
        bad_axis: Any = "x"
        load_scene(bundle, up_axis=bad_axis)
