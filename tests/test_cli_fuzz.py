"""A fuzz test of every command: at least 20 malformed inputs each (missing, empty, random and
truncated files, files of the wrong shape, bad configs, bad option values, unwritable outputs).
Each one ends as exactly one `error:` line (or a usage error), a non-zero exit code and never a
traceback (issue 16). Every input is invalid before any long work starts: the file runs in
seconds. Where a valid input is needed as a base, it is tiny (a 2-triangle floor, a 2-frame
sequence, a 3-point map, a 1-row run) or the real HM3D fixture episodes cut to 3."""

from __future__ import annotations

import builtins
import copy
import gzip
import json
import math
import random
import re
import shlex
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from aerrnav.agent.cli import app
from aerrnav.datasets.habitat_io import goals_key
from aerrnav.datasets.scene import SCENE_SCHEMA_VERSION
from aerrnav.datasets.sequences import SequenceWriter
from aerrnav.mapping3d.frames import T_world_cam_from_pose, intrinsics_from_hfov
from typer.testing import CliRunner, Result

FIXTURE = Path(__file__).parent / "data" / "hm3d_v2_val_mini" / "val_mini"
EPISODES = FIXTURE / "val_mini.json.gz"
SEED = 16

# ---------------------------------------------------------------- inputs, built once


def _noise(n: int, salt: int) -> bytes:
    """Seeded random bytes (never valid UTF-8 JSON, gzip, PLY or PNG at this length)."""
    return random.Random(SEED * 1000 + salt).randbytes(n)


def _gz(path: Path, payload: bytes | str | Any) -> None:
    if not isinstance(payload, bytes | str):
        payload = json.dumps(payload)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(payload.encode() if isinstance(payload, str) else payload))


TINY_PLY = ("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n4 0 0\n4 4 0\n0 4 0\n3 0 1 2\n3 0 2 3\n")


def _flat_episodes() -> dict[str, Any]:
    """The fixture's first scene cut to 3 episodes and 4 view points a goal (loads in milliseconds),
    with the split's category maps: a split file that holds its episodes."""
    split = json.loads(gzip.decompress(EPISODES.read_bytes()))
    shard = json.loads(gzip.decompress((FIXTURE / "content" / "TEEsavR23oF.json.gz").read_bytes()))
    episodes = shard["episodes"][:3]
    keys = {goals_key(e["scene_id"], e["object_category"]) for e in episodes}
    goals = {key: [{**goal, "view_points": goal["view_points"][:4]} for goal in shard["goals_by_category"][key]]
             for key in keys}
    return {**shard, "episodes": episodes, "goals_by_category": goals,
            **{k: v for k, v in split.items() if k != "episodes"}}


def _first(data: dict[str, Any]) -> dict[str, Any]:
    episode: dict[str, Any] = data["episodes"][0]
    return episode


def _first_goals(data: dict[str, Any]) -> list[dict[str, Any]]:
    episode = _first(data)
    goals: list[dict[str, Any]] = data["goals_by_category"][goals_key(episode["scene_id"], episode["object_category"])]
    return goals


def _set(getter: Callable[[dict[str, Any]], Any], key: Any, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(data: dict[str, Any]) -> None:
        getter(data)[key] = value
    return change


def _drop(getter: Callable[[dict[str, Any]], Any], key: str) -> Callable[[dict[str, Any]], None]:
    def change(data: dict[str, Any]) -> None:
        del getter(data)[key]
    return change


def _top(data: dict[str, Any]) -> dict[str, Any]:
    return data


def _info(data: dict[str, Any]) -> dict[str, Any]:
    info: dict[str, Any] = _first(data)["info"]
    return info


def _goal(data: dict[str, Any]) -> dict[str, Any]:
    return _first_goals(data)[0]


def _task_map(data: dict[str, Any]) -> dict[str, Any]:
    mapping: dict[str, Any] = data["category_to_task_category_id"]
    return mapping


def _goal_floors(data: dict[str, Any]) -> None:
    episode = _first(data)
    data["goal_floors_by_category"] = {goals_key(episode["scene_id"], episode["object_category"]): [0]}


def _no_goals(data: dict[str, Any]) -> None:
    data["goals_by_category"] = {}


# Episode files of the wrong shape: one change each to a valid file.
EPISODE_CHANGES: dict[str, Callable[[dict[str, Any]], None]] = {
    "episodes not a list": _set(_top, "episodes", {"0": "episode"}),
    "episode not an object": _set(_top, "episodes", ["episode"]),
    "episode without scene_id": _drop(_first, "scene_id"),
    "episode without episode_id": _drop(_first, "episode_id"),
    "episode without start_position": _drop(_first, "start_position"),
    "episode without start_rotation": _drop(_first, "start_rotation"),
    "episode without info": _drop(_first, "info"),
    "episode without object_category": _drop(_first, "object_category"),
    "episode_id a list": _set(_first, "episode_id", [7]),
    "scene_id a number": _set(_first, "scene_id", 7),
    "start_position of 2 numbers": _set(_first, "start_position", [0.0, 0.0]),
    "start_position of strings": _set(_first, "start_position", ["a", "b", "c"]),
    "start_position NaN": _set(_first, "start_position", [math.nan, 0.0, 0.0]),
    "start_position infinite": _set(_first, "start_position", [0.0, math.inf, 0.0]),
    "start_rotation NaN": _set(_first, "start_rotation", [0.0, math.nan, 0.0, 1.0]),
    "start_rotation a string": _set(_first, "start_rotation", "north"),
    "unknown category": _set(_first, "object_category", "dragon"),
    "info a list": _set(_first, "info", [1]),
    "geodesic_distance a string": _set(_info, "geodesic_distance", "far"),
    "geodesic_distance a bool": _set(_info, "geodesic_distance", True),
    "start_floor a string": _set(_info, "start_floor", "ground"),
    "goals_by_category a list": _set(_top, "goals_by_category", []),
    "goal without position": _drop(_goal, "position"),
    "goal position NaN": _set(_goal, "position", [math.nan, 0.0, 0.0]),
    "goal object_id a string": _set(_goal, "object_id", "ten"),
    "goal view point without agent_state": _set(_goal, "view_points", [{"iou": 1.0}]),
    "goal view point position short": _set(_goal, "view_points", [{"agent_state": {"position": [1.0]}}]),
    "goal floors of the wrong length": _goal_floors,
    "episode without goals": _no_goals,
    "category id a string": _set(_task_map, "chair", "zero"),
    "category map a list": _set(_top, "category_to_task_category_id", ["chair"]),
}

# Episode files that are not episode files at all.
EPISODE_FILES = {
    "missing": "missing.json.gz",
    "empty": "empty.json.gz",
    "random bytes": "random.json.gz",
    "truncated gzip": "truncated.json.gz",
    "gzip of text": "text.json.gz",
    "gzip of non-UTF-8": "latin.json.gz",
    "gzip of a JSON list": "list.json.gz",
    "gzip of a JSON number": "number.json.gz",
    "uncompressed JSON": "plain.json.gz",
    "a directory": "folder.json.gz",
    "split with a corrupt shard": "bad_shard/val.json.gz",
    "split with a disagreeing shard": "disagree/val.json.gz",
}


def _episode_inputs(d: Path) -> None:
    ep = d / "ep"
    ep.mkdir()
    flat = _flat_episodes()
    for k, (name, change) in enumerate(EPISODE_CHANGES.items()):
        data = copy.deepcopy(flat)
        change(data)
        _gz(ep / f"change_{k}.json.gz", data)
        assert data != flat, name
    _gz(ep / "base.json.gz", flat)
    whole = gzip.compress(json.dumps(flat).encode())
    (ep / "empty.json.gz").write_bytes(b"")
    (ep / "random.json.gz").write_bytes(_noise(4096, 1))
    (ep / "truncated.json.gz").write_bytes(whole[: len(whole) // 2])
    _gz(ep / "text.json.gz", "episodes: none")
    _gz(ep / "latin.json.gz", b"\xff\xfe{\xe9}")
    _gz(ep / "list.json.gz", [flat])
    _gz(ep / "number.json.gz", 7)
    (ep / "plain.json.gz").write_text(json.dumps(flat))
    (ep / "folder.json.gz").mkdir()
    split = json.loads(gzip.decompress(EPISODES.read_bytes()))
    _gz(ep / "bad_shard" / "val.json.gz", split)
    (ep / "bad_shard" / "content").mkdir()
    (ep / "bad_shard" / "content" / "X.json.gz").write_bytes(_noise(512, 2))
    _gz(ep / "disagree" / "val.json.gz", split)
    _gz(ep / "disagree" / "content" / "X.json.gz", {**flat, "category_to_task_category_id": {"chair": 99}})


def _episode_file_cases(prefix: str, args: str) -> dict[str, str]:
    """`args` with `{file}`: every broken episode file."""
    cases = {f"{prefix}: {name}": args.replace("{file}", f"{{d}}/ep/{file}") for name, file in EPISODE_FILES.items()}
    cases |= {f"{prefix}: {name}": args.replace("{file}", f"{{d}}/ep/change_{k}.json.gz")
              for k, name in enumerate(EPISODE_CHANGES)}
    return cases


# Config files: the same broken YAML for every command that takes --config, then fields per config.
CONFIG_FILES = {
    "broken.yaml": "{{{",
    "list.yaml": "- 1\n- 2\n",
    "scalar.yaml": "42\n",
    "tab.yaml": "sim:\n\twidth_px: 64\n",
    "unknown_key.yaml": "no_such_key: 1\n",
    "run_agent.yaml": "agent: nosuch\n",
    "run_distance.yaml": "success_distance_m: far\n",
    "run_distance_negative.yaml": "success_distance_m: -1\n",
    "run_sim_width.yaml": "sim:\n  width_px: -64\n",
    "run_sim_scalar.yaml": "sim: 3\n",
    "run_sim_unknown.yaml": "sim:\n  fov: 90\n",
    "run_aerr_unknown.yaml": "agent: aerr\naerr:\n  no_such_field: 1\n",
    "run_aerr_type.yaml": "agent: aerr\naerr: [1, 2]\n",
    "world_floors.yaml": "house:\n  n_floors: three\n",
    "world_floors_reversed.yaml": "house:\n  n_floors: [3, 1]\n",
    "world_floors_zero.yaml": "house:\n  n_floors: [0, 0]\n",
    "world_area_reversed.yaml": "house:\n  floor_area_m2: [200, 60]\n",
    "world_stair_kind.yaml": "house:\n  stair_kinds: [spiral]\n",
    "world_per_scene.yaml": "episodes:\n  episodes_per_scene: 0\n",
    "world_share.yaml": "episodes:\n  inter_floor_share: 1.5\n",
    "world_geodesic_reversed.yaml": "episodes:\n  min_geodesic_m: 30\n  max_geodesic_m: 2\n",
    "world_house_scalar.yaml": "house: 5\n",
    "map_stride.yaml": "stride_px: 0\n",
    "map_depth.yaml": "max_depth_m: -1\n",
    "map_depth_reversed.yaml": "min_depth_m: 8\nmax_depth_m: 2\n",
    "map_height_reversed.yaml": "height_range_m: [10, -7]\n",
    "map_tsdf_unknown.yaml": "tsdf:\n  no_such_field: 1\n",
    "map_slope.yaml": "max_slope_deg: 90\n",
}
COMMON_CONFIGS = ("broken.yaml", "list.yaml", "scalar.yaml", "tab.yaml", "unknown_key.yaml", "random.yaml",
                  "missing.yaml", "folder.yaml")


def _config_inputs(d: Path) -> None:
    cfg = d / "cfg"
    cfg.mkdir()
    for name, text in CONFIG_FILES.items():
        (cfg / name).write_text(text)
    (cfg / "random.yaml").write_bytes(_noise(256, 3))
    (cfg / "folder.yaml").mkdir()


def _config_cases(prefix: str, args: str, own: str) -> dict[str, str]:
    """`args` with `{config}`: the common broken configs and those whose names start with `own`."""
    names = [*COMMON_CONFIGS, *(n for n in CONFIG_FILES if n.startswith(own))]
    return {f"{prefix}: config {name}": args.replace("{config}", f"{{d}}/cfg/{name}") for name in names}


# Meshes: broken files, and a valid 2-triangle floor with broken semantics beside it.
MESH_FILES = {
    "missing.ply": None,
    "empty.ply": b"",
    "random.ply": _noise(2048, 4),
    "random.glb": _noise(2048, 5),
    "random.obj": _noise(2048, 6),
    "header_only.ply": b"ply\nformat ascii 1.0\nend_header\n",
    "cut_short.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nproperty float x\n"
                     b"property float y\nproperty float z\nend_header\n\x00\x01",
    "short_vertex.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n",
    "bad_index.ply": TINY_PLY.replace("3 0 2 3", "3 0 2 9").encode(),
    "nan_vertex.ply": TINY_PLY.replace("4 4 0", "nan 4 0").encode(),
    "points_only.ply": TINY_PLY.split("element face")[0].encode() + b"end_header\n0 0 0\n4 0 0\n4 4 0\n0 4 0\n",
    "garbage.obj": b"v a b c\nf 1 2 3\n",
    "bad_index.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
    "no_faces.obj": b"v 0 0 0\nv 1 0 0\n",
    "cut_short.glb": b"glTF\x02\x00\x00\x00\x00\x10\x00\x00" + _noise(64, 7),
    "empty.gltf": b'{"asset": {"version": "2.0"}}',
    "folder.ply": None,
    "unknown.xyz": b"0 0 0\n1 0 0\n",
}
SIDECARS: dict[str, bytes | Any] = {
    "random": _noise(512, 8),
    "not_json": b"{\"schema_version\": 1,",
    "list": [1, 2],
    "old_schema": {"schema_version": 0},
    "triangles": {"schema_version": SCENE_SCHEMA_VERSION, "n_triangles": 3},
    "instances_list": {"schema_version": SCENE_SCHEMA_VERSION, "instances": [1]},
    "instance_fields": {"schema_version": SCENE_SCHEMA_VERSION, "instances": {"1": {"size": 2}}},
    "runs": {"schema_version": SCENE_SCHEMA_VERSION, "triangle_instance_runs": [[0, 9, 1]]},
    "floors_scalars": {"schema_version": SCENE_SCHEMA_VERSION, "floors": [1]},
    "floor_fields": {"schema_version": SCENE_SCHEMA_VERSION, "floors": [{"height": 1}]},
}


def _mesh_inputs(d: Path) -> None:
    mesh = d / "mesh"
    mesh.mkdir()
    for name, payload in MESH_FILES.items():
        if payload is not None:
            (mesh / name).write_bytes(payload)
    (mesh / "folder.ply").mkdir()
    (mesh / "tiny.ply").write_text(TINY_PLY)
    for name, payload in SIDECARS.items():
        (mesh / f"sc_{name}.ply").write_text(TINY_PLY)
        (mesh / f"sc_{name}.json").write_bytes(payload if isinstance(payload, bytes) else json.dumps(payload).encode())
    (mesh / "semantic.ply").write_text(TINY_PLY)
    (mesh / "semantic.semantic.txt").write_text('HM3D Semantic Annotations\n1,FF0000,"chair"\n')
    (mesh / "semantic_bytes.ply").write_text(TINY_PLY)
    (mesh / "semantic_bytes.semantic.txt").write_bytes(_noise(256, 9))


def _mesh_cases(prefix: str, args: str) -> dict[str, str]:
    """`args` with `{mesh}`: every broken mesh and every broken semantics."""
    names = [*MESH_FILES, *(f"sc_{name}.ply" for name in SIDECARS), "semantic.ply", "semantic_bytes.ply"]
    return {f"{prefix}: mesh {name}": args.replace("{mesh}", f"{{d}}/mesh/{name}") for name in names}


def _bundle_inputs(d: Path) -> None:
    """Scene folders for `episodes generate`: a valid tiny bundle, and folders of broken ones."""
    ok = d / "bundles" / "ok"
    ok.mkdir(parents=True)
    (ok / "tiny.ply").write_text(TINY_PLY)
    (ok / "tiny.json").write_text(json.dumps({"schema_version": SCENE_SCHEMA_VERSION, "n_triangles": 2}))
    for name in ("random.ply", "cut_short.ply", "bad_index.ply"):
        folder = d / "bundles" / name.removesuffix(".ply")
        folder.mkdir()
        (folder / name).write_bytes(MESH_FILES[name] or b"")
        (folder / name).with_suffix(".json").write_text(json.dumps({"schema_version": SCENE_SCHEMA_VERSION}))
    for name in ("random", "old_schema", "triangles", "floors_scalars"):
        folder = d / "bundles" / f"sidecar_{name}"
        folder.mkdir()
        (folder / "tiny.ply").write_text(TINY_PLY)
        payload = SIDECARS[name]
        (folder / "tiny.json").write_bytes(payload if isinstance(payload, bytes) else json.dumps(payload).encode())


# Sequences: a valid 2-frame one, and copies with one file broken.
SEQ_W, SEQ_H = 64, 48


def _sequence_inputs(d: Path) -> None:
    seq = d / "seq"
    ok = seq / "ok"
    K = intrinsics_from_hfov(SEQ_W, SEQ_H, 79.0)
    with SequenceWriter(ok, K, SEQ_W, SEQ_H) as writer:
        for i in range(2):
            rgb = np.full((SEQ_H, SEQ_W, 3), 100 + i, np.uint8)
            writer.write(0.1 * (i + 1), rgb, np.full((SEQ_H, SEQ_W), 2.0, np.float32),
                         T_world_cam_from_pose(np.zeros(3), 0.1 * i, 0.0, 0.88))
    rgb_image = sorted((ok / "rgb").glob("*.png"))[0].relative_to(ok)
    depth_image = sorted((ok / "depth").glob("*.png"))[0].relative_to(ok)

    def variant(name: str, path: str | Path | None = None, content: bytes | str | None = None) -> None:
        target = seq / name
        shutil.copytree(ok, target)
        if path is None:
            return
        file = target / path
        if content is None:
            file.unlink()
        else:
            file.write_bytes(content if isinstance(content, bytes) else content.encode())

    variant("no_rgb_txt", "rgb.txt")
    variant("no_depth_txt", "depth.txt")
    variant("rgb_txt_random", "rgb.txt", _noise(512, 10))
    variant("rgb_txt_three_fields", "rgb.txt", f"0.1 {rgb_image} extra\n")
    variant("rgb_txt_bad_time", "rgb.txt", f"noon {rgb_image}\n")
    variant("rgb_txt_nan_time", "rgb.txt", f"nan {rgb_image}\n")
    variant("rgb_txt_missing_image", "rgb.txt", "0.1 rgb/nowhere.png\n")
    variant("rgb_txt_comments_only", "rgb.txt", "# nothing\n")
    variant("depth_txt_empty", "depth.txt", "")
    variant("no_association", "depth.txt", f"500.0 {depth_image}\n")
    variant("intrinsics_not_json", "intrinsics.json", "{\"K\": ")
    variant("intrinsics_random", "intrinsics.json", _noise(256, 11))
    variant("intrinsics_list", "intrinsics.json", "[1, 2]")
    variant("intrinsics_no_k", "intrinsics.json", json.dumps({"width_px": SEQ_W, "height_px": SEQ_H, "depth_scale": 5000}))
    variant("intrinsics_k_2x2", "intrinsics.json",
            json.dumps({"width_px": SEQ_W, "height_px": SEQ_H, "K": [[1, 0], [0, 1]], "depth_scale": 5000}))
    variant("intrinsics_negative_scale", "intrinsics.json",
            json.dumps({"width_px": SEQ_W, "height_px": SEQ_H, "K": K.tolist(), "depth_scale": -1}))
    variant("intrinsics_size_string", "intrinsics.json",
            json.dumps({"width_px": "wide", "height_px": SEQ_H, "K": K.tolist(), "depth_scale": 5000}))
    variant("groundtruth_seven", "groundtruth.txt", "0.1 0 0 0 0 0 1\n")
    variant("groundtruth_word", "groundtruth.txt", "0.1 0 0 zero 0 0 0 1\n")
    variant("groundtruth_nan", "groundtruth.txt", "0.1 0 0 nan 0 0 0 1\n")
    variant("groundtruth_zero_quaternion", "groundtruth.txt", "0.1 0 0 0 0 0 0 0\n")
    variant("groundtruth_random", "groundtruth.txt", _noise(512, 12))
    variant("rgb_image_random", rgb_image, _noise(512, 13))
    variant("depth_image_8bit", depth_image, cv2.imencode(".png", np.zeros((SEQ_H, SEQ_W), np.uint8))[1].tobytes())
    variant("depth_image_small", depth_image, cv2.imencode(".png", np.zeros((4, 4), np.uint16))[1].tobytes())


SEQUENCES = ("no_rgb_txt", "no_depth_txt", "rgb_txt_random", "rgb_txt_three_fields", "rgb_txt_bad_time",
             "rgb_txt_nan_time", "rgb_txt_missing_image", "rgb_txt_comments_only", "depth_txt_empty", "no_association",
             "intrinsics_not_json", "intrinsics_random", "intrinsics_list", "intrinsics_no_k", "intrinsics_k_2x2",
             "intrinsics_negative_scale", "intrinsics_size_string", "groundtruth_seven", "groundtruth_word",
             "groundtruth_nan", "groundtruth_zero_quaternion", "groundtruth_random", "rgb_image_random",
             "depth_image_8bit", "depth_image_small")


# Map folders (what `aerr-nav map` writes and `view` reads): a valid tiny one, and broken copies.
MAP_FILES = ("cloud.ply", "floors.json", "stairs.json", "trajectory.txt", "cloud_floor_ids.npy")


def _map_inputs(d: Path) -> None:
    import open3d as o3d

    maps = d / "maps"
    ok = maps / "ok"
    ok.mkdir(parents=True)
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    o3d.io.write_point_cloud(ok / "cloud.ply", o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)))
    np.save(ok / "cloud_floor_ids.npy", np.zeros(3, np.int64))
    (ok / "floors.json").write_text(json.dumps([{"floor_id": 0, "z_m": 0.0, "area_m2": 1.0}]))
    (ok / "stairs.json").write_text("[]")
    (ok / "trajectory.txt").write_text("# timestamp tx ty tz qx qy qz qw\n0.0 0 0 1 0 0 0 1\n")

    def variant(name: str, file: str, content: bytes | str | None) -> None:
        shutil.copytree(ok, maps / name)
        if content is None:
            (maps / name / file).unlink()
        else:
            (maps / name / file).write_bytes(content if isinstance(content, bytes) else content.encode())

    for file in MAP_FILES:
        variant(f"no_{file}", file, None)
    variant("cloud_random", "cloud.ply", _noise(512, 14))
    variant("ids_random", "cloud_floor_ids.npy", _noise(512, 15))
    np.save(maps / "ids.npy", np.zeros(5, np.int64))
    variant("ids_count", "cloud_floor_ids.npy", (maps / "ids.npy").read_bytes())
    np.save(maps / "ids2d.npy", np.zeros((3, 2), np.int64))
    variant("ids_2d", "cloud_floor_ids.npy", (maps / "ids2d.npy").read_bytes())
    variant("floors_not_json", "floors.json", "[{")
    variant("floors_random", "floors.json", _noise(512, 16))
    variant("floors_object", "floors.json", json.dumps({"floor_id": 0}))
    variant("floors_no_z", "floors.json", json.dumps([{"floor_id": 0}]))
    variant("floors_z_string", "floors.json", json.dumps([{"floor_id": 0, "z_m": "ground"}]))
    variant("stairs_number", "stairs.json", "5")
    variant("stairs_no_rise", "stairs.json", json.dumps([{"footprint_xy_m": [[0, 0], [1, 0], [1, 1]], "z_range_m": [0, 1]}]))
    variant("stairs_range_string", "stairs.json",
            json.dumps([{"footprint_xy_m": [[0, 0], [1, 0], [1, 1]], "z_range_m": "low", "rise_m": 0.2}]))
    variant("trajectory_short", "trajectory.txt", "0.0 0 0 1\n")
    variant("trajectory_random", "trajectory.txt", _noise(512, 17))
    variant("trajectory_nan", "trajectory.txt", "0.0 0 0 nan 0 0 0 1\n")


MAPS = (*(f"no_{file}" for file in MAP_FILES), "cloud_random", "ids_random", "ids_count", "ids_2d", "floors_not_json",
        "floors_random", "floors_object", "floors_no_z", "floors_z_string", "stairs_number", "stairs_no_rise",
        "stairs_range_string", "trajectory_short", "trajectory_random", "trajectory_nan")


# Run folders (what `aerr-nav run` writes and `report` reads).
GOOD_ROW = {"episode_id": "1", "scene_id": "a.ply", "object_category": "chair", "success": True, "spl": 0.5,
            "soft_spl": 0.6, "distance_to_goal_m": 0.05, "path_length_m": 4.0, "steps": 20, "floors_visited": 1,
            "inter_floor": False, "geodesic_distance_m": 2.0, "success_distance_m": 0.1, "stop_called": True}


def _run_inputs(d: Path) -> None:
    runs = d / "runs"
    runs.mkdir()
    rows: dict[str, bytes | str] = {
        "ok": json.dumps(GOOD_ROW) + "\n",
        "empty": "",
        "random": _noise(1024, 18),
        "garbage_lines": "not json\n{\n",
        "list_rows": "[1, 2]\n",
        "string_rows": "\"row\"\n",
        "missing_keys": json.dumps({"episode_id": "1"}) + "\n",
        "steps_word": json.dumps({**GOOD_ROW, "steps": "many"}) + "\n",
        "spl_word": json.dumps({**GOOD_ROW, "spl": "half"}) + "\n",
    }
    for name, content in rows.items():
        (runs / name).mkdir()
        (runs / name / "episodes.jsonl").write_bytes(content if isinstance(content, bytes) else content.encode())
    (runs / "ok" / "config.yaml").write_text("agent: oracle\n")
    (runs / "config_only").mkdir()
    (runs / "config_only" / "config.yaml").write_text("agent: oracle\n")
    (runs / "results_folder" / "episodes.jsonl").mkdir(parents=True)


@pytest.fixture(scope="module")
def d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz")
    (root / "file.txt").write_text("a regular file\n")
    (root / "empty_dir").mkdir()
    for build in (_episode_inputs, _config_inputs, _mesh_inputs, _bundle_inputs, _sequence_inputs, _map_inputs,
                  _run_inputs):
        build(root)
    results = root / "results" / "trajectories"
    results.mkdir(parents=True)
    (results / "random.npy").write_bytes(_noise(256, 19))
    np.save(results / "flat.npy", np.zeros(5))
    np.save(results / "nan.npy", np.full((4, 3), np.nan))
    return root


# ---------------------------------------------------------------- the cases, per command

CASES: dict[str, dict[str, str]] = {}

CASES["episodes info"] = {
    **_episode_file_cases("episodes info", "episodes info {file}"),
    "episodes info: no file": "episodes info",
    "episodes info: two files": "episodes info {ep} {ep}",
}

_RUN = "run --episodes {ep} --out {o}/run"
CASES["run"] = {
    **_episode_file_cases("run", "run --episodes {file} --out {o}/run"),
    **_config_cases("run", _RUN + " --config {config}", "run_"),
    "run: unknown agent": _RUN + " --agent nosuch",
    "run: empty agent": _RUN + " --agent ''",
    "run: success distance negative": _RUN + " --success-distance -1",
    "run: success distance zero": _RUN + " --success-distance 0",
    "run: success distance NaN": _RUN + " --success-distance nan",
    "run: success distance a word": _RUN + " --success-distance far",
    "run: limit negative": _RUN + " --limit -1",
    "run: limit a word": _RUN + " --limit all",
    "run: workers zero": _RUN + " --workers 0",
    "run: workers a word": _RUN + " --workers many",
    "run: video negative": _RUN + " --video -1",
    "run: out a regular file": "run --episodes {ep} --out {d}/file.txt",
    "run: out under a regular file": "run --episodes {ep} --out {d}/file.txt/run",
    "run: scenes a regular file": _RUN + " --scenes {d}/file.txt",
    "run: scenes missing": _RUN + " --scenes {d}/no_such_scenes",
    "run: no episodes option": "run --out {o}/run",
    "run: unknown option": _RUN + " --fast",
}

_ABLATE = "ablate --episodes {ep} --scenes {d}/empty_dir --out {o}/ablate"
CASES["ablate"] = {
    **_episode_file_cases("ablate", "ablate --episodes {file} --scenes {d}/empty_dir --out {o}/ablate"),
    **_config_cases("ablate", _ABLATE + " --config {config}", "run_distance"),
    "ablate: unknown preset": _ABLATE + " --presets aerr,nosuch",
    "ablate: oracle is no preset": _ABLATE + " --presets oracle",
    "ablate: no presets": _ABLATE + " --presets ,",
    "ablate: success distance negative": _ABLATE + " --success-distance -0.5",
    "ablate: success distance NaN": _ABLATE + " --success-distance nan",
    "ablate: limit negative": _ABLATE + " --limit -3",
    "ablate: limit a word": _ABLATE + " --limit few",
    "ablate: out a regular file": "ablate --episodes {ep} --scenes {d}/empty_dir --out {d}/file.txt",
    "ablate: scenes a regular file": "ablate --episodes {ep} --scenes {d}/file.txt --out {o}/ablate",
    "ablate: scenes missing": "ablate --episodes {ep} --scenes {d}/no_such_scenes --out {o}/ablate",
    "ablate: no scenes option": "ablate --episodes {ep} --out {o}/ablate",
}

_RENDER = "render --scene {d}/mesh/tiny.ply --x 1 --y 1 --out {o}/render"
CASES["render"] = {
    **_mesh_cases("render", "render --scene {mesh} --x 1 --y 1 --out {o}/render"),
    **_config_cases("render", _RENDER + " --config {config}", "run_sim"),
    "render: x NaN": "render --scene {d}/mesh/tiny.ply --x nan --y 1 --out {o}/render",
    "render: y infinite": "render --scene {d}/mesh/tiny.ply --x 1 --y inf --out {o}/render",
    "render: z NaN": _RENDER + " --z nan",
    "render: yaw NaN": _RENDER + " --yaw-deg nan",
    "render: pitch infinite": _RENDER + " --pitch-deg -inf",
    "render: x a word": "render --scene {d}/mesh/tiny.ply --x left --y 1 --out {o}/render",
    "render: no y": "render --scene {d}/mesh/tiny.ply --x 1 --out {o}/render",
    "render: out a regular file": "render --scene {d}/mesh/tiny.ply --x 1 --y 1 --out {d}/file.txt",
    "render: out under a regular file": "render --scene {d}/mesh/tiny.ply --x 1 --y 1 --out {d}/file.txt/r",
}

_TOPDOWN = "topdown --scene {d}/mesh/tiny.ply --out {o}/top.png"
CASES["topdown"] = {
    **_mesh_cases("topdown", "topdown --scene {mesh} --out {o}/top.png"),
    "topdown: no saved trajectory": _TOPDOWN + " --results {d}/results --episode nosuch",
    "topdown: results a regular file": _TOPDOWN + " --results {d}/file.txt --episode 1",
    "topdown: trajectory random bytes": _TOPDOWN + " --results {d}/results --episode random",
    "topdown: trajectory flat": _TOPDOWN + " --results {d}/results --episode flat",
    "topdown: trajectory NaN": _TOPDOWN + " --results {d}/results --episode nan",
    "topdown: out a folder": "topdown --scene {d}/mesh/tiny.ply --out {d}/empty_dir",
    "topdown: out under a regular file": "topdown --scene {d}/mesh/tiny.ply --out {d}/file.txt/top.png",
    "topdown: out not a picture": "topdown --scene {d}/mesh/tiny.ply --out {o}/top.nosuch",
    "topdown: no out": "topdown --scene {d}/mesh/tiny.ply",
}

_RECORD = "record --scene {d}/mesh/tiny.ply --out {o}/rec"
CASES["record"] = {
    **{f"record: mesh {name}": f"record --scene {{d}}/mesh/{name} --out {{o}}/rec"
       for name in ("missing.ply", "empty.ply", "random.ply", "random.glb", "random.obj", "cut_short.ply",
                    "bad_index.ply", "nan_vertex.ply", "cut_short.glb", "folder.ply", "sc_random.ply",
                    "sc_triangles.ply")},
    **{f"record: floors {text!r}": f"record --out {{o}}/rec --floors {shlex.quote(text)}"
       for text in ("two", "0", "3-1", "-1", "", "1-2-3", "1.5", "1-", "0-2")},
    "record: steps zero": _RECORD + " --steps 0",
    "record: steps negative": _RECORD + " --steps -10",
    "record: steps a word": _RECORD + " --steps lots",
    "record: width zero": _RECORD + " --width 0",
    "record: height negative": _RECORD + " --height -480",
    "record: width a word": _RECORD + " --width wide",
    "record: seed a word": _RECORD + " --seed lucky",
    "record: out a regular file": "record --scene {d}/mesh/tiny.ply --out {d}/file.txt",
    "record: out under a regular file": "record --scene {d}/mesh/tiny.ply --out {d}/file.txt/rec",
    "record: out holds a sequence": "record --scene {d}/mesh/tiny.ply --out {d}/seq/ok",
    "record: no out": "record --scene {d}/mesh/tiny.ply",
}

_SCENES = "scenes generate --out {o}/scenes"
CASES["scenes generate"] = {
    **_config_cases("scenes generate", _SCENES + " --config {config}", "world_"),
    **{f"scenes generate: floors {text!r}": f"{_SCENES} --floors {shlex.quote(text)}"
       for text in ("three", "0", "3-1", "-2", "", "1-2-3", "2.5", "-", "0-0")},
    "scenes generate: count zero": _SCENES + " --count 0",
    "scenes generate: count negative": _SCENES + " --count -2",
    "scenes generate: count a word": _SCENES + " --count few",
    "scenes generate: seed a word": _SCENES + " --seed lucky",
    "scenes generate: out a regular file": "scenes generate --out {d}/file.txt",
    "scenes generate: out under a regular file": "scenes generate --out {d}/file.txt/scenes",
    "scenes generate: no out": "scenes generate --count 1",
}

_EPGEN = "episodes generate --scenes {d}/bundles/ok --out {o}/ep/val.json.gz"
CASES["episodes generate"] = {
    **_config_cases("episodes generate", _EPGEN + " --config {config}", "world_"),
    "episodes generate: per scene zero": _EPGEN + " --per-scene 0",
    "episodes generate: per scene negative": _EPGEN + " --per-scene -4",
    "episodes generate: per scene a word": _EPGEN + " --per-scene some",
    "episodes generate: share above 1": _EPGEN + " --inter-floor-share 1.5",
    "episodes generate: share negative": _EPGEN + " --inter-floor-share -0.1",
    "episodes generate: share NaN": _EPGEN + " --inter-floor-share nan",
    "episodes generate: share a word": _EPGEN + " --inter-floor-share half",
    "episodes generate: seed a word": _EPGEN + " --seed lucky",
    "episodes generate: scenes missing": "episodes generate --scenes {d}/no_such --out {o}/ep/val.json.gz",
    "episodes generate: scenes a regular file": "episodes generate --scenes {d}/file.txt --out {o}/ep/val.json.gz",
    "episodes generate: scenes empty": "episodes generate --scenes {d}/empty_dir --out {o}/ep/val.json.gz",
    **{f"episodes generate: bundle {name}": f"episodes generate --scenes {{d}}/bundles/{name} --out {{o}}/ep/val.json.gz"
       for name in ("random", "cut_short", "bad_index", "sidecar_random", "sidecar_old_schema", "sidecar_triangles",
                    "sidecar_floors_scalars")},
    "episodes generate: no out": "episodes generate --scenes {d}/bundles/ok",
}

_MAP = "map {d}/seq/ok --out {o}/map"
CASES["map"] = {
    **{f"map: sequence {name}": f"map {{d}}/seq/{name} --out {{o}}/map" for name in SEQUENCES},
    **_config_cases("map", _MAP + " --config {config}", "map_"),
    "map: sequence missing": "map {d}/seq/no_such --out {o}/map",
    "map: sequence a regular file": "map {d}/file.txt --out {o}/map",
    "map: sequence empty": "map {d}/empty_dir --out {o}/map",
    "map: limit zero": _MAP + " --limit 0",
    "map: limit negative": _MAP + " --limit -5",
    "map: limit a word": _MAP + " --limit all",
    "map: out a regular file": "map {d}/seq/ok --out {d}/file.txt",
    "map: out under a regular file": "map {d}/seq/ok --out {d}/file.txt/map",
    "map: no sequence": "map --out {o}/map",
}

CASES["view"] = {
    **{f"view: map {name}": f"view {{d}}/maps/{name} --png {{o}}/view.png" for name in MAPS},
    "view: folder missing": "view {d}/maps/no_such --png {o}/view.png",
    "view: folder a regular file": "view {d}/file.txt --png {o}/view.png",
    "view: folder empty": "view {d}/empty_dir --png {o}/view.png",
    "view: png a folder": "view {d}/maps/ok --png {d}/empty_dir",
    "view: png under a regular file": "view {d}/maps/ok --png {d}/file.txt/view.png",
    "view: png not a picture": "view {d}/maps/ok --png {o}/view.nosuch",
    "view: no folder": "view --png {o}/view.png",
}

CASES["report"] = {
    **{f"report: run {name}": f"report {{d}}/runs/{name} --out {{o}}/report"
       for name in ("empty", "random", "garbage_lines", "list_rows", "string_rows", "missing_keys", "steps_word",
                    "spl_word", "config_only", "results_folder")},
    "report: run missing": "report {d}/runs/no_such --out {o}/report",
    "report: run a regular file": "report {d}/file.txt --out {o}/report",
    "report: folder without episodes.jsonl": "report {d}/empty_dir --out {o}/report",
    "report: run given twice": "report {d}/runs/ok {d}/runs/ok --out {o}/report",
    "report: second run broken": "report {d}/runs/ok {d}/runs/random --out {o}/report",
    **{f"report: distance bins {text!r}": f"report {{d}}/runs/ok --out {{o}}/report --distance-bins {shlex.quote(text)}"
       for text in ("", "a,b", "3,1", "-1,2", "nan", "0,inf", "1,1", ",,")},
    "report: out a regular file": "report {d}/runs/ok --out {d}/file.txt",
    "report: out under a regular file": "report {d}/runs/ok --out {d}/file.txt/report",
    "report: no run folders": "report --out {o}/report",
}

_DEMO = "demo --out {o}/demo"
CASES["demo"] = {
    "demo: episodes zero": _DEMO + " --episodes 0",
    "demo: episodes negative": _DEMO + " --episodes -1",
    "demo: episodes a word": _DEMO + " --episodes six",
    "demo: episodes a fraction": _DEMO + " --episodes 1.5",
    "demo: episodes empty": _DEMO + " --episodes ''",
    "demo: episodes in hex": _DEMO + " --episodes 0x6",
    "demo: episodes NaN": _DEMO + " --episodes nan",
    "demo: video negative": _DEMO + " --video -1",
    "demo: video a word": _DEMO + " --video one",
    "demo: video a fraction": _DEMO + " --video 0.5",
    "demo: video empty": _DEMO + " --video ''",
    "demo: seed a word": _DEMO + " --seed lucky",
    "demo: seed a fraction": _DEMO + " --seed 0.5",
    "demo: seed empty": _DEMO + " --seed ''",
    "demo: seed NaN": _DEMO + " --seed nan",
    "demo: seed in exponent form": _DEMO + " --seed 1e3",
    "demo: out a regular file": "demo --out {d}/file.txt",
    "demo: out under a regular file": "demo --out {d}/file.txt/demo",
    "demo: unknown option": _DEMO + " --fast",
    "demo: extra argument": _DEMO + " now",
    "demo: episodes=-3": _DEMO + " --episodes=-3",
    "demo: video=x": _DEMO + " --video=x",
}

ALL = {case: args for cases in CASES.values() for case, args in cases.items()}

# An error line that is a bare Python exception type: an error no loader or validator anticipated.
_TYPED = re.compile(r"error: (\w+): ")


def _clean_failure(result: Result) -> None:
    output = result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in output, output
    assert result.exit_code != 0, output
    if result.exit_code == 2 and "Usage:" in output:  # click's usage errors are clean
        return
    lines = [line for line in output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, output
    typed = _TYPED.match(lines[0])
    name = typed.group(1) if typed else ""
    builtin = getattr(builtins, name, None)
    unanticipated = ((isinstance(builtin, type) and issubclass(builtin, Exception) and not issubclass(builtin, OSError))
                     or name in ("ValidationError", "error"))
    assert not unanticipated, lines[0]


def test_every_command_gets_20_malformed_inputs() -> None:
    commands = {"scenes generate", "episodes generate", "episodes info", "run", "ablate", "render", "topdown",
                "record", "map", "view", "report", "demo"}
    assert set(CASES) == commands
    for command, cases in CASES.items():
        assert len(cases) >= 20, command
        assert all(case.startswith(f"{command}: ") for case in cases), command
        assert len(set(cases.values())) == len(cases), command


@pytest.mark.parametrize("args", list(ALL.values()), ids=list(ALL))
def test_malformed_input_fails_fast_with_one_error_line(d: Path, tmp_path: Path, args: str) -> None:
    result = CliRunner().invoke(app, shlex.split(args.format(d=d, o=tmp_path, ep=d / "ep" / "base.json.gz")))
    _clean_failure(result)
