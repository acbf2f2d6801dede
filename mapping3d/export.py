"""Writing a finished map to a folder, and reading back what `aerr-nav view` needs.

    mesh.ply, cloud.ply        TSDF surface (world frame, m) as a mesh and a coloured cloud
    cloud_floor_ids.npy        floor id of every cloud point (−1: below every floor)
    floors.json                floors: id, walking-surface height (m), area seen (m²)
    floor_<id>.npz / .png      that floor's BEV layers (+ grid origin and cell) and their picture
    stairs.json, doors.json    detections (entries in world m, yaw in rad)
    trajectory.txt             camera poses, TUM format
    overview.png               the cloud, floors coloured, stairs boxed, trajectory drawn
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from aerrnav.mapping3d.mapper import Mapper
from aerrnav.mapping3d.stairs import StairDetection
from aerrnav.mapping3d.trajectory import write_tum_trajectory
from numpy.typing import NDArray

log = logging.getLogger(__name__)


class MapFolderError(ValueError):
    """A map folder that lacks a file `aerr-nav view` needs, or holds a malformed one."""


def stair_to_dict(stair: StairDetection) -> dict[str, Any]:
    return {"lower_floor_id": stair.lower_floor_id, "upper_floor_id": stair.upper_floor_id,
            "footprint_xy_m": np.round(stair.footprint_xy_m, 4).tolist(),
            "bottom_entry_xyz_m": stair.bottom_entry_xyz_m, "top_entry_xyz_m": stair.top_entry_xyz_m,
            "bottom_yaw_rad": stair.bottom_yaw_rad, "top_yaw_rad": stair.top_yaw_rad, "rise_m": stair.rise_m,
            "run_m": stair.run_m, "n_treads": stair.n_treads, "z_range_m": list(stair.z_range_m),
            "confidence": stair.confidence}


def export_map(mapper: Mapper, out_dir: str | Path, timestamps_s: NDArray[np.float64] | None = None,
               pictures: bool = True) -> list[Path]:
    """Write every product of a finished mapping run (module docstring); returns the paths."""
    import open3d as o3d
    from aerrnav.mapping3d.view import (
        BUILDING_CUTAWAY,
        render_floor_layers_png,
        render_point_cloud_png,
        write_png,
    )

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    points = np.zeros((0, 3))
    colors = None
    if mapper.tsdf is not None and mapper.tsdf.frames_integrated:
        mesh = mapper.tsdf.mesh()
        o3d.io.write_triangle_mesh(str(out / "mesh.ply"), mesh)  # type: ignore[arg-type]  # open3d 0.20 stubs: PathLike only
        points, colors = mapper.tsdf.point_cloud()
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        if colors is not None:
            cloud.colors = o3d.utility.Vector3dVector(colors / 255.0)
        o3d.io.write_point_cloud(str(out / "cloud.ply"), cloud)  # type: ignore[arg-type]  # open3d 0.20 stubs: PathLike only
        written += [out / "mesh.ply", out / "cloud.ply"]
    floor_ids = mapper.floor_registry.floor_of_points(points[:, 2]) if points.size else np.zeros(0, np.int64)
    np.save(out / "cloud_floor_ids.npy", floor_ids)
    floors = [{"floor_id": f.floor_id, "z_m": f.z_m, "area_m2": f.area_m2} for f in mapper.floors]
    (out / "floors.json").write_text(json.dumps(floors, indent=1))
    (out / "stairs.json").write_text(json.dumps([stair_to_dict(s) for s in mapper.stairs], indent=1))
    doors = []
    T = np.array(mapper.trajectory_T_world_cam) if mapper.trajectory_T_world_cam else np.zeros((0, 4, 4))
    for layers in mapper.map or []:
        doors += [{"floor_id": d.floor_id, "center_xy_m": list(d.center_xy_m), "width_m": d.width_m,
                   "normal_yaw_rad": d.normal_yaw_rad, "confidence": d.confidence} for d in layers.doors]
        arrays = layers.to_arrays()
        np.savez_compressed(out / f"floor_{layers.floor_id}.npz", **arrays, origin_xy_m=np.array(layers.frame.origin_xy_m),
                            cell_m=np.array(layers.frame.cell_m), z_m=np.array(layers.z_m))
        written.append(out / f"floor_{layers.floor_id}.npz")
        if pictures:
            on_floor = np.array([mapper.floor_registry.floor_of_points(np.array([t[2, 3] - 0.3]))[0] == layers.floor_id
                                 for t in T], bool) if len(T) else np.zeros(0, bool)
            image = render_floor_layers_png(
                arrays, layers.frame,
                stairs_xy=[s.footprint_xy_m for s in mapper.stairs if layers.floor_id in (s.lower_floor_id, s.upper_floor_id)],
                doors=[(d.center_xy_m, d.width_m, d.normal_yaw_rad) for d in layers.doors],
                trajectory_xy=T[on_floor, :2, 3] if on_floor.any() else None,
                title=f"floor {layers.floor_id} (z = {layers.z_m:.2f} m)")
            written.append(write_png(out / f"floor_{layers.floor_id}.png", image))
    (out / "doors.json").write_text(json.dumps(doors, indent=1))
    stamps = np.arange(len(T), dtype=float) if timestamps_s is None else np.asarray(timestamps_s, float)[: len(T)]
    write_tum_trajectory(out / "trajectory.txt", stamps, T)
    written += [out / "floors.json", out / "stairs.json", out / "doors.json", out / "trajectory.txt"]
    if pictures and points.shape[0]:
        image = render_point_cloud_png(points, colors, np.maximum(floor_ids, 0), _stair_boxes(mapper.stairs),
                                       T[:, :3, 3] if len(T) else None, BUILDING_CUTAWAY,
                                       [f.z_m for f in sorted(mapper.floors, key=lambda f: f.floor_id)])
        written.append(write_png(out / "overview.png", image))
    return written


def _stair_boxes(stairs: list[StairDetection]) -> list[tuple[NDArray, float, float]]:
    return [(s.footprint_xy_m, s.z_range_m[0] - s.rise_m, s.z_range_m[1] + s.rise_m) for s in stairs]


def load_map_for_view(map_dir: str | Path) -> dict[str, Any]:
    """The cloud, its floor ids, floor heights, stair boxes and trajectory of an exported map."""
    import open3d as o3d
    from aerrnav.mapping3d.trajectory import read_tum_trajectory

    folder = Path(map_dir)
    for name in ("cloud.ply", "floors.json", "stairs.json", "trajectory.txt", "cloud_floor_ids.npy"):
        if not (folder / name).exists():
            raise MapFolderError(f"{folder / name}: missing (write it with `aerr-nav map`)")
    cloud = o3d.io.read_point_cloud(str(folder / "cloud.ply"))  # type: ignore[arg-type]  # open3d 0.20 stubs: PathLike only
    points = np.asarray(cloud.points)
    colors = (np.asarray(cloud.colors) * 255).astype(np.uint8) if cloud.has_colors() else None
    ids_path = folder / "cloud_floor_ids.npy"
    try:
        floor_ids = np.load(ids_path)
    except (OSError, ValueError, EOFError) as error:  # not an .npy file, or a pickled one
        raise MapFolderError(f"{ids_path}: unreadable ({error})") from error
    if floor_ids.shape != (points.shape[0],) or not np.issubdtype(floor_ids.dtype, np.integer):
        raise MapFolderError(f"{ids_path}: {floor_ids.shape} {floor_ids.dtype} ids for {points.shape[0]} points")
    try:
        floors = json.loads((folder / "floors.json").read_text())
        floor_z = [float(f["z_m"]) for f in sorted(floors, key=lambda f: f["floor_id"])]
    except (ValueError, KeyError, TypeError) as error:  # ValueError: JSON, UTF-8 and number errors
        raise MapFolderError(f"{folder / 'floors.json'}: malformed ({error})") from error
    try:
        stairs = json.loads((folder / "stairs.json").read_text())
        boxes = [(np.array(s["footprint_xy_m"], float).reshape(-1, 2), float(s["z_range_m"][0]) - float(s["rise_m"]),
                  float(s["z_range_m"][1]) + float(s["rise_m"])) for s in stairs]
    except (ValueError, KeyError, TypeError, IndexError) as error:
        raise MapFolderError(f"{folder / 'stairs.json'}: malformed ({error})") from error
    _, T = read_tum_trajectory(folder / "trajectory.txt")
    return {"points_world": points, "colors": colors, "floor_index": np.maximum(floor_ids, 0), "stair_boxes": boxes,
            "trajectory_xyz": T[:, :3, 3] if len(T) else None, "floor_z_m": floor_z}
