"""A scene bundle: a coloured triangle mesh plus its semantic and structural sidecar.

On disk a bundle is `<name>.ply` (binary, vertex colours) and `<name>.json` (the
sidecar, `SCENE_SCHEMA_VERSION`). Per-triangle instance ids are stored run-length
encoded as `[first_triangle, end_triangle, instance_id]` runs. Everything is in the
world frame (z up, metres).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

SCENE_SCHEMA_VERSION = 1


class SceneFileError(ValueError):
    """A scene file is missing, truncated or does not follow the schema."""


@dataclass(frozen=True)
class InstanceInfo:
    """One object or structural element; `category` is a lower-case label (e.g. "toilet", "wall")."""

    category: str
    floor: int | None = None
    room_id: int | None = None
    name: str = ""


@dataclass(frozen=True)
class Room:
    """A room: `polygon_xy` (m, counter-clockwise) on floor `floor`, of type `room_type`."""

    room_id: int
    floor: int
    room_type: str
    polygon_xy: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Floor:
    """A storey: `z_m` is the height of its walking surface, `storey_height_m` floor-to-floor."""

    index: int
    z_m: float
    storey_height_m: float


@dataclass(frozen=True)
class Door:
    """A door opening with a lintel: centre, clear width and height, wall normal yaw."""

    floor: int
    center_xy: tuple[float, float]
    width_m: float
    height_m: float
    normal_yaw_rad: float
    rooms: tuple[int, int]


@dataclass(frozen=True)
class Staircase:
    """A staircase joining floors `floors[0]` (bottom) and `floors[1]` (top).

    `footprint_rects_xy` are axis-aligned [xmin, ymin, xmax, ymax] rectangles (flights and
    landings); `bottom_entry_xyz`/`top_entry_xyz` are walkable points just off the first
    and last step, on the bottom and top floors.
    """

    stair_id: int
    kind: str
    floors: tuple[int, int]
    footprint_rects_xy: tuple[tuple[float, float, float, float], ...]
    bottom_entry_xyz: tuple[float, float, float]
    top_entry_xyz: tuple[float, float, float]
    riser_m: float
    tread_m: float
    width_m: float
    n_risers: int


@dataclass
class Scene:
    """A loaded scene: mesh arrays plus semantics. `name` is the bundle's base name."""

    name: str
    vertices_world: NDArray[np.float64]  # (N,3) m
    triangles: NDArray[np.int32]  # (M,3) vertex indices
    vertex_colors: NDArray[np.uint8]  # (N,3)
    triangle_instance_ids: NDArray[np.int32]  # (M,), 0 = unlabelled
    instances: dict[int, InstanceInfo] = field(default_factory=dict)
    rooms: list[Room] = field(default_factory=list)
    floors: list[Floor] = field(default_factory=list)
    stairs: list[Staircase] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    triangle_colors: NDArray[np.uint8] | None = None  # (M,3); derived from vertex colours when None

    def colors_per_triangle(self) -> NDArray[np.uint8]:
        """(M,3) uint8 colour of each triangle (the mean of its vertex colours unless set)."""
        if self.triangle_colors is None:
            mean = self.vertex_colors[self.triangles].astype(np.float32).mean(axis=1)
            self.triangle_colors = np.round(mean).astype(np.uint8)
        return self.triangle_colors

    def instances_of(self, category: str) -> list[int]:
        return sorted(i for i, info in self.instances.items() if info.category == category)

    def categories(self) -> set[str]:
        return {info.category for info in self.instances.values()}

    def floor_of_height(self, z_m: float, tolerance_m: float = 0.5) -> int:
        """Index of the highest floor whose walking surface is at or below z + tolerance.

        A point on a staircase belongs to its bottom floor until it is within `tolerance_m`
        of the top floor. With no floors known, 0.
        """
        index = 0
        for floor in sorted(self.floors, key=lambda f: f.z_m):
            if floor.z_m <= z_m + tolerance_m:
                index = floor.index
        return index

    def bounds_world(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.vertices_world.min(axis=0), self.vertices_world.max(axis=0)


def encode_runs(ids: NDArray[np.int32]) -> list[list[int]]:
    """Run-length encode per-triangle ids as [start, end, id] (end exclusive)."""
    if ids.size == 0:
        return []
    change = np.flatnonzero(np.diff(ids)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [ids.size]])
    return [[int(s), int(e), int(ids[s])] for s, e in zip(starts, ends, strict=True)]


def decode_runs(runs: list[list[int]], n_triangles: int, path: Path) -> NDArray[np.int32]:
    ids = np.zeros(n_triangles, dtype=np.int32)
    for k, run in enumerate(runs):
        if not (isinstance(run, list) and len(run) == 3 and all(isinstance(v, int) for v in run)):
            raise SceneFileError(f"{path}: triangle_instance_runs[{k}]: expected [start, end, id] integers")
        start, end, inst = run
        if not 0 <= start <= end <= n_triangles:
            raise SceneFileError(
                f"{path}: triangle_instance_runs[{k}]: range {start}..{end} outside 0..{n_triangles}"
            )
        ids[start:end] = inst
    return ids


def sidecar_dict(scene: Scene) -> dict[str, Any]:
    """The JSON sidecar of a scene (everything but the mesh arrays)."""
    return {
        "schema_version": SCENE_SCHEMA_VERSION,
        "name": scene.name,
        "n_vertices": int(scene.vertices_world.shape[0]),
        "n_triangles": int(scene.triangles.shape[0]),
        "triangle_instance_runs": encode_runs(scene.triangle_instance_ids),
        "instances": {str(k): asdict(v) for k, v in sorted(scene.instances.items())},
        "rooms": [asdict(r) for r in scene.rooms],
        "floors": [asdict(f) for f in scene.floors],
        "stairs": [asdict(s) for s in scene.stairs],
        "doors": [asdict(d) for d in scene.doors],
        "metadata": scene.metadata,
    }


def save_scene(scene: Scene, out_dir: str | Path) -> Path:
    """Write `<out_dir>/<name>.ply` and `<name>.json`; returns the PLY path."""
    import open3d as o3d

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ply_path = out / f"{scene.name}.ply"
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(scene.vertices_world.astype(np.float64)),
        o3d.utility.Vector3iVector(scene.triangles.astype(np.int32)),
    )
    mesh.vertex_colors = o3d.utility.Vector3dVector(scene.vertex_colors.astype(np.float64) / 255.0)
    if not o3d.io.write_triangle_mesh(str(ply_path), mesh, write_ascii=False, write_vertex_normals=False):  # type: ignore[arg-type]  # open3d 0.20 stubs: PathLike only
        raise SceneFileError(f"{ply_path}: could not be written")
    sidecar = out / f"{scene.name}.json"
    sidecar.write_text(json.dumps(sidecar_dict(scene), indent=1))
    return ply_path


def _tuples(value: Any) -> Any:
    """JSON lists back to the tuples the frozen dataclasses hold."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def _records(data: dict[str, Any], key: str, cls: type, path: Path) -> list[Any]:
    out = []
    for k, item in enumerate(data.get(key, [])):
        if not isinstance(item, dict):
            raise SceneFileError(f"{path}: {key}[{k}]: expected an object, got {type(item).__name__}")
        try:
            out.append(cls(**{name: _tuples(v) for name, v in item.items()}))
        except TypeError as err:
            raise SceneFileError(f"{path}: {key}[{k}]: {err}") from err
    return out


_SIDECAR_CONTAINERS: dict[str, type] = {"instances": dict, "metadata": dict, "triangle_instance_runs": list,
                                         "rooms": list, "floors": list, "stairs": list, "doors": list}


def read_sidecar(path: Path, n_triangles: int) -> dict[str, Any]:
    """Parse and validate a sidecar; returns Scene keyword arguments."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise SceneFileError(f"{path}: sidecar not found") from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SceneFileError(f"{path}: not valid JSON (truncated?): {err}") from err
    if not isinstance(data, dict):
        raise SceneFileError(f"{path}: top level must be an object")
    version = data.get("schema_version")
    if version != SCENE_SCHEMA_VERSION:
        raise SceneFileError(f"{path}: schema_version: expected {SCENE_SCHEMA_VERSION}, got {version!r}")
    if "n_triangles" in data and data["n_triangles"] != n_triangles:
        raise SceneFileError(
            f"{path}: n_triangles: sidecar says {data['n_triangles']}, mesh has {n_triangles}"
        )
    for key, kind in _SIDECAR_CONTAINERS.items():
        if not isinstance(data.get(key, kind()), kind):
            raise SceneFileError(f"{path}: {key}: expected a JSON {'object' if kind is dict else 'list'}")
    instances: dict[int, InstanceInfo] = {}
    for key, info in data.get("instances", {}).items():
        if not isinstance(info, dict):
            raise SceneFileError(f"{path}: instances[{key}]: expected an object, got {type(info).__name__}")
        try:
            instances[int(key)] = InstanceInfo(**info)
        except (TypeError, ValueError) as err:
            raise SceneFileError(f"{path}: instances[{key}]: {err}") from err
    return {
        "triangle_instance_ids": decode_runs(data.get("triangle_instance_runs", []), n_triangles, path),
        "instances": instances,
        "rooms": _records(data, "rooms", Room, path),
        "floors": _records(data, "floors", Floor, path),
        "stairs": _records(data, "stairs", Staircase, path),
        "doors": _records(data, "doors", Door, path),
        "metadata": data.get("metadata", {}),
    }
