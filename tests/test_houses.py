"""Properties of the procedural multi-floor houses (datasets/houses.py).

Every property is checked on a fixed set of seeds; each house takes about 0.1 s.
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest
from aerrnav.datasets.furniture import HM3D_CATEGORIES
from aerrnav.datasets.furniture_placement import ROOM_PRIORS
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.scene import Door, Scene

DEFAULT = HouseConfig()
MULTI = HouseConfig(n_floors=(2, 3))
SEEDS = range(20)  # default config: 1-3 floors
MULTI_SEEDS = range(10)  # 2-3 floors
KNOWN_ROOM_TYPES = {
    "hallway", "bathroom", "bedroom", "living_room", "kitchen", "dining_room", "office", "laundry", "gym",
}  # fmt: skip
STAIR_KINDS = {"straight", "L", "U"}
# Measured over MULTI_SEEDS: chair 0.9, bed/plant/toilet/tv_monitor/sofa 1.0 (200 seeds: chair
# 0.965, plant and tv_monitor 0.995, the others 1.0).
MIN_CATEGORY_RATE = 0.8
# Generator bug (seed 5, top floor, room 13): a 1.99 x 2.45 m bathroom with three doors, whose
# 1.1 m keep-free door zones leave no place for the toilet; placement fails silently.
KNOWN_BATHROOMS_WITHOUT_TOILET = {(5, 13)}
EPS = 1e-9


@pytest.fixture(scope="module")
def houses() -> dict[int, Scene]:
    return {seed: generate_house(seed, DEFAULT) for seed in SEEDS}


@pytest.fixture(scope="module")
def multi_houses() -> dict[int, Scene]:
    return {seed: generate_house(seed, MULTI) for seed in MULTI_SEEDS}


def present_categories(scene: Scene) -> set[str]:
    """Categories of the instances that own at least one triangle."""
    return {scene.instances[int(i)].category for i in np.unique(scene.triangle_instance_ids)}


def is_stair_bay_opening(scene: Scene, door: Door) -> bool:
    """The corridor <-> stair bay openings are the only ones joining two hallways."""
    types = {r.room_id: r.room_type for r in scene.rooms}
    return types[door.rooms[0]] == "hallway" and types[door.rooms[1]] == "hallway"


# ---------------------------------------------------------------- storeys and footprint


def test_floor_count_in_configured_range(houses: dict[int, Scene], multi_houses: dict[int, Scene]) -> None:
    counts = Counter(len(h.floors) for h in houses.values())
    assert set(counts) == {1, 2, 3}
    assert {len(h.floors) for h in multi_houses.values()} <= {2, 3}
    for scene in [*houses.values(), *multi_houses.values()]:
        assert [f.index for f in scene.floors] == list(range(len(scene.floors)))
        assert scene.floors[0].z_m == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_storey_heights(houses: dict[int, Scene], seed: int) -> None:
    floors = houses[seed].floors
    for f in floors:
        assert 2.6 <= f.storey_height_m <= 3.2
    for below, above in itertools.pairwise(floors):
        assert above.z_m == pytest.approx(below.z_m + below.storey_height_m, abs=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_footprint_area_and_corridor(houses: dict[int, Scene], seed: int) -> None:
    """Area within 60-200 m^2 even where the width is enlarged to fit two stair bays.

    The generator enlarges the width to (stair bays + 5.5 m) when needed (about 11% of
    houses); over 200 000 seeds the area still stayed within the configured 60-200 m^2.
    The enlargement's own guarantee: the corridor between the bays is at least 5.5 m long.
    """
    scene = houses[seed]
    width_m, depth_m = scene.metadata["footprint_m"]
    assert 60.0 <= width_m * depth_m <= 200.0
    assert depth_m >= DEFAULT.min_depth_m
    for floor in scene.floors:
        corridors = [
            r for r in scene.rooms
            if r.floor == floor.index and r.room_type == "hallway" and np.ptp([p[1] for p in r.polygon_xy]) < depth_m - 0.01
        ]  # fmt: skip
        assert len(corridors) == 1
        assert np.ptp([p[0] for p in corridors[0].polygon_xy]) >= 5.5 - 1e-3


# ---------------------------------------------------------------- stairs


@pytest.mark.parametrize("seed", SEEDS)
def test_consecutive_floors_joined_by_stairs(houses: dict[int, Scene], seed: int) -> None:
    scene = houses[seed]
    z = {f.index: f.z_m for f in scene.floors}
    assert sorted(s.floors for s in scene.stairs) == [(f, f + 1) for f in range(len(scene.floors) - 1)]
    for stair in scene.stairs:
        bottom, top = stair.floors
        assert stair.kind in STAIR_KINDS
        assert 0.15 - EPS <= stair.riser_m <= 0.20 + EPS
        assert 0.25 <= stair.tread_m <= 0.32
        assert stair.width_m >= 0.9
        assert stair.n_risers * stair.riser_m == pytest.approx(z[top] - z[bottom], abs=1e-9)
        assert stair.bottom_entry_xyz[2] == z[bottom]
        assert stair.top_entry_xyz[2] == z[top]


def test_all_stair_kinds_occur(houses: dict[int, Scene]) -> None:
    kinds = Counter(s.kind for h in houses.values() for s in h.stairs)
    assert set(kinds) == STAIR_KINDS, kinds


def test_stair_bays_open_through_doors_and_arches(houses: dict[int, Scene]) -> None:
    """A bay behind a door has a door-width opening; an open arch is the corridor width - 0.2 m.

    The Scene has no flag for it, but the two width ranges (0.85-1.0 m and 1.1-1.5 m) are
    disjoint, so the opening width tells them apart.
    """
    door_max = DEFAULT.door_width_m[1]
    arch_min = DEFAULT.corridor_width_m[0] - 0.2
    kinds: Counter[str] = Counter()
    for scene in houses.values():
        for door in scene.doors:
            if is_stair_bay_opening(scene, door):
                assert door.width_m <= door_max + EPS or door.width_m >= arch_min - EPS, door
                kinds["door" if door.width_m <= door_max + EPS else "arch"] += 1
    assert kinds["door"] > 0 and kinds["arch"] > 0, kinds


# ---------------------------------------------------------------- rooms and objects


def test_room_types_are_known(houses: dict[int, Scene]) -> None:
    types = {r.room_type for h in houses.values() for r in h.rooms}
    assert types <= KNOWN_ROOM_TYPES
    assert types <= set(ROOM_PRIORS)  # every room type has furniture priors


def test_hm3d_categories_in_most_houses(multi_houses: dict[int, Scene]) -> None:
    present = [present_categories(h) for h in multi_houses.values()]
    rates = {c: sum(c in p for p in present) / len(present) for c in HM3D_CATEGORIES}
    assert set(HM3D_CATEGORIES) == {"chair", "bed", "plant", "toilet", "tv_monitor", "sofa"}
    assert min(rates.values()) >= MIN_CATEGORY_RATE, rates


def _bathrooms_without_toilet(seed: int, scene: Scene) -> set[tuple[int, int]]:
    toilet_rooms = {
        scene.instances[int(i)].room_id
        for i in np.unique(scene.triangle_instance_ids)
        if scene.instances[int(i)].category == "toilet"
    }
    return {
        (seed, r.room_id) for r in scene.rooms if r.room_type == "bathroom" and r.room_id not in toilet_rooms
    }


def test_every_bathroom_has_a_toilet(houses: dict[int, Scene]) -> None:
    missing = set().union(*(_bathrooms_without_toilet(seed, h) for seed, h in houses.items()))
    assert missing <= KNOWN_BATHROOMS_WITHOUT_TOILET
    for scene in houses.values():
        assert any(r.room_type == "bathroom" for r in scene.rooms)


@pytest.mark.xfail(strict=True, reason="generator bug: no room for the toilet in a small 3-door bathroom")
def test_known_small_bathroom_gets_a_toilet(houses: dict[int, Scene]) -> None:
    assert not _bathrooms_without_toilet(5, houses[5])


@pytest.mark.parametrize("seed", SEEDS)
def test_triangle_instance_ids_exist(houses: dict[int, Scene], seed: int) -> None:
    scene = houses[seed]
    assert scene.triangle_instance_ids.shape == (scene.triangles.shape[0],)
    assert set(np.unique(scene.triangle_instance_ids).tolist()) <= set(scene.instances)


# ---------------------------------------------------------------- doors


@pytest.mark.parametrize("seed", SEEDS)
def test_doors_have_width_and_lintel(houses: dict[int, Scene], seed: int) -> None:
    """Each door has a door_frame (lintel) box on its floor spanning the door centre in xy,
    whose underside is at the door height.

    (Arches up to 1.5 m wide have lintel corners 0.75 m from the centre, so "a lintel vertex
    within 0.6 m of the centre" would not hold for them.)
    """
    scene = houses[seed]
    z = {f.index: f.z_m for f in scene.floors}
    lintels = []  # (floor, xyz min, xyz max)
    for i in scene.instances_of("door_frame"):
        corners = scene.vertices_world[scene.triangles[scene.triangle_instance_ids == i].reshape(-1)]
        if len(corners):
            lintels.append((scene.instances[i].floor, corners.min(axis=0), corners.max(axis=0)))
    assert scene.doors
    for door in scene.doors:
        assert 0.6 <= door.width_m <= 1.6
        x, y = door.center_xy
        z_underside = z[door.floor] + door.height_m
        assert any(
            floor == door.floor
            and lo[0] - 1e-6 <= x <= hi[0] + 1e-6
            and lo[1] - 1e-6 <= y <= hi[1] + 1e-6
            and lo[2] == pytest.approx(z_underside, abs=1e-6)
            and max(hi[0] - lo[0], hi[1] - lo[1]) >= door.width_m - 1e-6  # along the wall
            for floor, lo, hi in lintels
        ), door
