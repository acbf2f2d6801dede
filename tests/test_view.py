"""Point-cloud and BEV-layer pictures (mapping3d/view.py), headless."""

from __future__ import annotations

import math
import sys

import cv2
import numpy as np
import pytest
from aerrnav.mapping3d import view as view_mod
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.view import (
    BUILDING_CUTAWAY,
    LayerViewConfig,
    NoDisplayError,
    ViewConfig,
    box_from_rect,
    palette_for_floors,
    points_in_polygon,
    render_floor_layers_png,
    render_point_cloud_png,
    view,
)
from pydantic import ValidationError

STOREY_M = 2.8
STAIRS_RECT = (0.5, 1.0, 1.5, 4.0)  # xmin, ymin, xmax, ymax (m)
FLAT = dict(height_shading=0.0, edge_shading=0.0)  # exact colours, for colour checks


def _slab(rng: np.random.Generator, x: tuple[float, float], y: tuple[float, float], z: float, n: int) -> np.ndarray:
    return np.c_[rng.uniform(*x, n), rng.uniform(*y, n), np.full(n, z)]


@pytest.fixture(scope="module")
def cloud() -> dict:
    """Two slabs (floor 1 covers only the left half), a stair ramp between them, a trajectory."""
    rng = np.random.default_rng(0)
    floor0 = _slab(rng, (0.0, 8.0), (0.0, 6.0), 0.0, 40_000)
    floor1 = _slab(rng, (2.0, 4.5), (0.0, 6.0), STOREY_M, 15_000)
    t = rng.uniform(0.0, 1.0, 6_000)
    ramp = np.c_[rng.uniform(0.5, 1.5, 6_000), 1.0 + 3.0 * t, STOREY_M * t]
    points = np.vstack([floor0, floor1, ramp])
    floor_index = (points[:, 2] > STOREY_M - 0.3).astype(np.int64)
    trajectory = np.vstack([
        np.c_[np.linspace(7.0, 1.0, 20), np.full(20, 0.5), np.full(20, 0.1)],
        np.c_[np.full(20, 1.0), np.linspace(1.0, 4.0, 20), np.linspace(0.1, STOREY_M + 0.1, 20)],
        np.c_[np.linspace(1.0, 4.0, 10), np.full(10, 4.5), np.full(10, STOREY_M + 0.1)],
    ])
    boxes = [box_from_rect(STAIRS_RECT, 0.0, STOREY_M)]
    return dict(points=points, floor_index=floor_index, trajectory=trajectory, boxes=boxes)


def _count(image: np.ndarray, rgb) -> int:
    return int(np.all(image == np.asarray(rgb, np.uint8), axis=-1).sum())


def test_picture_shape_and_colours(cloud):
    config = ViewConfig(width_px=640, height_px=480, **FLAT)
    image = render_point_cloud_png(cloud["points"], None, cloud["floor_index"], cloud["boxes"], cloud["trajectory"], config)
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    assert np.mean(np.any(image != 255, axis=-1)) > 0.1  # not blank
    palette = palette_for_floors(2)
    assert _count(image, palette[0]) > 500
    assert _count(image, palette[1]) > 500
    assert _count(image, config.stairs_rgb) > 50
    assert _count(image, config.trajectory_rgb) > 50


def test_without_floor_index_uses_point_colours(cloud):
    colors = np.tile(np.array([[10, 200, 90]], np.uint8), (len(cloud["points"]), 1))
    config = ViewConfig(width_px=320, height_px=240, stairs_mode="edges", **FLAT)
    image = render_point_cloud_png(cloud["points"], colors, None, (), None, config)
    assert _count(image, (10, 200, 90)) > 1000
    assert _count(image, palette_for_floors(1)[0]) == 0


@pytest.mark.parametrize(
    "overrides",
    [
        dict(projection="orthographic", elevation_deg=30.0, azimuth_deg=20.0),
        dict(projection="perspective", fov_deg=60.0),
        dict(projection="orthographic", elevation_deg=90.0),  # straight down
        dict(point_size_px=1),
        dict(point_size_px=5, stairs_mode="tint"),
        dict(explode="up"),
        dict(explode="auto", cutaway_above_floor_m=1.0),
        dict(explode="up", elevation_deg=90.0),  # too steep to lift: moved sideways
    ],
)
def test_camera_options_draw_the_cloud(cloud, overrides):
    config = ViewConfig(width_px=320, height_px=240, **overrides)
    image = render_point_cloud_png(cloud["points"], None, cloud["floor_index"], cloud["boxes"], cloud["trajectory"], config)
    assert image.shape == (240, 320, 3)
    assert np.mean(np.any(image[: 240 - 30] != 255, axis=-1)) > 0.05


def test_orthographic_and_perspective_differ(cloud):
    args = (cloud["points"], None, cloud["floor_index"], cloud["boxes"], cloud["trajectory"])
    ortho = render_point_cloud_png(*args, ViewConfig(width_px=320, height_px=240))
    persp = render_point_cloud_png(*args, ViewConfig(width_px=320, height_px=240, projection="perspective"))
    assert np.mean(ortho != persp) > 0.01


def test_side_explode_puts_floors_side_by_side(cloud):
    config = ViewConfig(width_px=640, height_px=480, explode="side", stairs_mode="tint", **FLAT)
    image = render_point_cloud_png(cloud["points"], None, cloud["floor_index"], cloud["boxes"], cloud["trajectory"], config)
    palette = palette_for_floors(2)
    cols0 = np.nonzero(np.all(image == palette[0], axis=-1))[1]
    cols1 = np.nonzero(np.all(image == palette[1], axis=-1))[1]
    assert cols0.size and cols1.size
    assert np.percentile(cols0, 99) < np.percentile(cols1, 1)  # floor 1 moved to the right


def test_cutaway_removes_ceilings_keeps_stairs():
    rng = np.random.default_rng(1)
    floor = _slab(rng, (0.0, 6.0), (0.0, 6.0), 0.0, 30_000)
    ceiling = _slab(rng, (0.0, 6.0), (0.0, 6.0), 2.6, 30_000)
    t = rng.uniform(0.0, 1.0, 5_000)
    ramp = np.c_[rng.uniform(0.5, 1.5, 5_000), 1.0 + 3.0 * t, 2.5 * t]
    points = np.vstack([floor, ceiling, ramp])
    colors = np.zeros_like(points, dtype=np.uint8)
    colors[: len(floor)] = (0, 0, 255)
    colors[len(floor) : len(floor) + len(ceiling)] = (255, 0, 255)
    boxes = [box_from_rect(STAIRS_RECT, 0.0, 2.5)]
    config = dict(width_px=320, height_px=240, stairs_mode="tint", color_by_floor=False, **FLAT)
    plain = render_point_cloud_png(points, colors, None, boxes, None, ViewConfig(**config))
    cut = render_point_cloud_png(points, colors, None, boxes, None, ViewConfig(cutaway_above_floor_m=1.2, **config))
    assert _count(plain, (255, 0, 255)) > 1000 and _count(cut, (255, 0, 255)) == 0
    assert _count(cut, (0, 0, 255)) > 3 * _count(plain, (0, 0, 255))  # the ceiling hid most of the room
    high_stairs = np.vstack([floor, ramp[ramp[:, 2] > 1.5]])
    stairs_only_high = render_point_cloud_png(
        high_stairs, None, None, boxes, None, ViewConfig(cutaway_above_floor_m=1.2, **config), floor_z_m=[0.0]
    )
    assert _count(stairs_only_high, (255, 140, 0)) > 50  # stair points above the cut survive
    clipped = render_point_cloud_png(points, colors, None, boxes, None, ViewConfig(clip_above_m=2.0, **config))
    assert _count(clipped, (255, 0, 255)) == 0


def test_splats_close_the_gaps_between_points():
    rng = np.random.default_rng(2)
    points = _slab(rng, (0.0, 4.0), (0.0, 4.0), 0.0, 20_000)
    config = ViewConfig(width_px=400, height_px=330, legend=False, **FLAT)
    image = render_point_cloud_png(points, None, None, (), None, config)
    drawn = np.any(image != 255, axis=-1).astype(np.uint8)
    outside = drawn.copy()
    mask = np.zeros((drawn.shape[0] + 2, drawn.shape[1] + 2), np.uint8)
    cv2.floodFill(outside, mask, (0, 0), 2)
    holes = int((outside == 0).sum())
    assert drawn.sum() > 10_000 and holes < 0.01 * drawn.sum()


def test_bad_clouds_raise():
    with pytest.raises(ValueError, match="empty"):
        render_point_cloud_png(np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        render_point_cloud_png(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="clipped away"):
        render_point_cloud_png(np.ones((10, 3)), config=ViewConfig(clip_above_m=0.0))
    with pytest.raises(ValueError, match="floor_index"):
        render_point_cloud_png(np.ones((10, 3)), floor_index=np.zeros(3))


def test_configs_are_frozen_and_strict():
    with pytest.raises(ValidationError):
        ViewConfig(no_such_field=1)
    with pytest.raises(ValidationError):
        BUILDING_CUTAWAY.width_px = 10
    with pytest.raises(ValidationError):
        LayerViewConfig(px_per_cell=0)


def test_palette_is_distinct():
    assert palette_for_floors(0).shape == (0, 3)
    palette = palette_for_floors(12)
    assert palette.shape == (12, 3) and palette.dtype == np.uint8
    assert len({tuple(c) for c in palette}) == 12
    assert not any(tuple(c) in {(255, 140, 0), (220, 20, 20)} for c in palette)  # stairs, trajectory


@pytest.mark.parametrize(
    ("polygon", "xy", "inside"),
    [
        ([[0, 0], [2, 0], [2, 2], [0, 2]], [[1, 1], [3, 1], [-0.1, 1]], [True, False, False]),
        ([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]], [[0.5, 2.5], [2, 2], [2.5, 0.5]], [True, False, True]),
        ([[0, 0], [1, 0]], [[0.5, 0.0]], [False]),  # degenerate
    ],
)
def test_points_in_polygon(polygon, xy, inside):
    assert points_in_polygon(np.array(xy, float), polygon).tolist() == inside


def test_view_without_display_needs_out_png(cloud, monkeypatch, tmp_path):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(NoDisplayError):
        view(cloud["points"], floor_index=cloud["floor_index"])
    out = view(cloud["points"], floor_index=cloud["floor_index"], config=ViewConfig(width_px=200, height_px=150),
               out_png=tmp_path / "sub" / "cloud.png")
    assert out == tmp_path / "sub" / "cloud.png"
    assert cv2.imread(str(out)).shape == (150, 200, 3)


def test_view_with_display_opens_open3d(cloud, monkeypatch):
    o3d = pytest.importorskip("open3d")
    shown: list = []
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(o3d.visualization, "draw_geometries", lambda geometries, **kw: shown.append(geometries))
    assert view(cloud["points"], None, cloud["floor_index"], cloud["boxes"], cloud["trajectory"]) is None
    (geometries,) = shown
    assert isinstance(geometries[0], o3d.geometry.PointCloud) and len(geometries[0].points) == len(cloud["points"])
    assert sum(isinstance(g, o3d.geometry.LineSet) for g in geometries) == 2  # stair box, trajectory
    assert view_mod.has_display()


# --------------------------------------------------------------------------- BEV layers

LAYER = LayerViewConfig(px_per_cell=3)


@pytest.fixture(scope="module")
def layers() -> tuple[dict, GridFrame]:
    frame = GridFrame((-1.0, 2.0), 0.05, (120, 80))  # 6 m along x, 4 m along y
    explored = np.zeros(frame.shape, bool)
    explored[:80] = True
    obstacle = np.zeros(frame.shape, bool)
    obstacle[:80, :3] = True
    obstacle[-1, -1] = True  # the cell at max x, max y: top right of the picture
    inflated = np.zeros(frame.shape, bool)
    inflated[:80, 3:6] = True
    stairs = np.zeros(frame.shape, bool)
    stairs[10:20, 40:70] = True
    return dict(explored=explored, obstacle=obstacle, inflated=inflated, stairs=stairs), frame


def test_layer_picture_colours_and_orientation(layers):
    maps, frame = layers
    door = ((2.0, 4.0), 1.0, 0.0)  # wall along y: a vertical segment
    trajectory = np.c_[np.linspace(-0.5, 2.5, 10), np.full(10, 3.0)]
    image = render_floor_layers_png(maps, frame, [], [door], trajectory, LAYER)
    h_map, w_map = 80 * 3, 120 * 3
    assert image.shape == (h_map + 30, max(w_map, 520), 3)
    for rgb in (LAYER.unknown_rgb, LAYER.explored_rgb, LAYER.obstacle_rgb, LAYER.inflated_rgb, LAYER.stairs_rgb,
                LAYER.door_rgb, LAYER.trajectory_rgb):
        assert _count(image[:h_map], rgb) > 10, rgb
    assert np.all(image[:3, w_map - 3 : w_map] == 0)  # obstacle at (max x, max y) is top right
    assert np.all(image[h_map - 3 : h_map, 200] == 0)  # the j < 3 wall along the bottom edge (y min)
    rows, cols = np.nonzero(np.all(image[:h_map] == LAYER.door_rgb, axis=-1))
    assert np.ptp(rows) > 3 * np.ptp(cols)  # the door runs along its wall, perpendicular to the normal
    assert abs(np.median(cols) - (2.0 - -1.0) / 0.05 * 3) <= 2  # x = 2 m, 3 m right of the origin
    assert abs(np.median(rows) - (6.0 - 4.0) / 0.05 * 3) <= 2  # y = 4 m, 2 m below the top (y = 6 m)


def test_layer_picture_skips_missing_layers_and_checks_shapes(layers):
    maps, frame = layers
    only_explored = render_floor_layers_png({"explored": maps["explored"]}, frame, config=LAYER)[: 80 * 3]
    assert _count(only_explored, LAYER.inflated_rgb) == 0 and _count(only_explored, LAYER.stairs_rgb) == 0
    stairs_polygon = [np.array([[0.0, 3.0], [1.0, 3.0], [1.0, 5.0], [0.0, 5.0]])]
    with_polygon = render_floor_layers_png({"explored": maps["explored"]}, frame, stairs_polygon, config=LAYER)
    assert _count(with_polygon, LAYER.stairs_rgb) > 50
    with pytest.raises(ValueError, match="shape"):
        render_floor_layers_png({"obstacle": np.zeros((3, 3), bool)}, frame)
    titled = render_floor_layers_png({}, frame, config=LAYER, title="floor 1")
    assert titled.shape[0] == 80 * 3 + 26 + 30


def test_scale_bar_is_one_metre(layers):
    _, frame = layers
    image = render_floor_layers_png({}, frame, config=LayerViewConfig(px_per_cell=2, legend=False))
    h = image.shape[0]
    bar_row = np.all(image[h - 12, :80] == 0, axis=-1)  # the bar's row, chip border included
    runs = np.split(np.flatnonzero(bar_row), np.flatnonzero(np.diff(np.flatnonzero(bar_row)) > 1) + 1)
    longest = max(runs, key=len)
    assert math.isclose(longest[-1] - longest[0], 1.0 / 0.05 * 2, abs_tol=3)
