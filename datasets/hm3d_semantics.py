"""HM3D semantics: the `.semantic.txt` instance table and per-triangle ids from `.semantic.glb` colours.

HM3D ships, beside each scene's `X.glb` (or `X.basis.glb`), an `X.semantic.glb` whose colour
at every surface point is the colour of the object instance there (vertex colours, or a
texture sampled at the nearest texel: REFERENCE.md, "HM3D semantics"), and an
`X.semantic.txt` listing the instances after a header line:

    HM3D Semantic Annotations
    1,9A6E5F,"wall",0
    12,1F2E3D,"tv",3

that is `id,RRGGBB,"category name",region_id`. Here the colours become per-triangle instance
ids (`ids_from_colors`), ids move from the semantic mesh onto the render mesh's triangles
(`transfer_triangle_ids`: directly when both hold the same triangles, else by the closest
semantic triangle), and raw names become the project's category names (`project_category`:
HM3D's "tv" is the ObjectNav category "tv_monitor"; names without an alias keep their own
label, in canonical form). Regions become the instances' room ids; a negative region is none.
"""

from __future__ import annotations

import csv
import logging
import re
from pathlib import Path

import numpy as np
from aerrnav.datasets.scene import InstanceInfo, SceneFileError
from numpy.typing import NDArray

log = logging.getLogger(__name__)

SEMANTIC_TXT_HEADER = "HM3D Semantic Annotations"
# Raw HM3D / MP3D object names (canonical form) -> the project's category names
# (datasets/furniture.py: HM3D_CATEGORIES, MP3D_CATEGORIES; the generator's structure labels).
# A hand-made table of the common spellings, not Habitat's full category mapping file.
CATEGORY_ALIASES: dict[str, str] = {
    "tv": "tv_monitor", "television": "tv_monitor", "tv_screen": "tv_monitor", "flat_screen_tv": "tv_monitor",
    "potted_plant": "plant", "house_plant": "plant", "houseplant": "plant", "indoor_plant": "plant",
    "couch": "sofa", "armchair": "chair", "office_chair": "chair", "dining_chair": "chair",
    "dresser": "chest_of_drawers", "drawers": "chest_of_drawers", "bath": "bathtub", "tub": "bathtub",
    "painting": "picture", "framed_picture": "picture", "pillow": "cushion", "countertop": "counter",
    "kitchen_counter": "counter", "stair": "stairs", "staircase": "stairs", "steps": "stairs",
    "doorframe": "door_frame", "banister": "railing", "handrail": "railing",
}  # fmt: skip
_COLOR_TOLERANCE = 3  # a texel this close (per channel, 0-255) to a table colour is that instance


def canonical_label(label: str) -> str:
    """ "TV monitor" / "tv-monitor" -> "tv_monitor" (as `agent.perception.canonical_category`)."""
    return "_".join(re.sub(r"[^a-z0-9]+", " ", label.lower()).split())


def project_category(raw_name: str) -> str:
    """The project's category of a raw annotation name (unknown names stay their own label)."""
    label = canonical_label(raw_name)
    return CATEGORY_ALIASES.get(label, label)


def semantic_sibling(mesh_path: Path, suffix: str) -> Path | None:
    """`<stem><suffix>` or, for HM3D names like `X.basis.glb`, `<X><suffix>` beside the mesh."""
    base = mesh_path.name.split(".")[0]
    for name in (f"{mesh_path.stem}{suffix}", f"{base}{suffix}"):
        candidate = mesh_path.with_name(name)
        if candidate.is_file() and candidate != mesh_path:
            return candidate
    return None


def read_semantic_txt(path: Path) -> tuple[dict[int, InstanceInfo], dict[str, str]]:
    """Parse an HM3D `.semantic.txt`: (instances by id, id -> "RRGGBB" colour of the `.semantic.glb`).

    Lines not starting with an integer id (the header) are skipped. Categories go through
    `project_category`; the instance's name is HM3D's `<raw name>_<id>` (as episode goals'
    `object_name`); `region` becomes the room id (None when negative).
    """
    instances: dict[int, InstanceInfo] = {}
    colors_hex: dict[str, str] = {}
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise SceneFileError(f"{path}: unreadable: {err}") from err
    for line_no, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not row[0].strip().lstrip("-").isdigit():
            continue
        if len(row) != 4:
            raise SceneFileError(f'{path}: line {line_no}: expected id,RRGGBB,"category",region, got {row!r}')
        instance_id, color_hex, category, region = (v.strip() for v in row)
        try:
            room_id = int(region)
        except ValueError as err:
            raise SceneFileError(f"{path}: line {line_no}: region: not an integer: {region!r}") from err
        if not re.fullmatch(r"[0-9A-Fa-f]{6}", color_hex):
            raise SceneFileError(f"{path}: line {line_no}: colour: expected RRGGBB hex, got {color_hex!r}")
        instances[int(instance_id)] = InstanceInfo(
            project_category(category), None, room_id if room_id >= 0 else None, f"{category}_{instance_id}"
        )
        colors_hex[instance_id] = color_hex.upper()
    return instances, colors_hex


# ---------------------------------------------------------------- colours -> ids (pure)


def majority_vertex_color(triangles: NDArray[np.int32], vertex_colors: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(M,3): the colour at least two of a triangle's corners share, else its first corner's."""
    corners = vertex_colors[triangles]  # (M,3,3)
    second_agrees = (corners[:, 1] == corners[:, 2]).all(axis=1) & ~(corners[:, 0] == corners[:, 1]).all(axis=1)
    return np.where(second_agrees[:, None], corners[:, 1], corners[:, 0]).astype(np.uint8)


def _packed(rgb: NDArray[np.integer]) -> NDArray[np.int64]:
    rgb = np.asarray(rgb, dtype=np.int64).reshape(-1, 3)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


def ids_from_colors(triangle_colors: NDArray[np.uint8], colors_hex: dict[str, str],
                    tolerance: int = _COLOR_TOLERANCE) -> NDArray[np.int32]:
    """(M,) instance id of each triangle colour: the table's id of that colour, or of the closest
    table colour within `tolerance` per channel (texture filtering, lossy images); 0 otherwise."""
    ids = np.zeros(len(triangle_colors), dtype=np.int32)
    if not colors_hex or len(triangle_colors) == 0:
        return ids
    table_ids = np.array([int(k) for k in colors_hex], dtype=np.int32)
    table_rgb = np.array([[int(h[i:i + 2], 16) for i in (0, 2, 4)] for h in colors_hex.values()], dtype=np.int64)
    unique, inverse = np.unique(_packed(triangle_colors), return_inverse=True)
    unique_rgb = np.column_stack([(unique >> 16) & 255, (unique >> 8) & 255, unique & 255])
    order = np.argsort(_packed(table_rgb), kind="stable")
    sorted_keys = _packed(table_rgb)[order]
    pos = np.clip(np.searchsorted(sorted_keys, unique), 0, len(sorted_keys) - 1)
    exact = sorted_keys[pos] == unique
    unique_ids = np.where(exact, table_ids[order][pos], 0)
    for k in np.flatnonzero(~exact):
        gap = np.abs(table_rgb - unique_rgb[k]).max(axis=1)
        best = int(np.argmin(gap))
        if gap[best] <= tolerance:
            unique_ids[k] = table_ids[best]
    ids[:] = unique_ids[inverse.reshape(-1)]
    return ids


def transfer_triangle_ids(vertices: NDArray[np.float64], triangles: NDArray[np.int32],
                          semantic_vertices: NDArray[np.float64], semantic_triangles: NDArray[np.int32],
                          semantic_ids: NDArray[np.int32], grid_m: float = 1e-4) -> NDArray[np.int32]:
    """(M,) ids of the render mesh's triangles from the semantic mesh's (both in the same frame).

    When both meshes hold the same triangles in the same order (corners within `grid_m`), ids are
    copied. Otherwise a render triangle takes the id of the semantic triangle with the same
    corners (on a `grid_m` grid, in any order of the same winding), and one without such a twin (a re-triangulated
    semantic mesh) the id of the semantic triangle closest to its centroid.
    """
    if semantic_triangles.shape == triangles.shape:
        gap = np.abs(semantic_vertices[semantic_triangles] - vertices[triangles])
        if gap.size == 0 or float(gap.max()) <= grid_m:
            return semantic_ids.astype(np.int32)
    twin = _twin_triangles(vertices[triangles], semantic_vertices[semantic_triangles], grid_m)
    ids = np.where(twin >= 0, semantic_ids[np.maximum(twin, 0)], 0).astype(np.int32)
    lonely = np.flatnonzero(twin < 0)
    if lonely.size:
        centroids = vertices[triangles[lonely]].mean(axis=1)
        ids[lonely] = semantic_ids[_closest_triangles(semantic_vertices, semantic_triangles, centroids)]
    log.info("semantic mesh: %d triangles, render mesh %d: %d ids by matching corners, %d by closest triangle",
             len(semantic_triangles), len(triangles), len(triangles) - lonely.size, lonely.size)
    return ids


def _twin_triangles(corners: NDArray[np.float64], semantic_corners: NDArray[np.float64],
                    grid_m: float) -> NDArray[np.int64]:
    """(M,) index of the semantic triangle with the same corners (M,3,3) and winding as each render
    triangle, or -1."""
    n = len(corners)
    cells = np.round(np.concatenate([corners, semantic_corners]).reshape(-1, 3) / grid_m).astype(np.int64)
    _, corner_id = np.unique(cells, axis=0, return_inverse=True)
    corner_id = corner_id.reshape(-1, 3)
    # The corners rotated to start at the smallest: the winding (facing) stays part of the key,
    # so coincident faces of two touching solids (a slab's top and the ceiling under it) differ.
    first = np.argmin(corner_id, axis=1)[:, None]
    keys = np.take_along_axis(corner_id, (first + np.arange(3)[None, :]) % 3, axis=1)
    _, key_id = np.unique(keys, axis=0, return_inverse=True)
    key_id = key_id.reshape(-1)
    owner = np.full(int(key_id.max(initial=-1)) + 1, -1, np.int64)
    owner[key_id[n:]] = np.arange(len(semantic_corners))
    return owner[key_id[:n]]


def _closest_triangles(vertices: NDArray[np.float64], triangles: NDArray[np.int32],
                       points: NDArray[np.float64]) -> NDArray[np.int64]:
    """(K,) index of the triangle closest to each point (Open3D distance queries)."""
    import open3d as o3d

    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
                     o3d.core.Tensor(triangles.astype(np.uint32)))  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
    closest = rc.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
    return np.clip(closest["primitive_ids"].numpy().astype(np.int64), 0, len(triangles) - 1)
