"""Bookkeeping of the KeyPoint map and its room/floor graph (planning/keypoints.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from aerrnav.planning.keypoints import (
    KeypointGraph,
    KeypointGraphConfig,
    KeypointGraphError,
    StairEntry,
    make_thumbnail,
)

CONFIG = KeypointGraphConfig(open_view_min_area_m2=8.0, min_spacing_m=1.5, entrance_merge_m=0.6)


@pytest.fixture
def graph() -> KeypointGraph:
    g = KeypointGraph(CONFIG)
    g.add_room(0, 0, "hallway", 0.9)
    g.add_room(1, 0, "bathroom", 0.8)
    g.add_room(2, 1, "bedroom", 0.7)
    return g


def test_rooms_and_floors(graph: KeypointGraph) -> None:
    assert graph.rooms_on(0) == [0, 1]
    assert graph.rooms_on(1) == [2]
    assert graph.floors() == [0, 1]
    assert graph.room_type(1) == "bathroom"
    assert graph.room_type(None) == "unknown"
    assert graph.room_type(99) == "unknown"
    assert graph.graph.edges[("room", 1), ("floor", 0)]["type"] == "on"


def test_room_label_replaced_only_by_a_label_at_least_as_confident(graph: KeypointGraph) -> None:
    graph.add_room(1, 0, "kitchen", 0.3)
    assert graph.room_type(1) == "bathroom"
    graph.add_room(1, 0, "laundry", 0.95)
    assert graph.room_type(1) == "laundry"
    with pytest.raises(ValueError, match="floor"):
        graph.add_room(1, 1, "laundry", 1.0)


def test_entrances_merge_within_the_merge_distance(graph: KeypointGraph) -> None:
    a = graph.add_entrance(0, (1.0, 1.0), 0.0, step=3, room_id=0, description="door to bathroom")
    b = graph.add_entrance(0, (1.3, 1.2), 0.5, step=9, room_id=0)
    c = graph.add_entrance(0, (3.0, 1.0), 0.0, step=10, room_id=0)
    d = graph.add_entrance(1, (1.0, 1.0), 0.0, step=40, room_id=2)  # same xy, other floor
    assert b is a and b.step == 3
    assert len({a.id, c.id, d.id}) == 3
    assert [k.id for k in graph.keypoints_on(0, kind="entrance")] == [a.id, c.id]
    assert graph.keypoints_in_room(2) == [d]


@pytest.mark.parametrize(
    ("xy", "area", "accepted"),
    [
        ((5.0, 5.0), 12.0, True),  # open and far from others
        ((5.0, 5.0), 7.9, False),  # view not open enough
        ((1.0, 2.0), 12.0, False),  # 1 m from the entrance at (1, 1)
        ((1.0, 2.6), 12.0, True),  # 1.6 m away: beyond the spacing
    ],
)
def test_open_view_needs_area_and_spacing(
    graph: KeypointGraph, xy: tuple[float, float], area: float, accepted: bool
) -> None:
    graph.add_entrance(0, (1.0, 1.0), 0.0, step=0, room_id=0)
    keypoint = graph.add_open_view(0, xy, 0.0, visible_area_m2=area, step=5)
    assert (keypoint is not None) is accepted
    if keypoint is not None:
        assert keypoint.kind == "open_view" and keypoint.room_id is None
        assert graph.graph.edges[("keypoint", keypoint.id), ("floor", 0)]["type"] == "in"


def test_open_view_spacing_is_per_floor(graph: KeypointGraph) -> None:
    assert graph.add_open_view(0, (2.0, 2.0), 0.0, 10.0, step=1) is not None
    assert graph.add_open_view(0, (2.5, 2.0), 0.0, 10.0, step=2) is None
    assert graph.add_open_view(1, (2.5, 2.0), 0.0, 10.0, step=3, room_id=2) is not None


def test_thumbnail_is_stored_small() -> None:
    g = KeypointGraph(CONFIG)
    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    keypoint = g.add_entrance(0, (0.0, 0.0), 0.0, step=0, rgb=rgb)
    assert keypoint.rgb is not None and keypoint.rgb.shape == (48, 64, 3) and keypoint.rgb.dtype == np.uint8
    assert make_thumbnail(rgb[:48, :64], (64, 48)).shape == (48, 64, 3)
    with pytest.raises(ValueError):
        make_thumbnail(rgb[..., 0], (64, 48))


def test_doors_between_rooms(graph: KeypointGraph) -> None:
    door = graph.add_entrance(0, (2.0, 0.0), 0.0, step=1, room_id=0)
    second = graph.add_entrance(0, (4.0, 0.0), 0.0, step=2, room_id=1)
    graph.connect_rooms_via_door(0, 1, door.id)
    graph.connect_rooms_via_door(1, 0, second.id)
    graph.connect_rooms_via_door(0, 1, door.id)  # repeated: recorded once
    assert graph.doors_between(0, 1) == [door.id, second.id]
    assert graph.adjacent_rooms(0) == [1] and graph.adjacent_rooms(1) == [0]
    assert graph.doors_between(0, 2) == []
    with pytest.raises(KeypointGraphError):
        graph.connect_rooms_via_door(0, 7, door.id)
    view = graph.add_open_view(0, (8.0, 8.0), 0.0, 20.0, step=3)
    assert view is not None
    with pytest.raises(ValueError, match="not an entrance"):
        graph.connect_rooms_via_door(0, 1, view.id)


def test_stair_edges_merge_entries(graph: KeypointGraph) -> None:
    graph.add_stair_edge(1, 0, [StairEntry(0, (1.0, 1.0)), StairEntry(1, (1.0, 4.0))])
    graph.add_stair_edge(0, 1, [StairEntry(0, (1.2, 1.1)), StairEntry(1, (6.0, 4.0))])
    entries = graph.stair_entries(0, 1)
    assert entries == [StairEntry(0, (1.0, 1.0)), StairEntry(1, (1.0, 4.0)), StairEntry(1, (6.0, 4.0))]
    assert graph.floors_connected_to(0) == [1]
    assert graph.floors_connected_to(5) == []
    with pytest.raises(ValueError):
        graph.add_stair_edge(0, 0, [])
    with pytest.raises(ValueError):
        graph.add_stair_edge(0, 1, [StairEntry(2, (0.0, 0.0))])


def test_floors_explored(graph: KeypointGraph) -> None:
    assert graph.floors_explored == set()
    graph.mark_floor_explored(0)
    graph.mark_floor_explored(3)  # a floor not seen before is created
    assert graph.floors_explored == {0, 3}
    graph.mark_floor_explored(0, explored=False)
    assert graph.floors_explored == {3}


def test_nearest_keypoint(graph: KeypointGraph) -> None:
    assert graph.nearest_keypoint((0.0, 0.0), 0) is None
    a = graph.add_entrance(0, (0.0, 0.0), 0.0, step=0)
    b = graph.add_open_view(0, (4.0, 0.0), 0.0, 10.0, step=1)
    assert b is not None
    assert graph.nearest_keypoint((3.0, 0.5), 0) is b
    assert graph.nearest_keypoint((3.0, 0.5), 0, kind="entrance") is a
    assert graph.nearest_keypoint((3.0, 0.5), 0, kind="entrance", max_distance_m=2.0) is None
    assert graph.nearest_keypoint((3.0, 0.5), 1) is None
    assert math.isclose(a.distance_m(np.array([3.0, 4.0])), 5.0)


def test_keypoint_must_reference_a_known_room_on_its_floor(graph: KeypointGraph) -> None:
    with pytest.raises(KeypointGraphError):
        graph.add_entrance(0, (0.0, 0.0), 0.0, step=0, room_id=42)
    with pytest.raises(ValueError, match="floor"):
        graph.add_entrance(0, (0.0, 0.0), 0.0, step=0, room_id=2)
    with pytest.raises(KeypointGraphError):
        graph.keypoint(123)


def test_assign_room_and_visit(graph: KeypointGraph) -> None:
    view = graph.add_open_view(0, (3.0, 3.0), 0.0, 10.0, step=1)
    assert view is not None
    graph.assign_room(view.id, 1)
    node = ("keypoint", view.id)
    assert view.room_id == 1
    assert [n for n in graph.graph.neighbors(node)] == [("room", 1)]
    graph.mark_visited(view.id, 77)
    assert graph.keypoint(view.id).visited_step == 77


def test_json_snapshot_has_no_images(graph: KeypointGraph) -> None:
    rgb = np.zeros((120, 160, 3), np.uint8)
    door = graph.add_entrance(0, (2.0, 0.0), 0.0, step=1, rgb=rgb, room_id=0, objects=("door_frame",))
    graph.connect_rooms_via_door(0, 1, door.id)
    graph.add_stair_edge(0, 1, [StairEntry(0, (1.0, 1.0))])
    graph.mark_floor_explored(0)
    snapshot = graph.to_json_dict()
    text = json.dumps(snapshot)  # serialisable: no arrays, no numpy scalars
    assert "rgb" not in text
    assert snapshot["keypoints"][0]["thumbnail_shape"] == [48, 64, 3]
    assert snapshot["doors"] == [{"rooms": [0, 1], "entrances": [door.id]}]
    assert snapshot["stairs"][0]["floors"] == [0, 1]
    assert snapshot["floors_explored"] == [0]
    assert {r["room_id"] for r in snapshot["rooms"]} == {0, 1, 2}
