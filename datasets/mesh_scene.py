"""Load a scene from any triangle mesh Open3D reads (PLY, OBJ, GLB/GLTF, ...) plus its semantics.

The mesh file gives geometry and colour; the semantics come from, in order of preference:

1. a JSON sidecar (`<stem>.json` next to the mesh, or the `sidecar` argument), validated by
   `scene.read_sidecar` — this is what `scene.save_scene` writes, and
   `load_scene(save_scene(scene, d))` gives back exactly `scene`;
2. HM3D layout (`datasets/hm3d_semantics.py`): `<stem>.semantic.txt` (lines
   `id,RRGGBB,"category",region`, or `<X>.semantic.txt` for `X.basis.glb`) gives the instance
   table, categories and regions (room ids); per-triangle ids come from the colours of
   `<X>.semantic.glb` beside it (they stay 0 without one);
3. MP3D layout (`datasets/mp3d_house.py`): `<X>.house` beside the mesh gives floors (its
   levels), rooms (its regions, with room types), doors (its portals) and instances (its
   objects, mpcat40 categories); per-triangle ids come from the `object_id` of the faces of
   `<X>_semantic.ply` beside it (they stay 0 without one);
4. nothing: all triangles unlabelled (id 0), no rooms, floors, stairs or doors.

Frames: the returned vertices are in the world frame (z up, metres). glTF files are y up by
specification, so with `up_axis="auto"` `.glb`/`.gltf` vertices go through
`mapping3d.frames.points_world_from_hab`, except a `.glb` with an MP3D `.house` beside it:
MP3D's meshes and house files are z up (habitat-sim loads them with gravity -z). Other formats
are taken as z up.

Which Open3D reader (Open3D 0.20, checked by tests/test_scene_io.py):

- `.ply`: the legacy reader (`open3d.io`, its own PLY parser). It keeps float64 vertices,
  vertex and triangle order and uchar colours (c / 255) exactly. The tensor reader is
  not used: it returns float32 positions.
- `.glb`/`.gltf`: the legacy reader through assimp, with `enable_post_processing=False`.
  assimp still joins identical vertices and applies node transforms, and keeps triangle
  order. With post-processing on it also generates normals (which splits vertices) and
  Open3D then drops every triangulated mesh. The legacy reader keeps one texture per
  material and per-triangle material ids, which multi-texture scans such as HM3D need.
- anything else (OBJ, OFF, STL, ...): the tensor reader (`open3d.t.io`), because the
  legacy assimp path silently drops faces with more than 3 corners (OBJ quads) and the
  tensor reader triangulates them. It keeps only one material (texture). It crashes the
  interpreter (segfault) on an OBJ file without a vertex (random bytes, a comment-only
  file), so an OBJ file needs a `v x y z` and an `f` line before it is handed over.

Colours: vertex colours if the file has them; otherwise one colour per triangle sampled
from its material's texture at the triangle's UV centroid (nearest texel, repeat wrap),
with vertex colours the mean of their triangles'; otherwise neutral grey (with a warning when
the file has textures Open3D cannot decode, such as the basis-compressed ones of `.basis.glb`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from aerrnav.datasets.hm3d_semantics import (
    ids_from_colors,
    majority_vertex_color,
    read_semantic_txt,
    semantic_sibling,
    transfer_triangle_ids,
)
from aerrnav.datasets.mp3d_house import mp3d_semantics
from aerrnav.datasets.scene import Scene, SceneFileError, read_sidecar
from aerrnav.mapping3d.frames import points_world_from_hab
from numpy.typing import NDArray

log = logging.getLogger(__name__)

UpAxis = Literal["auto", "z", "y"]

NEUTRAL_GREY_RGB = (128, 128, 128)
Y_UP_SUFFIXES = frozenset({".glb", ".gltf"})  # glTF 2.0 specifies +y up
_LEGACY_READER_SUFFIXES = frozenset({".ply", ".glb", ".gltf"})


@dataclass
class RawMesh:
    """A mesh as read from a file, before any frame change (file frame, file units).

    `triangle_uvs` are (M,3,2) per-corner UVs in the OpenGL convention assimp returns:
    u to the right, v up, (0, 0) the bottom-left of the image. `textures` are (H,W,C)
    images with row 0 the top of the image; `triangle_material_ids` (M,) index them.
    """

    vertices: NDArray[np.float64]  # (N,3)
    triangles: NDArray[np.int32]  # (M,3)
    vertex_colors_01: NDArray[np.float64] | None = None  # (N,3) in [0, 1]
    triangle_uvs: NDArray[np.float64] | None = None  # (M,3,2)
    triangle_material_ids: NDArray[np.int32] | None = None  # (M,)
    textures: list[NDArray[Any] | None] = field(default_factory=list)


def resolve_up_axis(path: str | Path, up_axis: UpAxis = "auto") -> Literal["z", "y"]:
    """The up axis of a mesh file's coordinates: under "auto" y for glTF, except beside an MP3D
    `.house` (z up), z otherwise."""
    if up_axis not in ("auto", "z", "y"):
        raise ValueError(f"up_axis must be 'auto', 'z' or 'y', got {up_axis!r}")
    if up_axis != "auto":
        return up_axis
    mesh_path = Path(path)
    if mesh_path.suffix.lower() in Y_UP_SUFFIXES and semantic_sibling(mesh_path, ".house") is None:
        return "y"
    return "z"


def load_scene(path: str | Path, sidecar: str | Path | None = None, up_axis: UpAxis = "auto") -> Scene:
    """Load a mesh file and its semantics as a `Scene` in the world frame (z up, metres).

    `sidecar` defaults to `<stem>.json` next to the mesh; an explicit sidecar must exist.
    Raises `SceneFileError` (naming the file, and the field for sidecar problems) for a
    missing, unreadable or empty mesh and for a sidecar off the schema or not matching
    the mesh (e.g. its `n_triangles`).
    """
    mesh_path = Path(path)
    axis = resolve_up_axis(mesh_path, up_axis)
    if not mesh_path.is_file():
        raise SceneFileError(f"{mesh_path}: mesh file not found")
    raw = read_raw_mesh(mesh_path)
    vertices_world = points_world_from_hab(raw.vertices) if axis == "y" else raw.vertices
    vertex_colors, triangle_colors = mesh_colors(raw)
    n_triangles = int(raw.triangles.shape[0])

    sidecar_path = Path(sidecar) if sidecar is not None else mesh_path.with_suffix(".json")
    if sidecar is not None or sidecar_path.is_file():
        semantics = read_sidecar(sidecar_path, n_triangles)
        log.info("%s: %d triangles, semantics from %s", mesh_path, n_triangles, sidecar_path.name)
    elif semantic_sibling(mesh_path, ".semantic.txt") is None and (house := semantic_sibling(mesh_path, ".house")):
        semantics = mp3d_semantics(house, semantic_sibling(mesh_path, "_semantic.ply"), vertices_world,
                                   raw.triangles)
        semantics["metadata"].update(source=mesh_path.name, up_axis=axis)
    else:
        semantics = _hm3d_semantics(mesh_path, axis, vertices_world, raw.triangles)
    _warn_undecoded_textures(mesh_path, raw)
    return Scene(
        name=mesh_path.stem,
        vertices_world=vertices_world,
        triangles=raw.triangles,
        vertex_colors=vertex_colors,
        triangle_colors=triangle_colors,
        **semantics,
    )


# ---------------------------------------------------------------- mesh reading


def read_raw_mesh(path: Path) -> RawMesh:
    """Read a triangle mesh file with Open3D (see the module docstring for which reader).

    Open3D returns an empty mesh (and prints a warning) instead of raising for unreadable
    files, so any mesh without triangles is reported as a `SceneFileError`.
    """
    reader = _read_legacy if path.suffix.lower() in _LEGACY_READER_SUFFIXES else _read_tensor
    if path.suffix.lower() == ".obj":
        with path.open("rb") as lines:
            problem = obj_problem(lines)
        if problem:
            raise SceneFileError(f"{path}: not an OBJ mesh: {problem}")
    try:
        raw = reader(path)
    except (RuntimeError, IndexError, ValueError, OSError) as err:  # C++ exceptions (e.g. a bad OBJ)
        raise SceneFileError(f"{path}: Open3D could not read the mesh: {err}") from err
    n_vertices, n_triangles = raw.vertices.shape[0], raw.triangles.shape[0]
    if n_triangles == 0:
        raise SceneFileError(
            f"{path}: no triangles ({n_vertices} vertices): empty, unreadable or unsupported mesh file"
        )
    if raw.triangles.min() < 0 or raw.triangles.max() >= n_vertices:
        raise SceneFileError(f"{path}: triangles index vertices outside 0..{n_vertices - 1}")
    if not np.isfinite(raw.vertices).all():
        raise SceneFileError(f"{path}: vertices contain NaN or infinite coordinates")
    return raw


def obj_problem(lines: Iterable[bytes]) -> str | None:
    """Why an OBJ file's lines hold no mesh: None once a vertex (`v x y z`, numbers) and a face
    (`f ...`) line are seen. Bytes, not text: OBJ files need not be UTF-8."""
    vertex = face = False
    for line in lines:
        tokens = line.split()
        if tokens[:1] == [b"v"] and len(tokens) >= 4:
            vertex = vertex or all(_is_number(t) for t in tokens[1:4])
        face = face or tokens[:1] == [b"f"]
        if vertex and face:
            return None
    return "no face ('f') line" if vertex else "no vertex ('v x y z') line"


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _read_legacy(path: Path) -> RawMesh:
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(path, enable_post_processing=False)
    vertices = np.array(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    triangles = np.array(mesh.triangles, dtype=np.int32).reshape(-1, 3)
    n = triangles.shape[0]
    raw = RawMesh(vertices, triangles)
    if mesh.has_vertex_colors():
        raw.vertex_colors_01 = np.array(mesh.vertex_colors, dtype=np.float64).reshape(-1, 3)
    uvs = np.array(mesh.triangle_uvs, dtype=np.float64).reshape(-1, 2)
    if uvs.shape[0] == 3 * n and n > 0:
        raw.triangle_uvs = uvs.reshape(n, 3, 2)
        ids = np.array(mesh.triangle_material_ids, dtype=np.int32).reshape(-1)
        raw.triangle_material_ids = ids if ids.shape[0] == n else np.zeros(n, dtype=np.int32)
        # The legacy reader flips textures vertically (for its OpenGL viewer): flip back.
        raw.textures = [
            None if tex.is_empty() else np.flipud(np.asarray(tex)).copy() for tex in mesh.textures
        ]
    return raw


def _read_tensor(path: Path) -> RawMesh:
    import open3d as o3d

    mesh = o3d.t.io.read_triangle_mesh(path, enable_post_processing=False)
    if "positions" not in mesh.vertex or "indices" not in mesh.triangle:
        return RawMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32))
    vertices = mesh.vertex.positions.numpy().astype(np.float64).reshape(-1, 3)
    indices = mesh.triangle.indices.numpy().reshape(-1, 3)
    if indices.size and indices.max() > np.iinfo(np.int32).max:
        raise SceneFileError(f"{path}: more vertices than int32 triangle indices can address")
    raw = RawMesh(vertices, indices.astype(np.int32))
    n = raw.triangles.shape[0]
    if "colors" in mesh.vertex:
        colors = mesh.vertex.colors.numpy().reshape(-1, 3)
        raw.vertex_colors_01 = (
            colors.astype(np.float64) / 255.0
            if np.issubdtype(colors.dtype, np.integer)
            else colors.astype(np.float64)
        )
    if (
        "texture_uvs" in mesh.triangle
        and mesh.has_valid_material()
        and "albedo" in mesh.material.texture_maps
    ):
        raw.triangle_uvs = mesh.triangle.texture_uvs.numpy().astype(np.float64).reshape(n, 3, 2)
        raw.triangle_material_ids = np.zeros(n, dtype=np.int32)
        raw.textures = [np.array(mesh.material.texture_maps["albedo"].as_tensor().numpy())]
    return raw


# ---------------------------------------------------------------- colours (pure)


def mesh_colors(raw: RawMesh) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """(vertex colours (N,3) uint8, triangle colours (M,3) uint8 or None when derived from vertices)."""
    n_vertices = raw.vertices.shape[0]
    if raw.vertex_colors_01 is not None and raw.vertex_colors_01.shape == (n_vertices, 3):
        return np.round(np.clip(raw.vertex_colors_01, 0.0, 1.0) * 255.0).astype(np.uint8), None
    if raw.triangle_uvs is not None and any(t is not None and t.size for t in raw.textures):
        material_ids = raw.triangle_material_ids
        if material_ids is None:
            material_ids = np.zeros(raw.triangles.shape[0], dtype=np.int32)
        triangle_colors = triangle_colors_from_textures(raw.triangle_uvs, material_ids, raw.textures)
        return vertex_colors_from_triangles(raw.triangles, triangle_colors, n_vertices), triangle_colors
    return np.tile(np.array(NEUTRAL_GREY_RGB, dtype=np.uint8), (n_vertices, 1)), None


def triangle_colors_from_textures(
    triangle_uvs: NDArray[np.float64],
    triangle_material_ids: NDArray[np.int32],
    textures: list[NDArray[Any] | None],
    fallback_rgb: tuple[int, int, int] = NEUTRAL_GREY_RGB,
) -> NDArray[np.uint8]:
    """(M,3) uint8: each triangle's texture sampled at its UV centroid.

    `triangle_uvs` (M,3,2) are OpenGL-style (v up, (0, 0) = bottom-left); UVs outside
    [0, 1) wrap (glTF's default REPEAT); the nearest texel is taken. Triangles whose
    material has no texture get `fallback_rgb`.
    """
    out = np.tile(np.array(fallback_rgb, dtype=np.uint8), (triangle_uvs.shape[0], 1))
    centroid = triangle_uvs.mean(axis=1)
    u, v = np.mod(centroid[:, 0], 1.0), np.mod(centroid[:, 1], 1.0)
    for material in np.unique(triangle_material_ids):
        texture = textures[material] if 0 <= material < len(textures) else None
        if texture is None or texture.size == 0:
            continue
        rgb = _rgb8(texture)
        height, width = rgb.shape[:2]
        sel = triangle_material_ids == material
        col = np.clip(np.floor(u[sel] * width).astype(np.int64), 0, width - 1)
        row = np.clip(np.floor((1.0 - v[sel]) * height).astype(np.int64), 0, height - 1)
        out[sel] = rgb[row, col]
    return out


def vertex_colors_from_triangles(
    triangles: NDArray[np.int32], triangle_colors: NDArray[np.uint8], n_vertices: int
) -> NDArray[np.uint8]:
    """(N,3) uint8: the mean colour of each vertex's triangles (grey for unused vertices)."""
    sums = np.zeros((n_vertices, 3))
    counts = np.zeros(n_vertices)
    np.add.at(sums, triangles.reshape(-1), np.repeat(triangle_colors.astype(np.float64), 3, axis=0))
    np.add.at(counts, triangles.reshape(-1), 1.0)
    out = np.tile(np.array(NEUTRAL_GREY_RGB, dtype=np.float64), (n_vertices, 1))
    used = counts > 0
    out[used] = sums[used] / counts[used, None]
    return np.round(out).astype(np.uint8)


def _rgb8(image: NDArray[Any]) -> NDArray[np.uint8]:
    """(H,W,3) uint8 from a grey, grey+alpha, RGB or RGBA image of uint8, uint16 or float in [0, 1]."""
    img = image if image.ndim == 3 else image[:, :, None]
    img = img[:, :, :3] if img.shape[2] >= 3 else np.repeat(img[:, :, :1], 3, axis=2)
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        return (img >> 8).astype(np.uint8)
    return np.round(np.clip(img.astype(np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)


# ---------------------------------------------------------------- HM3D semantics


def _hm3d_semantics(mesh_path: Path, axis: Literal["z", "y"], vertices_world: NDArray[np.float64],
                    triangles: NDArray[np.int32]) -> dict[str, Any]:
    """Scene keyword arguments from `<X>.semantic.txt` and `<X>.semantic.glb` beside the mesh, if any."""
    n_triangles = int(triangles.shape[0])
    semantics: dict[str, Any] = {"triangle_instance_ids": np.zeros(n_triangles, dtype=np.int32),
                                 "metadata": {"source": mesh_path.name, "up_axis": axis}}
    semantic_txt = semantic_sibling(mesh_path, ".semantic.txt")
    if semantic_txt is None:
        log.info("%s: no sidecar %s; all instance ids 0, no rooms, floors or stairs",
                 mesh_path, mesh_path.with_suffix(".json").name)
        return semantics
    instances, colors_hex = read_semantic_txt(semantic_txt)
    semantics["instances"] = instances
    semantics["metadata"]["semantic_colors_hex"] = colors_hex
    semantic_glb = semantic_sibling(mesh_path, ".semantic.glb")
    if semantic_glb is None:
        log.info("%s: no sidecar; %d instances from %s, no .semantic.glb: per-triangle ids unknown (all 0)",
                 mesh_path, len(instances), semantic_txt.name)
        return semantics
    sem = read_raw_mesh(semantic_glb)
    sem_vertices = points_world_from_hab(sem.vertices) if axis == "y" else sem.vertices  # as the render mesh
    vertex_colors, triangle_colors = mesh_colors(sem)
    if triangle_colors is None:
        triangle_colors = majority_vertex_color(sem.triangles, vertex_colors)
    sem_ids = ids_from_colors(triangle_colors, colors_hex)
    ids = transfer_triangle_ids(vertices_world, triangles, sem_vertices, sem.triangles, sem_ids)
    semantics["triangle_instance_ids"] = ids
    semantics["metadata"]["semantic_mesh"] = semantic_glb.name
    labelled = float(np.mean(ids > 0)) if n_triangles else 0.0
    log.info("%s: no sidecar; %d instances from %s, per-triangle ids from %s (%.0f%% of triangles labelled)",
             mesh_path, len(instances), semantic_txt.name, semantic_glb.name, 100.0 * labelled)
    if labelled == 0.0:
        log.warning("%s: no colour of %s is in %s: every triangle unlabelled", mesh_path, semantic_glb.name,
                    semantic_txt.name)
    return semantics


def _warn_undecoded_textures(mesh_path: Path, raw: RawMesh) -> None:
    """Say so when a mesh has texture coordinates and materials but no texture could be decoded
    (HM3D's `.basis.glb` files hold basis-compressed KTX2 textures, which Open3D cannot read)."""
    if raw.vertex_colors_01 is not None or raw.triangle_uvs is None or not raw.textures:
        return
    if all(t is None or t.size == 0 for t in raw.textures):
        hint = " (basis-compressed? the plain .glb of the same scene is readable)" if ".basis" in mesh_path.name else ""
        log.warning("%s: no texture could be decoded%s; geometry only, neutral grey colours", mesh_path, hint)
