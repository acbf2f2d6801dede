"""Habitat ObjectNav v1 json.gz reading and writing (datasets/habitat_io.py)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from pathlib import Path

import pytest
from aerrnav.datasets.episode import Episode, EpisodeSet, ObjectGoal, ViewPoint
from aerrnav.datasets.habitat_io import (
    EpisodeFileError,
    goals_key,
    load_episode_set,
    save_episode_set,
    scene_stem,
)
from aerrnav.mapping3d.frames import wrap_angle_rad, yaw_world_from_quat_hab

FIXTURE_DIR = Path(__file__).parent / "data" / "hm3d_v2_val_mini" / "val_mini"
SPLIT = FIXTURE_DIR / "val_mini.json.gz"
HM3D_CATEGORIES = {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4, "sofa": 5}


def _read(path: Path) -> dict:
    with gzip.open(path, "rt") as f:
        return json.load(f)


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wt") as f:
        json.dump(data, f)


@pytest.fixture(scope="module")
def hm3d() -> EpisodeSet:
    return load_episode_set(SPLIT)


# ---------------------------------------------------------------- real HM3D v2 shards


def test_fixture_counts_match_files(hm3d: EpisodeSet) -> None:
    shards = sorted((FIXTURE_DIR / "content").glob("*.json.gz"))
    assert len(shards) == 2
    expected = [len(_read(p)["episodes"]) for p in shards]
    assert len(hm3d.episodes) == sum(expected) == 30
    per_scene = {scene_stem(ep.scene_id) for ep in hm3d.episodes}
    assert per_scene == {"TEEsavR23oF", "wcojb4TFT35"}
    first_scene = [ep for ep in hm3d.episodes if scene_stem(ep.scene_id) == "TEEsavR23oF"]
    assert len(first_scene) == expected[0]
    assert hm3d.episodes[: expected[0]] == first_scene  # shards are read in name order
    assert hm3d.category_to_task_category_id == HM3D_CATEGORIES
    assert hm3d.category_to_scene_annotation_category_id == HM3D_CATEGORIES


def test_fixture_start_pose_converts_to_world(hm3d: EpisodeSet) -> None:
    raw = _read(FIXTURE_DIR / "content" / "TEEsavR23oF.json.gz")["episodes"][0]
    ep = hm3d.episodes[0]
    assert ep.episode_id == raw["episode_id"] == "7"
    x_hab, y_hab, z_hab = raw["start_position"]
    assert ep.start_xyz_world == (x_hab, -z_hab, y_hab)  # world z = hab y, exactly
    assert ep.start_xyz_world == pytest.approx((-3.99935, 2.67815, 0.01338))
    assert ep.start_yaw_rad == pytest.approx(yaw_world_from_quat_hab(raw["start_rotation"]))
    assert ep.geodesic_distance_m == raw["info"]["geodesic_distance"]
    assert ep.euclidean_distance_m == raw["info"]["euclidean_distance"]
    assert ep.closest_goal_object_id == raw["info"]["closest_goal_object_id"]
    assert ep.scene_dataset_config.endswith("hm3d_annotated_basis.scene_dataset_config.json")
    assert (ep.start_floor, ep.goal_floor, ep.inter_floor, ep.info_extra) == (None, None, None, {})


def test_fixture_goals_resolved_from_goals_by_category(hm3d: EpisodeSet) -> None:
    shard = _read(FIXTURE_DIR / "content" / "TEEsavR23oF.json.gz")
    for ep in hm3d.episodes[:15]:
        raw_goals = shard["goals_by_category"][goals_key(ep.scene_id, ep.object_category)]
        assert [g.object_id for g in ep.goals] == [g["object_id"] for g in raw_goals]
        assert all(g.object_category == ep.object_category for g in ep.goals)
        assert ep.closest_goal_object_id in {g.object_id for g in ep.goals}
        assert [len(g.view_points) for g in ep.goals] == [len(g["view_points"]) for g in raw_goals]
    bed = hm3d.episodes[0].goals[0]
    raw_bed = shard["goals_by_category"]["TEEsavR23oF.basis.glb_bed"][0]
    assert bed.object_name == raw_bed["object_name"]
    x, y, z = raw_bed["view_points"][0]["agent_state"]["position"]
    assert bed.view_points[0].xyz_world == (x, -z, y)
    assert bed.view_points[0].iou == raw_bed["view_points"][0]["iou"]


def test_fixture_resave_roundtrips(hm3d: EpisodeSet, tmp_path: Path) -> None:
    written = save_episode_set(hm3d, tmp_path / "val_mini.json.gz")
    assert [p.name for p in written] == ["val_mini.json.gz", "TEEsavR23oF.json.gz", "wcojb4TFT35.json.gz"]
    again = load_episode_set(written[0])
    assert [ep.start_xyz_world for ep in again.episodes] == [ep.start_xyz_world for ep in hm3d.episodes]
    _assert_sets_equal(again, hm3d)


# ---------------------------------------------------------------- our own files


def _goal(object_id: int, category: str, xyz: tuple[float, float, float], floor: int | None) -> ObjectGoal:
    view_points = (
        ViewPoint((xyz[0] + 0.3, xyz[1] - 0.1, xyz[2] - 0.5), yaw_rad=2.5, iou=0.125),
        ViewPoint((xyz[0] - 1 / 3, xyz[1], xyz[2] - 0.5), yaw_rad=-1.0, iou=0.7),
    )
    return ObjectGoal(
        object_id, category, xyz, view_points, object_name=f"{category}_{object_id}", floor=floor
    )


def _synthetic_set() -> EpisodeSet:
    chair_a = (_goal(3, "chair", (1.1, 2.2, 0.45), 0), _goal(9, "chair", (-4.0, 0.1, 3.25), 1))
    bed_a = (_goal(5, "bed", (0.123456789012345, -7.0, 3.3), None),)
    chair_b = (_goal(1, "chair", (2.0, 2.0, 0.5), None),)
    common = {"scene_dataset_config": "procedural.scene_dataset_config.json"}
    episodes = [
        Episode(
            "0",
            "procedural/house_a.glb",
            (0.1, 0.2, 0.0),
            0.3,
            "chair",
            chair_a,
            5.25,
            4.0,
            3,
            start_floor=0,
            goal_floor=1,
            inter_floor=True,
            info_extra={"seed": 7, "stairs": [1, 2], "note": "x"},
            **common,
        ),
        Episode(
            "1",
            "procedural/house_a.glb",
            (1 / 3, -2.0, 3.0),
            -3.0,
            "chair",
            chair_a,
            math.inf,
            2.5,
            None,
            start_floor=1,
            goal_floor=1,
            inter_floor=False,
            **common,
        ),
        Episode("2", "procedural/house_a.glb", (0.0, 0.0, 0.0), 1.5, "bed", bed_a, 1.0, 1.0, 5, **common),
        Episode("0", "procedural/house_b.glb", (5.0, 6.0, 2.75), 0.0, "chair", chair_b, 2.0, 1.5, 1),
    ]
    return EpisodeSet(episodes, {"chair": 0, "bed": 1}, {"chair": 10, "bed": 11})


def _assert_episode_equal(a: Episode, b: Episode) -> None:
    """Equal except yaws, which the quaternion conversion returns to ~1e-15 rad."""
    assert wrap_angle_rad(a.start_yaw_rad - b.start_yaw_rad) == pytest.approx(0.0, abs=1e-12)
    assert len(a.goals) == len(b.goals)
    for ga, gb in zip(a.goals, b.goals, strict=True):
        yaws = [
            wrap_angle_rad(va.yaw_rad - vb.yaw_rad)
            for va, vb in zip(ga.view_points, gb.view_points, strict=True)
        ]
        assert yaws == pytest.approx([0.0] * len(yaws), abs=1e-12)
        assert [v.xyz_world for v in ga.view_points] == [v.xyz_world for v in gb.view_points]
        assert [v.iou for v in ga.view_points] == [v.iou for v in gb.view_points]
        assert (ga.object_id, ga.object_category, ga.position_world, ga.object_name, ga.floor) == (
            gb.object_id,
            gb.object_category,
            gb.position_world,
            gb.object_name,
            gb.floor,
        )
    for name in Episode.__dataclass_fields__:
        if name not in ("start_yaw_rad", "goals"):
            assert getattr(a, name) == getattr(b, name), name


def _assert_sets_equal(a: EpisodeSet, b: EpisodeSet) -> None:
    assert a.category_to_task_category_id == b.category_to_task_category_id
    assert a.category_to_scene_annotation_category_id == b.category_to_scene_annotation_category_id
    assert len(a.episodes) == len(b.episodes)
    for ea, eb in zip(a.episodes, b.episodes, strict=True):
        _assert_episode_equal(ea, eb)


def test_roundtrip_synthetic_set(tmp_path: Path) -> None:
    original = _synthetic_set()
    written = save_episode_set(original, tmp_path / "val" / "val.json.gz")
    assert [p.relative_to(tmp_path).as_posix() for p in written] == [
        "val/val.json.gz",
        "val/content/house_a.json.gz",
        "val/content/house_b.json.gz",
    ]
    loaded = load_episode_set(written[0])
    _assert_sets_equal(loaded, original)
    assert loaded.episodes[0].info_extra == {"seed": 7, "stairs": [1, 2], "note": "x"}
    assert math.isinf(loaded.episodes[1].geodesic_distance_m)


def test_saved_files_follow_habitat_schema(tmp_path: Path) -> None:
    written = save_episode_set(_synthetic_set(), tmp_path / "val.json.gz")
    split = _read(written[0])
    assert split == {
        "episodes": [],
        "category_to_task_category_id": {"chair": 0, "bed": 1},
        "category_to_scene_annotation_category_id": {"chair": 10, "bed": 11},
    }
    shard = _read(written[1])
    assert sorted(shard["goals_by_category"]) == ["house_a.glb_bed", "house_a.glb_chair"]  # deduplicated
    assert len(shard["goals_by_category"]["house_a.glb_chair"]) == 2
    assert shard["goal_floors_by_category"] == {"house_a.glb_chair": [0, 1]}
    ep = shard["episodes"][0]
    assert set(ep) == {
        "episode_id",
        "scene_id",
        "scene_dataset_config",
        "additional_obj_config_paths",
        "start_position",
        "start_rotation",
        "info",
        "goals",
        "start_room",
        "shortest_paths",
        "object_category",
    }
    assert ep["goals"] == [] and ep["start_position"] == [0.1, 0.0, -0.2]  # hab = (x, z, -y)
    assert ep["info"] == {
        "geodesic_distance": 5.25,
        "euclidean_distance": 4.0,
        "closest_goal_object_id": 3,
        "start_floor": 0,
        "goal_floor": 1,
        "inter_floor": True,
        "seed": 7,
        "stairs": [1, 2],
        "note": "x",
    }
    view_point = shard["goals_by_category"]["house_a.glb_chair"][0]["view_points"][0]
    assert set(view_point) == {"agent_state", "iou"} and set(view_point["agent_state"]) == {
        "position",
        "rotation",
    }
    assert not list(tmp_path.rglob("*.tmp"))


def test_save_refuses_stale_shards_and_conflicting_goals(tmp_path: Path) -> None:
    split = tmp_path / "val.json.gz"
    save_episode_set(_synthetic_set(), split)
    only_b = _synthetic_set()
    only_b.episodes = only_b.episodes[3:]
    with pytest.raises(EpisodeFileError, match=r"house_a\.json\.gz"):
        save_episode_set(only_b, split)
    save_episode_set(only_b, split, remove_stale_shards=True)
    assert len(load_episode_set(split).episodes) == 1
    bad = _synthetic_set()
    bad.episodes[1] = dataclasses.replace(bad.episodes[1], goals=bad.episodes[1].goals[:1])
    with pytest.raises(
        EpisodeFileError, match=r"house_a\.json\.gz: goals_by_category\['house_a\.glb_chair'\]"
    ):
        save_episode_set(bad, tmp_path / "other" / "val.json.gz")


# ---------------------------------------------------------------- errors


def test_missing_split_file(tmp_path: Path) -> None:
    with pytest.raises(EpisodeFileError, match=r"nope\.json\.gz: file not found"):
        load_episode_set(tmp_path / "nope.json.gz")


def test_truncated_gzip(tmp_path: Path) -> None:
    written = save_episode_set(_synthetic_set(), tmp_path / "val.json.gz")
    blob = written[1].read_bytes()
    written[1].write_bytes(blob[: len(blob) // 2])
    with pytest.raises(EpisodeFileError, match=r"house_a\.json\.gz: not a readable gzip JSON file"):
        load_episode_set(written[0])


def test_not_gzip(tmp_path: Path) -> None:
    (tmp_path / "val.json.gz").write_text('{"episodes": []}')
    with pytest.raises(EpisodeFileError, match=r"val\.json\.gz"):
        load_episode_set(tmp_path / "val.json.gz")


def test_missing_episodes_key(tmp_path: Path) -> None:
    _write(tmp_path / "val.json.gz", {"category_to_task_category_id": {"chair": 0}})
    with pytest.raises(EpisodeFileError, match=r"val\.json\.gz: episodes: missing key"):
        load_episode_set(tmp_path / "val.json.gz")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"start_position": "here"}, r"episodes\[3\]\.start_position: expected 3 numbers"),
        ({"start_position": [1.0, 2.0]}, r"episodes\[3\]\.start_position: expected 3 numbers"),
        ({"start_rotation": [0, 1, 0, True]}, r"episodes\[3\]\.start_rotation: expected 4 numbers"),
        ({"object_category": "piano"}, r"episodes\[3\]\.object_category: unknown category 'piano'"),
        ({"info": {"euclidean_distance": 1.0}}, r"episodes\[3\]\.info\.geodesic_distance: missing key"),
        ({"scene_id": 42}, r"episodes\[3\]\.scene_id: expected str, got int"),
        ({"start_position": [math.nan, 0.0, 0.0]}, r"episodes\[3\]\.start_position: not finite"),
        ({"info": {"geodesic_distance": 1.0, "euclidean_distance": "far"}},
         r"episodes\[3\]\.info\.euclidean_distance: expected float, got str"),
    ],
)
def test_bad_episode_field_names_file_and_field(tmp_path: Path, change: dict, message: str) -> None:
    shard_path = tmp_path / "content" / "TEEsavR23oF.json.gz"
    shard = _read(FIXTURE_DIR / "content" / "TEEsavR23oF.json.gz")
    shard["episodes"][3].update(change)
    _write(shard_path, shard)
    _write(tmp_path / "val.json.gz", {"episodes": [], "category_to_task_category_id": HM3D_CATEGORIES})
    with pytest.raises(EpisodeFileError, match=r"TEEsavR23oF\.json\.gz: " + message) as info:
        load_episode_set(tmp_path / "val.json.gz")
    assert info.value.path == shard_path
    assert info.value.field.startswith("episodes[3].")


def test_bad_goal_field(tmp_path: Path) -> None:
    shard = _read(FIXTURE_DIR / "content" / "TEEsavR23oF.json.gz")
    shard["goals_by_category"]["TEEsavR23oF.basis.glb_bed"][1]["view_points"][2]["agent_state"][
        "position"
    ] = None
    _write(tmp_path / "content" / "TEEsavR23oF.json.gz", shard)
    _write(tmp_path / "val.json.gz", {"episodes": [], "category_to_task_category_id": HM3D_CATEGORIES})
    field = (
        r"goals_by_category\['TEEsavR23oF\.basis\.glb_bed'\]\[1\]\.view_points\[2\]\.agent_state\.position"
    )
    with pytest.raises(EpisodeFileError, match=field):
        load_episode_set(tmp_path / "val.json.gz")


def test_episode_goals_fallback(tmp_path: Path) -> None:
    shard = _read(FIXTURE_DIR / "content" / "TEEsavR23oF.json.gz")
    goals = shard.pop("goals_by_category")
    episode = shard["episodes"][0]
    episode["goals"] = goals[goals_key(episode["scene_id"], episode["object_category"])]
    _write(tmp_path / "val.json.gz", {"episodes": [episode], "category_to_task_category_id": HM3D_CATEGORIES})
    loaded = load_episode_set(tmp_path / "val.json.gz")
    assert [g.object_id for g in loaded.episodes[0].goals] == [g["object_id"] for g in episode["goals"]]
    episode["goals"] = []
    _write(tmp_path / "val.json.gz", {"episodes": [episode], "category_to_task_category_id": HM3D_CATEGORIES})
    with pytest.raises(EpisodeFileError, match=r"episodes\[0\]\.goals: empty"):
        load_episode_set(tmp_path / "val.json.gz")


def test_free_form_info_is_accepted(tmp_path: Path) -> None:
    """Habitat's `info` is free-form: a null or absent euclidean_distance, and keys of any JSON type."""
    shard = _read(FIXTURE_DIR / "content" / "TEEsavR23oF.json.gz")
    shard["episodes"][0]["info"]["euclidean_distance"] = None
    del shard["episodes"][1]["info"]["euclidean_distance"]
    shard["episodes"][2]["info"] |= {"difficulty": "hard", "levels": {"start": 0, "goal": [1]}, "note": None}
    _write(tmp_path / "content" / "TEEsavR23oF.json.gz", shard)
    _write(tmp_path / "val.json.gz", {"episodes": [], "category_to_task_category_id": HM3D_CATEGORIES})
    loaded = load_episode_set(tmp_path / "val.json.gz")
    assert math.isnan(loaded.episodes[0].euclidean_distance_m) and math.isnan(loaded.episodes[1].euclidean_distance_m)
    assert loaded.episodes[2].info_extra == {"difficulty": "hard", "levels": {"start": 0, "goal": [1]}, "note": None}
    written = save_episode_set(loaded, tmp_path / "out" / "val.json.gz")
    info = _read(written[1])["episodes"][0]["info"]
    assert "euclidean_distance" in info and info["euclidean_distance"] is None  # null, not NaN
