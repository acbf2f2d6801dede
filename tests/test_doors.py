"""Door / opening detection from geometry (mapping3d/doors.py): synthetic walls and generated houses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.mapping3d.doors import DoorConfig, DoorDetection, detect_doors, merge_doors
from aerrnav.mapping3d.grid import GridFrame

CELL_M = 0.05
CEILING_M = 2.6
DOOR_TOP_M = 2.05
WALL_T_M = 0.1


# ---------------------------------------------------------------- helpers


def bin_points(
    points_world: np.ndarray, frame: GridFrame, floor_z_m: float, config: DoorConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points → (wall_counts, lintel_counts) uint16 layers by height above the floor."""
    dz = points_world[:, 2] - floor_z_m
    i, j, inside = frame.ij_from_xy(points_world[:, :2])
    layers = []
    for lo, hi in (config.wall_band_m, config.lintel_band_m):
        keep = inside & (dz >= lo) & (dz <= hi)
        counts = np.zeros(frame.shape, np.int64)
        np.add.at(counts, (i[keep], j[keep]), 1)
        layers.append(np.minimum(counts, np.iinfo(np.uint16).max).astype(np.uint16))
    return layers[0], layers[1]


def box_surface_points(
    rng: np.random.Generator, lo: tuple[float, float, float], hi: tuple[float, float, float], per_m2: float
) -> np.ndarray:
    """Points uniformly on the six faces of an axis-aligned box, `per_m2` points per square metre."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    size = hi_a - lo_a
    out = []
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        n = math.ceil(size[a] * size[b] * per_m2)
        for side in (lo_a[axis], hi_a[axis]):
            p = lo_a + rng.random((n, 3)) * size
            p[:, axis] = side
            out.append(p)
    return np.concatenate(out) if out else np.zeros((0, 3))


def wall_scene_points(
    boxes_uvz: list[tuple[tuple[float, float, float], tuple[float, float, float]]],
    yaw_rad: float,
    origin_xy: tuple[float, float],
    per_m2: float = 2000.0,
    seed: int = 0,
) -> np.ndarray:
    """Points of boxes given in a wall frame (u along the wall, v across, z up), placed in the world."""
    rng = np.random.default_rng(seed)
    p = np.concatenate([box_surface_points(rng, lo, hi, per_m2) for lo, hi in boxes_uvz])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    xy = np.stack(
        [origin_xy[0] + c * p[:, 0] - s * p[:, 1], origin_xy[1] + s * p[:, 0] + c * p[:, 1]], axis=1
    )
    return np.column_stack([xy, p[:, 2]])


def wall_with_gap(
    width_m: float | None, lintel: bool = True, half_length_m: float = 2.5, gap_center_u: float = 0.0
) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """A straight wall in the wall frame with one gap (None: no gap), its lintel, and the floor."""
    h = WALL_T_M / 2
    boxes = [((-half_length_m - 1.0, -2.0, -0.05), (half_length_m + 1.0, 2.0, 0.0))]  # floor slab
    if width_m is None:
        boxes.append(((-half_length_m, -h, 0.0), (half_length_m, h, CEILING_M)))
        return boxes
    a, b = gap_center_u - width_m / 2, gap_center_u + width_m / 2
    boxes += [((-half_length_m, -h, 0.0), (a, h, CEILING_M)), ((b, -h, 0.0), (half_length_m, h, CEILING_M))]
    if lintel:
        boxes.append(((a, -h, DOOR_TOP_M), (b, h, CEILING_M)))
    return boxes


def layers_for(
    points: np.ndarray,
    center_xy: tuple[float, float],
    extent_m: float = 8.0,
    config: DoorConfig | None = None,
):
    config = config or DoorConfig()
    frame = GridFrame.centred(center_xy, extent_m, CELL_M)
    wall, lintel = bin_points(points, frame, 0.0, config)
    explored = np.ones(frame.shape, bool)
    return wall, lintel, explored, frame


def axial_error_deg(a_rad: float, b_rad: float) -> float:
    d = abs(a_rad - b_rad) % math.pi
    return math.degrees(min(d, math.pi - d))


# ---------------------------------------------------------------- synthetic walls

CENTRE_XY = (1.37, -0.62)  # off the cell lattice on purpose


@pytest.mark.parametrize("width_m", [0.7, 0.9, 1.2, 1.5])
@pytest.mark.parametrize("wall_yaw_deg", [0.0, 90.0, 45.0, 17.0])
def test_single_opening_is_found(width_m: float, wall_yaw_deg: float) -> None:
    yaw = math.radians(wall_yaw_deg)
    points = wall_scene_points(wall_with_gap(width_m), yaw, CENTRE_XY)
    wall, lintel, explored, frame = layers_for(points, CENTRE_XY)
    doors = detect_doors(wall, lintel, explored, frame, floor_id=3)
    assert len(doors) == 1, doors
    door = doors[0]
    assert math.dist(door.center_xy_m, CENTRE_XY) < 0.15
    assert abs(door.width_m - width_m) < 0.15
    assert axial_error_deg(door.normal_yaw_rad, yaw + math.pi / 2) < 10.0
    assert 0.0 <= door.normal_yaw_rad < math.pi
    assert door.floor_id == 3
    assert 0.5 < door.confidence <= 1.0
    assert door.n_cells > 0


def test_sparse_points_still_give_the_door() -> None:
    """Few points per cell (the lintel's underside mostly empty) still give one door."""
    points = wall_scene_points(wall_with_gap(0.9), 0.3, CENTRE_XY, per_m2=300.0, seed=4)
    wall, lintel, explored, frame = layers_for(points, CENTRE_XY)
    doors = detect_doors(wall, lintel, explored, frame, floor_id=0)
    assert len(doors) == 1
    assert abs(doors[0].width_m - 0.9) < 0.15


def test_wall_seen_from_one_side_only() -> None:
    """Depth sees only surfaces facing the camera: keep the −v face of walls and lintel."""
    points = wall_scene_points(wall_with_gap(1.0), 0.0, CENTRE_XY)
    keep = points[:, 1] <= CENTRE_XY[1] + 1e-9  # the wall frame equals the world frame shifted
    wall, lintel, explored, frame = layers_for(points[keep], CENTRE_XY)
    doors = detect_doors(wall, lintel, explored, frame, floor_id=0)
    assert len(doors) == 1
    assert math.dist(doors[0].center_xy_m, CENTRE_XY) < 0.15
    assert abs(doors[0].width_m - 1.0) < 0.15


@pytest.mark.parametrize("wall_yaw_deg", [0.0, 45.0])
def test_lintel_seen_from_below_only(wall_yaw_deg: float) -> None:
    """In the lintel band only the lintel's underside returns points (no wall faces up there)."""
    points = wall_scene_points(wall_with_gap(0.8), math.radians(wall_yaw_deg), CENTRE_XY, per_m2=800.0)
    z = points[:, 2]
    keep = ~((z > 1.9) & (z < 2.4)) | np.isclose(z, DOOR_TOP_M)
    wall, lintel, explored, frame = layers_for(points[keep], CENTRE_XY)
    doors = detect_doors(wall, lintel, explored, frame, floor_id=0)
    assert len(doors) == 1
    assert math.dist(doors[0].center_xy_m, CENTRE_XY) < 0.15
    assert abs(doors[0].width_m - 0.8) < 0.15


def test_unexplored_opening_is_not_reported() -> None:
    points = wall_scene_points(wall_with_gap(0.9), 0.0, CENTRE_XY)
    wall, lintel, _, frame = layers_for(points, CENTRE_XY)
    explored = np.zeros(frame.shape, bool)
    assert detect_doors(wall, lintel, explored, frame, floor_id=0) == []


def test_partly_seen_lintel_snaps_to_the_jambs() -> None:
    """The 0.2 m of the lintel next to one jamb unseen: the width still runs jamb to jamb, confidence drops."""
    width_m = 1.0
    points = wall_scene_points(wall_with_gap(width_m), 0.0, CENTRE_XY)
    wall, lintel, explored, frame = layers_for(points, CENTRE_XY)
    centres = frame.xy_from_ij(
        *np.meshgrid(np.arange(frame.shape[0]), np.arange(frame.shape[1]), indexing="ij")
    )
    u = centres[..., 0] - CENTRE_XY[0]
    explored &= ~((u > -width_m / 2) & (u < -width_m / 2 + 0.2))
    doors = detect_doors(wall, lintel, explored, frame, floor_id=0)
    assert len(doors) == 1
    assert abs(doors[0].width_m - width_m) < 0.15
    assert math.dist(doors[0].center_xy_m, CENTRE_XY) < 0.15
    assert 0.5 <= doors[0].confidence < 0.95


def test_scattered_lintel_band_points_do_not_break_the_door() -> None:
    """1 % of all cells get a spurious lintel-band point (flying pixels, lamps): still exactly one door."""
    points = wall_scene_points(wall_with_gap(0.9), math.radians(30.0), CENTRE_XY)
    wall, lintel, explored, frame = layers_for(points, CENTRE_XY)
    rng = np.random.default_rng(1)
    lintel = lintel + (rng.random(lintel.shape) < 0.01).astype(np.uint16)
    doors = detect_doors(wall, lintel, explored, frame, floor_id=0)
    assert len(doors) == 1
    assert math.dist(doors[0].center_xy_m, CENTRE_XY) < 0.15
    assert abs(doors[0].width_m - 0.9) < 0.15


def _shelf(
    size_u: float, size_v: float
) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    floor = ((-3.0, -3.0, -0.05), (3.0, 3.0, 0.0))
    return [floor, ((-size_u / 2, -size_v / 2, 1.98), (size_u / 2, size_v / 2, 2.02))]


def _two_walls_far_apart() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """A door-shaped beam over open floor, walls along its axis but 1 m beyond its ends."""
    h = WALL_T_M / 2
    return [
        ((-4.0, -2.0, -0.05), (4.0, 2.0, 0.0)),
        ((-3.0, -h, 0.0), (-1.45, h, CEILING_M)),
        ((1.45, -h, 0.0), (3.0, h, CEILING_M)),
        ((-0.45, -h, DOOR_TOP_M), (0.45, h, CEILING_M)),
    ]


def _stairs_between_walls() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """A straight flight (solid steps, as houses.py builds them) between two side walls: the tread whose
    top is in the lintel band is a strip flanked by walls, but nobody walks through it."""
    h = WALL_T_M / 2
    boxes = [((-3.0, -3.0, -0.05), (3.0, 5.0, 0.0))]
    boxes += [((-0.5, k * 0.28, 0.0), (0.5, (k + 1) * 0.28, (k + 1) * 0.19)) for k in range(14)]
    boxes += [
        ((-0.5 - 2 * h, -0.5, 0.0), (-0.5, 4.5, CEILING_M)),
        ((0.5, -0.5, 0.0), (0.5 + 2 * h, 4.5, CEILING_M)),
    ]
    return boxes


def _shelf_in_alcove() -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """A shelf at door-top height in a 1 m alcove: flanked, but its back is a wall."""
    h = WALL_T_M / 2
    return [
        ((-3.0, -3.0, -0.05), (3.0, 3.0, 0.0)),
        ((-2.0, -2 * h, 0.0), (2.0, 0.0, CEILING_M)),
        ((-0.5 - 2 * h, 0.0, 0.0), (-0.5, 0.6, CEILING_M)),
        ((0.5, 0.0, 0.0), (0.5 + 2 * h, 0.6, CEILING_M)),
        ((-0.5, 0.0, 1.97), (0.5, 0.3, 2.0)),
    ]


NEGATIVE_CASES = {
    "wall without openings": wall_with_gap(None),
    "opening without lintel": wall_with_gap(0.9, lintel=False),
    "a wall that ends": [
        ((-3.0, -2.0, -0.05), (3.0, 2.0, 0.0)),
        ((-2.5, -0.05, 0.0), (0.0, 0.05, CEILING_M)),
    ],
    "shelf over open floor": _shelf(1.0, 0.1),
    "high table top": _shelf(1.2, 0.8),
    "beam between far walls": _two_walls_far_apart(),
    "0.3 m gap": wall_with_gap(0.3),
    "2.5 m gap": wall_with_gap(2.5, half_length_m=3.0),
    "stair tread between side walls": _stairs_between_walls(),
    "shelf in an alcove": _shelf_in_alcove(),
}


@pytest.mark.parametrize("case", list(NEGATIVE_CASES))
@pytest.mark.parametrize("wall_yaw_deg", [0.0, 45.0])
def test_no_door(case: str, wall_yaw_deg: float) -> None:
    points = wall_scene_points(NEGATIVE_CASES[case], math.radians(wall_yaw_deg), CENTRE_XY)
    wall, lintel, explored, frame = layers_for(points, CENTRE_XY, extent_m=10.0)
    assert detect_doors(wall, lintel, explored, frame, floor_id=0) == []


def test_two_doors_in_one_wall() -> None:
    h = WALL_T_M / 2
    boxes = [
        ((-4.0, -2.0, -0.05), (4.0, 2.0, 0.0)),
        ((-3.5, -h, 0.0), (-1.5, h, CEILING_M)),
        ((-0.6, -h, 0.0), (0.8, h, CEILING_M)),
        ((2.0, -h, 0.0), (3.5, h, CEILING_M)),
        ((-1.5, -h, DOOR_TOP_M), (-0.6, h, CEILING_M)),
        ((0.8, -h, DOOR_TOP_M), (2.0, h, CEILING_M)),
    ]
    points = wall_scene_points(boxes, 0.0, (0.0, 0.0))
    wall, lintel, explored, frame = layers_for(points, (0.0, 0.0), extent_m=9.0)
    doors = sorted(detect_doors(wall, lintel, explored, frame, floor_id=0), key=lambda d: d.center_xy_m[0])
    assert [d.center_xy_m[0] for d in doors] == pytest.approx([-1.05, 1.4], abs=0.1)
    assert [d.width_m for d in doors] == pytest.approx([0.9, 1.2], abs=0.1)


def test_shape_mismatch_is_an_error() -> None:
    frame = GridFrame((0.0, 0.0), CELL_M, (10, 10))
    with pytest.raises(ValueError, match="lintel_counts"):
        detect_doors(
            np.zeros((10, 10), np.uint16), np.zeros((9, 10), np.uint16), np.ones((10, 10), bool), frame, 0
        )


def test_config_is_frozen_and_strict() -> None:
    config = DoorConfig()
    with pytest.raises(ValueError):
        DoorConfig(width_m=1.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError):
        DoorConfig(width_range_m=(1.6, 0.6))
    with pytest.raises(ValueError):
        config.min_confidence = 0.1  # type: ignore[misc]


# ---------------------------------------------------------------- merging


def _det(
    x: float, y: float, width: float = 0.9, yaw: float = 0.0, conf: float = 0.6, floor: int = 0
) -> DoorDetection:
    return DoorDetection((x, y), width, yaw, floor, conf, 20)


MERGE_CASES = [
    # existing, new, expected count, description
    ([_det(0, 0)], [_det(0.1, 0.0, width=1.0)], 1, "same door seen again"),
    ([_det(0, 0)], [_det(1.0, 0.0)], 2, "another door along the wall"),
    ([_det(0, 0)], [_det(0.1, 0.0, floor=1)], 2, "same place, other floor"),
    ([_det(0, 0)], [_det(0.1, 0.0, yaw=math.pi / 2)], 2, "crossing walls"),
    ([_det(0, 0, yaw=0.02)], [_det(0.1, 0.0, yaw=math.pi - 0.02)], 1, "normals equal modulo π"),
    ([], [_det(0, 0), _det(2, 0)], 2, "first call"),
]


@pytest.mark.parametrize(("existing", "new", "n_expected", "why"), MERGE_CASES)
def test_merge_doors(existing, new, n_expected: int, why: str) -> None:
    merged = merge_doors(existing, new)
    assert len(merged) == n_expected, why


def test_merge_averages_and_raises_confidence() -> None:
    kept = _det(0.0, 0.0, width=0.8, yaw=0.02, conf=0.5)
    merged = merge_doors([kept], [_det(0.2, 0.0, width=1.0, yaw=math.pi - 0.02, conf=0.5)])
    (door,) = merged
    assert door.center_xy_m == pytest.approx((0.1, 0.0))
    assert door.width_m == pytest.approx(0.9)
    assert axial_error_deg(door.normal_yaw_rad, 0.0) < 1e-6
    assert door.confidence == pytest.approx(0.75)
    assert kept.confidence == 0.5  # inputs untouched


# ---------------------------------------------------------------- generated houses


def sampled_house(seed: int, n_points: int, n_floors: int = 1):
    """A generated house sampled densely on its surfaces (Open3D), a grid over it, all of it explored."""
    import open3d as o3d
    from aerrnav.datasets.houses import HouseConfig, generate_house

    scene = generate_house(seed, HouseConfig(n_floors=(n_floors, n_floors)))
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(scene.vertices_world.astype(np.float64)),
        o3d.utility.Vector3iVector(scene.triangles.astype(np.int32)),
    )
    o3d.utility.random.seed(seed)
    points = np.asarray(mesh.sample_points_uniformly(n_points).points)
    width, depth = scene.metadata["footprint_m"]
    pad = 0.5
    shape = (math.ceil((width + 2 * pad) / CELL_M), math.ceil((depth + 2 * pad) / CELL_M))
    frame = GridFrame((-pad, -pad), CELL_M, shape)
    centres = frame.xy_from_ij(*np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"))
    explored = (
        (centres[..., 0] >= 0)
        & (centres[..., 0] <= width)
        & (centres[..., 1] >= 0)
        & (centres[..., 1] <= depth)
    )
    return scene, points, frame, explored


def house_layers(seed: int, n_points: int = 600_000):
    """A one-storey generated house binned for its floor: (scene, wall, lintel, explored, frame)."""
    scene, points, frame, explored = sampled_house(seed, n_points)
    wall, lintel = bin_points(points, frame, scene.floors[0].z_m, DoorConfig())
    return scene, wall, lintel, explored, frame


def precision_recall(
    detections: list[DoorDetection], truth_xy: list[tuple[float, float]], match_m: float = 0.3
):
    """Greedy one-to-one matching by distance; (precision, recall, matched pairs)."""
    pairs = sorted(
        (math.dist(d.center_xy_m, t), k, m) for k, d in enumerate(detections) for m, t in enumerate(truth_xy)
    )
    used_d, used_t, matched = set(), set(), []
    for dist, k, m in pairs:
        if dist <= match_m and k not in used_d and m not in used_t:
            used_d.add(k)
            used_t.add(m)
            matched.append((k, m))
    precision = len(matched) / len(detections) if detections else 1.0
    recall = len(matched) / len(truth_xy) if truth_xy else 1.0
    return precision, recall, matched


@pytest.mark.parametrize("seed", range(5))
def test_generated_house_doors(seed: int) -> None:
    scene, wall, lintel, explored, frame = house_layers(seed)
    detections = detect_doors(wall, lintel, explored, frame, floor_id=0)
    truth = [d for d in scene.doors if d.floor == 0]
    precision, recall, matched = precision_recall(detections, [d.center_xy for d in truth])
    assert recall >= 0.9 and precision >= 0.9, (seed, precision, recall, detections)
    for k, m in matched:
        assert abs(detections[k].width_m - truth[m].width_m) < 0.15
        assert axial_error_deg(detections[k].normal_yaw_rad, truth[m].normal_yaw_rad) < 10.0


@pytest.mark.parametrize("seed", [0, 2])
def test_two_storey_house_with_stairs_and_arches(seed: int) -> None:
    """Stair bays open through a door or a wide arch (with a lintel, recorded in `scene.doors`); the
    stair treads whose tops fall in the lintel band must not count as doors."""
    scene, points, frame, explored = sampled_house(seed, n_points=1_200_000, n_floors=2)
    assert scene.stairs
    assert any(d.width_m > 1.05 for d in scene.doors)  # an arch (corridor width − 0.2 m)
    for floor in scene.floors:
        wall, lintel = bin_points(points, frame, floor.z_m, DoorConfig())
        detections = detect_doors(wall, lintel, explored, frame, floor_id=floor.index)
        truth = [d for d in scene.doors if d.floor == floor.index]
        precision, recall, matched = precision_recall(detections, [d.center_xy for d in truth])
        assert precision >= 0.9 and recall >= 0.9, (seed, floor.index, precision, recall)
        for k, m in matched:
            assert abs(detections[k].width_m - truth[m].width_m) < 0.15


def test_detect_doors_on_a_600_grid() -> None:
    """A 30 m × 30 m floor at 5 cm holding four houses: every house's doors are found (its speed
    is a figure of benchmarks/planning.py, not a test)."""
    _, wall_h, lintel_h, explored_h, _ = house_layers(0, n_points=200_000)
    wall = np.zeros((600, 600), np.uint16)
    lintel = np.zeros((600, 600), np.uint16)
    explored = np.zeros((600, 600), bool)
    ni, nj = wall_h.shape
    for oi, oj in ((0, 0), (300, 0), (0, 300), (300, 300)):  # four houses side by side
        wall[oi : oi + ni, oj : oj + nj] = wall_h[: 600 - oi, : 600 - oj]
        lintel[oi : oi + ni, oj : oj + nj] = lintel_h[: 600 - oi, : 600 - oj]
        explored[oi : oi + ni, oj : oj + nj] = explored_h[: 600 - oi, : 600 - oj]
    frame = GridFrame((0.0, 0.0), CELL_M, (600, 600))
    doors = detect_doors(wall, lintel, explored, frame, floor_id=0)
    assert len(doors) >= 4
