"""Read and write ObjectNav episodes in Habitat's ObjectNav v1 json.gz schema.

Layout (REFERENCE.md, "Episode files"): a split file `<split>.json.gz` holding the
category maps and usually no episodes, plus one shard per scene `content/<scene>.json.gz`
holding `episodes` and `goals_by_category` keyed `f"{basename(scene_id)}_{category}"`.
Files are Habitat y-up (metres, quaternions [x, y, z, w]); everything returned is in our
z-up world frame, converted only through `mapping3d.frames`.

Our own fields live where habitat-lab ignores them: `start_floor`, `goal_floor`,
`inter_floor` and `Episode.info_extra` inside each episode's `info` dict (JSON values),
goal floors in the shard's top-level `goal_floors_by_category` (lists parallel to
`goals_by_category`). Positions round-trip exactly; yaws to about 1e-15 rad, wrapped to
(-pi, pi].

`info` is free-form in Habitat: keys other than the ones above are kept in `info_extra`, and
`euclidean_distance` may be null or absent (NaN here, null when written back).
"""

from __future__ import annotations

import gzip
import json
import logging
import math
import os
import tempfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from aerrnav.datasets.episode import Episode, EpisodeSet, ObjectGoal, ViewPoint
from aerrnav.mapping3d.frames import (
    points_hab_from_world,
    points_world_from_hab,
    quat_hab_from_yaw_world,
    yaw_world_from_quat_hab,
)

logger = logging.getLogger(__name__)

GOAL_FLOORS_KEY = "goal_floors_by_category"
_FLOOR_KEYS = ("start_floor", "goal_floor", "inter_floor")
_HAB_INFO_KEYS = ("geodesic_distance", "euclidean_distance", "closest_goal_object_id")
_RESERVED_INFO_KEYS = frozenset((*_HAB_INFO_KEYS, *_FLOOR_KEYS))
_MAP_KEYS = ("category_to_task_category_id", "category_to_scene_annotation_category_id")


class EpisodeFileError(ValueError):
    """An episode file that is missing, unreadable or off-schema; names the file and the field."""

    def __init__(self, path: Path | str, field: str, problem: str) -> None:
        super().__init__(path, field, problem)
        self.path, self.field, self.problem = Path(path), field, problem

    def __str__(self) -> str:
        return f"{self.path}: {self.field}: {self.problem}" if self.field else f"{self.path}: {self.problem}"


class _FieldError(Exception):
    """Raised by the parsing helpers; turned into EpisodeFileError once the file is known."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(field, problem)
        self.field, self.problem = field, problem


def goals_key(scene_id: str, object_category: str) -> str:
    """Habitat's `goals_by_category` key, e.g. 'TEEsavR23oF.basis.glb_chair'."""
    return f"{os.path.basename(scene_id)}_{object_category}"


def scene_stem(scene_id: str) -> str:
    """Shard name of a scene: its basename without extensions ('a/X.basis.glb' -> 'X')."""
    return os.path.basename(scene_id).split(".")[0]


# ---------------------------------------------------------------- parsing helpers (pure)


def _sub(field: str, key: str) -> str:
    return f"{field}.{key}" if field else key


def _check(value: Any, kind: Any, field: str) -> Any:
    """`value` if it is a `kind` (float accepts ints and returns a float; JSON true is no int)."""
    ok = isinstance(value, int | float) if kind is float else isinstance(value, kind)
    if not ok or (kind is not bool and isinstance(value, bool)):
        raise _FieldError(field, f"expected {getattr(kind, '__name__', kind)}, got {type(value).__name__}")
    return float(value) if kind is float else value


def _req(obj: dict[str, Any], key: str, field: str, kind: Any) -> Any:
    if key not in obj:
        raise _FieldError(_sub(field, key), "missing key")
    return _check(obj[key], kind, _sub(field, key))


def _opt(obj: dict[str, Any], key: str, field: str, kind: Any, default: Any = None) -> Any:
    value = obj.get(key)
    return default if value is None else _check(value, kind, _sub(field, key))


def _vec(obj: dict[str, Any], key: str, field: str, n: int) -> list[float]:
    if key not in obj:
        raise _FieldError(_sub(field, key), "missing key")
    value = obj[key]
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise _FieldError(_sub(field, key), f"expected {n} numbers, got {json.dumps(value)[:60]}")
    if not all(math.isfinite(v) for v in value):
        raise _FieldError(_sub(field, key), f"not finite: {json.dumps(value)[:60]}")
    return [float(v) for v in value]


def _xyz_world(xyz_hab: list[float]) -> tuple[float, float, float]:
    x, y, z = points_world_from_hab(np.asarray(xyz_hab, dtype=float)).tolist()
    return (x, y, z)


def _category_map(data: dict[str, Any], key: str) -> dict[str, int]:
    raw = _opt(data, key, "", dict, {})
    return {name: _check(idx, int, f"{key}[{name!r}]") for name, idx in raw.items()}


def _merge_maps(into: dict[str, int], new: dict[str, int], key: str) -> None:
    for name, idx in new.items():
        if into.setdefault(name, idx) != idx:
            raise _FieldError(f"{key}[{name!r}]", f"id {idx} disagrees with the split file's {into[name]}")


def _view_point(raw: Any, field: str) -> ViewPoint:
    state = _req(_check(raw, dict, field), "agent_state", field, dict)
    sfield = f"{field}.agent_state"
    rotation = None if state.get("rotation") is None else _vec(state, "rotation", sfield, 4)
    return ViewPoint(
        xyz_world=_xyz_world(_vec(state, "position", sfield, 3)),
        yaw_rad=0.0 if rotation is None else yaw_world_from_quat_hab(rotation),
        iou=_opt(raw, "iou", field, float, 0.0),
    )


def _goal(raw: Any, field: str, floor: Any) -> ObjectGoal:
    raw = _check(raw, dict, field)
    view_points = _opt(raw, "view_points", field, list, [])
    return ObjectGoal(
        object_id=_req(raw, "object_id", field, int),
        object_category=_req(raw, "object_category", field, str),
        position_world=_xyz_world(_vec(raw, "position", field, 3)),
        view_points=tuple(_view_point(vp, f"{field}.view_points[{i}]") for i, vp in enumerate(view_points)),
        object_name=_opt(raw, "object_name", field, str, ""),
        floor=floor,
    )


def _goal_list(raw: Any, field: str, floors: Any) -> tuple[ObjectGoal, ...]:
    raw = _check(raw, list, field)
    floors_field = field.replace("goals_by_category", GOAL_FLOORS_KEY)
    floors = [None] * len(raw) if floors is None else floors
    if not isinstance(floors, list) or len(floors) != len(raw):
        raise _FieldError(floors_field, f"expected a list of {len(raw)} floors")
    floors = [None if f is None else _check(f, int, f"{floors_field}[{i}]") for i, f in enumerate(floors)]
    return tuple(_goal(g, f"{field}[{i}]", f) for i, (g, f) in enumerate(zip(raw, floors, strict=True)))


def _episode(raw: Any, field: str, goals_by_key: dict[str, Any], categories: dict[str, int]) -> Episode:
    raw = _check(raw, dict, field)
    scene_id = _req(raw, "scene_id", field, str)
    category = _req(raw, "object_category", field, str)
    if category not in categories:
        raise _FieldError(f"{field}.object_category", f"unknown category {category!r}")
    episode_id = _req(raw, "episode_id", field, str | int)  # older files use ints
    info = _req(raw, "info", field, dict)
    ifield = f"{field}.info"
    key = goals_key(scene_id, category)
    goals = goals_by_key.get(key) or _goal_list(raw.get("goals", []), f"{field}.goals", None)
    if not goals:
        raise _FieldError(f"{field}.goals", f"empty, and {key!r} is not in goals_by_category")
    return Episode(
        episode_id=str(episode_id),
        scene_id=scene_id,
        start_xyz_world=_xyz_world(_vec(raw, "start_position", field, 3)),
        start_yaw_rad=yaw_world_from_quat_hab(_vec(raw, "start_rotation", field, 4)),
        object_category=category,
        goals=goals,
        geodesic_distance_m=_req(info, "geodesic_distance", ifield, float),
        euclidean_distance_m=_opt(info, "euclidean_distance", ifield, float, math.nan),  # null/absent: unknown
        closest_goal_object_id=_opt(info, "closest_goal_object_id", ifield, int),
        scene_dataset_config=_opt(raw, "scene_dataset_config", field, str, ""),
        start_floor=_opt(info, "start_floor", ifield, int),
        goal_floor=_opt(info, "goal_floor", ifield, int),
        inter_floor=_opt(info, "inter_floor", ifield, bool),
        info_extra={k: v for k, v in info.items() if k not in _RESERVED_INFO_KEYS},
    )


def _episodes_of(data: dict[str, Any], categories: dict[str, int]) -> list[Episode]:
    raw_episodes = _req(data, "episodes", "", list)
    floors = _opt(data, GOAL_FLOORS_KEY, "", dict, {})
    goals_by_key = {
        key: _goal_list(goals, f"goals_by_category[{key!r}]", floors.get(key))
        for key, goals in _opt(data, "goals_by_category", "", dict, {}).items()
    }
    return [_episode(e, f"episodes[{i}]", goals_by_key, categories) for i, e in enumerate(raw_episodes)]


# ---------------------------------------------------------------- files


def _read_json_gz(path: Path) -> dict[str, Any]:
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError as e:
        raise EpisodeFileError(path, "", "file not found") from e
    except (OSError, EOFError, zlib.error, ValueError) as e:  # ValueError covers JSON and UTF-8 errors
        raise EpisodeFileError(path, "", f"not a readable gzip JSON file ({e})") from e
    if not isinstance(data, dict):
        raise EpisodeFileError(path, "", f"top level is {type(data).__name__}, expected an object")
    return data


def load_episode_set(split_path: str | Path) -> EpisodeSet:
    """Load a split (and, if it holds no episodes, every `content/*.json.gz` by name) in our frame.

    Raises EpisodeFileError naming the file and field on any missing or malformed input.
    """
    split_path = Path(split_path)
    data = _read_json_gz(split_path)
    try:
        maps = {key: _category_map(data, key) for key in _MAP_KEYS}
        has_episodes = bool(_req(data, "episodes", "", list))
        episodes = _episodes_of(data, maps[_MAP_KEYS[0]]) if has_episodes else []
    except _FieldError as e:
        raise EpisodeFileError(split_path, e.field, e.problem) from None
    shards = [] if has_episodes else sorted((split_path.parent / "content").glob("*.json.gz"))
    for shard in shards:
        shard_data = _read_json_gz(shard)
        try:
            for key in _MAP_KEYS:
                _merge_maps(maps[key], _category_map(shard_data, key), key)
            episodes.extend(_episodes_of(shard_data, maps[_MAP_KEYS[0]]))
        except _FieldError as e:
            raise EpisodeFileError(shard, e.field, e.problem) from None
    if not episodes:
        logger.warning("%s: no episodes (split file and %d shards)", split_path, len(shards))
    logger.info("loaded %d episodes from %s (%d shards)", len(episodes), split_path, len(shards))
    return EpisodeSet(episodes, maps[_MAP_KEYS[0]], maps[_MAP_KEYS[1]])


def _hab_xyz(xyz_world: tuple[float, float, float]) -> list[float]:
    return [float(v) for v in points_hab_from_world(np.asarray(xyz_world, dtype=float)).tolist()]


def _goal_json(goal: ObjectGoal) -> dict[str, Any]:
    view_points = [
        {
            "agent_state": {
                "position": _hab_xyz(vp.xyz_world),
                "rotation": quat_hab_from_yaw_world(vp.yaw_rad),
            },
            "iou": float(vp.iou),
        }
        for vp in goal.view_points
    ]
    return {
        "position": _hab_xyz(goal.position_world),
        "radius": None,
        "object_id": int(goal.object_id),
        "object_name": goal.object_name,
        "object_name_id": None,
        "object_category": goal.object_category,
        "room_id": None,
        "room_name": None,
        "view_points": view_points,
    }


def _episode_json(ep: Episode, path: Path, field: str) -> dict[str, Any]:
    clash = sorted(_RESERVED_INFO_KEYS & ep.info_extra.keys())
    if clash:
        raise EpisodeFileError(path, f"{field}.info_extra", f"keys {clash} are reserved")
    euclidean = None if math.isnan(ep.euclidean_distance_m) else float(ep.euclidean_distance_m)
    hab_info = (float(ep.geodesic_distance_m), euclidean, ep.closest_goal_object_id)
    info = dict(zip(_HAB_INFO_KEYS, hab_info, strict=True))
    info.update({k: getattr(ep, k) for k in _FLOOR_KEYS if getattr(ep, k) is not None})
    info.update(ep.info_extra)
    try:
        json.dumps(info)
    except (TypeError, ValueError) as e:
        raise EpisodeFileError(path, f"{field}.info_extra", f"not JSON-serializable ({e})") from e
    return {
        "episode_id": ep.episode_id,
        "scene_id": ep.scene_id,
        "scene_dataset_config": ep.scene_dataset_config,
        "additional_obj_config_paths": [],
        "start_position": _hab_xyz(ep.start_xyz_world),
        "start_rotation": quat_hab_from_yaw_world(ep.start_yaw_rad),
        "info": info,
        "goals": [],
        "start_room": None,
        "shortest_paths": None,
        "object_category": ep.object_category,
    }


def _shard_json(episodes: list[Episode], path: Path, maps: dict[str, dict[str, int]]) -> dict[str, Any]:
    """One scene's shard; goals are stored once per scene and category."""
    goals_seen: dict[str, tuple[ObjectGoal, ...]] = {}
    for ep in episodes:
        key = goals_key(ep.scene_id, ep.object_category)
        if goals_seen.setdefault(key, ep.goals) != ep.goals:
            problem = (
                f"episode {ep.episode_id!r} has other goals than an earlier one (one list per scene+category)"
            )
            raise EpisodeFileError(path, f"goals_by_category[{key!r}]", problem)
    floors = {k: [g.floor for g in v] for k, v in goals_seen.items() if any(g.floor is not None for g in v)}
    data: dict[str, Any] = {
        "goals_by_category": {k: [_goal_json(g) for g in v] for k, v in goals_seen.items()},
        "episodes": [_episode_json(ep, path, f"episodes[{i}]") for i, ep in enumerate(episodes)],
        **maps,
    }
    if floors:
        data[GOAL_FLOORS_KEY] = floors
    return data


def _write_json_gz(path: Path, data: dict[str, Any]) -> Path:
    """Write atomically: a temporary file in the same folder, then rename over `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = json.dumps(data, separators=(",", ":")).encode("utf-8")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as gz:
            gz.write(payload)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _group_by_shard(episode_set: EpisodeSet, content_dir: Path) -> dict[str, list[Episode]]:
    """Episodes per shard name, checked for what the schema cannot hold."""
    by_stem: dict[str, list[Episode]] = {}
    for i, ep in enumerate(episode_set.episodes):
        stem, field = scene_stem(ep.scene_id), f"episodes[{i}]"
        shard = content_dir / f"{stem}.json.gz"
        if not stem:
            raise EpisodeFileError(content_dir, f"{field}.scene_id", f"no shard name in {ep.scene_id!r}")
        if by_stem.get(stem, [ep])[0].scene_id != ep.scene_id:
            problem = f"{ep.scene_id!r} and {by_stem[stem][0].scene_id!r} share a shard name"
            raise EpisodeFileError(shard, f"{field}.scene_id", problem)
        if ep.object_category not in episode_set.category_to_task_category_id:
            raise EpisodeFileError(shard, f"{field}.object_category", f"unknown category {ep.object_category!r}")
        if not ep.goals:
            raise EpisodeFileError(shard, f"{field}.goals", "an episode needs at least one goal")
        by_stem.setdefault(stem, []).append(ep)
    return by_stem


def save_episode_set(
    episode_set: EpisodeSet, split_path: str | Path, *, remove_stale_shards: bool = False
) -> list[Path]:
    """Write the split file (category maps, no episodes) and one shard per scene; returns [split, *shards].

    `load_episode_set` returns episodes by shard name, then in file order: the list
    round-trips exactly when it is grouped by scene in that order (a warning says when
    not). Shards of other scenes already in `content/` raise EpisodeFileError unless
    `remove_stale_shards` deletes them.
    """
    split_path = Path(split_path)
    content_dir = split_path.parent / "content"
    maps = dict(zip(_MAP_KEYS, (episode_set.category_to_task_category_id,
                                episode_set.category_to_scene_annotation_category_id), strict=True))
    by_stem = _group_by_shard(episode_set, content_dir)
    load_order = [ep for stem in sorted(by_stem) for ep in by_stem[stem]]
    if any(a is not b for a, b in zip(load_order, episode_set.episodes, strict=True)):
        logger.warning(
            "%s: episodes not grouped by scene in shard-name order; loading reorders them", split_path
        )
    stale = [p for p in sorted(content_dir.glob("*.json.gz")) if p.name.removesuffix(".json.gz") not in by_stem]
    if stale and not remove_stale_shards:
        names = [p.name for p in stale]
        raise EpisodeFileError(content_dir, "", f"holds shards of other scenes {names} (remove_stale_shards=True)")
    shards = []
    for stem, episodes in by_stem.items():
        shard = content_dir / f"{stem}.json.gz"
        shards.append(_write_json_gz(shard, _shard_json(episodes, shard, {k: dict(v) for k, v in maps.items()})))
    for p in stale:
        p.unlink()
        logger.info("removed stale shard %s", p)
    _write_json_gz(split_path, {"episodes": [], **maps})
    logger.info("saved %d episodes to %s (%d shards)", len(episode_set.episodes), split_path, len(shards))
    return [split_path, *shards]
