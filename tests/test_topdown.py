"""Top-down debug rendering of a generated two-storey house (datasets/topdown.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from aerrnav.datasets.episode import Episode, ObjectGoal, ViewPoint
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.navgraph import NavGraph, build_navgraph
from aerrnav.datasets.scene import Scene
from aerrnav.datasets.topdown import (
    CATEGORY_COLORS,
    END,
    STAIRS,
    START,
    TITLE_PX,
    TRAJECTORY,
    VIEW_POINT,
    WALKABLE,
    PanelFrame,
    panel_frame,
    pixel_to_world,
    render_topdown,
    save_png,
    world_to_pixel,
)


def _walk_from(navgraph: NavGraph, entry_xyz: tuple[float, float, float]) -> np.ndarray:
    """(N,3) shortest path from the node farthest (geodesically) from `entry_xyz` on its floor to it."""
    entry = navgraph.nearest_node(np.array(entry_xyz))
    assert entry >= 0
    dist, pred = navgraph.distance_field(np.array([entry]))
    same_floor = np.abs(navgraph.node_xyz[:, 2] - entry_xyz[2]) < 0.1
    far = int(np.argmax(np.where(np.isfinite(dist) & same_floor, dist, -1.0)))
    return navgraph.node_xyz[navgraph.path_to_source(far, pred)]


@pytest.fixture(scope="module")
def house() -> tuple[Scene, NavGraph, np.ndarray]:
    """Seeded 2-storey house, its navgraph and a trajectory floor 0 -> stairs -> floor 1."""
    scene = generate_house(0, HouseConfig(n_floors=(2, 2)))
    navgraph = build_navgraph(scene)
    stair = scene.stairs[0]
    bottom, top = np.array(stair.bottom_entry_xyz), np.array(stair.top_entry_xyz)
    climb = bottom + np.linspace(0.0, 1.0, 20)[:, None] * (top - bottom)
    trajectory = np.vstack(
        [_walk_from(navgraph, stair.bottom_entry_xyz), climb, _walk_from(navgraph, stair.top_entry_xyz)[::-1]]
    )
    return scene, navgraph, trajectory


def _fraction(image: np.ndarray, color: tuple[int, int, int]) -> float:
    """Share of the pixels of `image` that have exactly `color`."""
    return float(np.all(image == np.array(color, np.uint8), axis=-1).mean())


def _has(image: np.ndarray, color: tuple[int, int, int]) -> bool:
    return _fraction(image, color) > 0


def test_panels_and_colours(house: tuple[Scene, NavGraph, np.ndarray]) -> None:
    scene, navgraph, trajectory = house
    assert len(scene.floors) == 2 and scene.stairs
    image = render_topdown(scene, navgraph, trajectory)
    frame = panel_frame(scene, 25.0)
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == len(scene.floors) * frame.width_px  # one panel per floor, side by side
    assert image.shape[0] > frame.height_px  # panels plus the legend strip
    panels = [image[: frame.height_px, k * frame.width_px : (k + 1) * frame.width_px] for k in range(2)]
    for panel in panels:
        assert _has(panel, WALKABLE) and _has(panel, STAIRS) and _has(panel, TRAJECTORY)
    assert _has(panels[0], START) and not _has(panels[1], START)  # starts downstairs ...
    assert _has(panels[1], END) and not _has(panels[0], END)  # ... and ends upstairs
    assert any(_has(image[: frame.height_px], c) for c in CATEGORY_COLORS.values())


def test_deterministic_and_optional_layers(house: tuple[Scene, NavGraph, np.ndarray]) -> None:
    scene, navgraph, trajectory = house
    first = render_topdown(scene, navgraph, trajectory)
    assert np.array_equal(first, render_topdown(scene, navgraph, trajectory))
    bare = render_topdown(scene)  # no navgraph, no trajectory
    assert bare.shape == first.shape
    maps, bare_maps = first[: panel_frame(scene, 25.0).height_px], bare[: panel_frame(scene, 25.0).height_px]
    assert _fraction(maps, WALKABLE) > 0.2 and _fraction(bare_maps, WALKABLE) < 0.01  # (text antialiasing)
    assert not _has(bare_maps, TRAJECTORY) and _has(bare_maps, STAIRS)
    big = render_topdown(scene, px_per_m=40.0)
    assert big.shape[1] == 2 * panel_frame(scene, 40.0).width_px


def test_episode_view_points(house: tuple[Scene, NavGraph, np.ndarray]) -> None:
    scene, navgraph, trajectory = house
    goal_xyz = tuple(float(v) for v in trajectory[-1])
    goal = ObjectGoal(1, "bed", goal_xyz, (ViewPoint(goal_xyz),))
    start = tuple(float(v) for v in trajectory[0])
    episode = Episode("0", scene.name, start, 0.0, "bed", (goal,), 1.0, 1.0)
    image = render_topdown(scene, navgraph, episode=episode)
    frame = panel_frame(scene, 25.0)
    upstairs = image[: frame.height_px, frame.width_px :]
    assert _has(upstairs, VIEW_POINT) and not _has(image[: frame.height_px, : frame.width_px], VIEW_POINT)


@pytest.mark.parametrize(
    ("xy", "colrow"),
    [((0.0, 10.0), (0, 0)), ((1.0, 9.0), (20, 20)), ((-0.5, 10.5), (-10, -10)), ((2.0, 10.0), (40, 0))],
)
def test_world_pixel_mapping(xy: tuple[float, float], colrow: tuple[int, int]) -> None:
    """x grows to the right, y upward; rows start below the title strip."""
    frame = PanelFrame(x_min_m=0.0, y_max_m=10.0, px_per_m=20.0, width_px=200, height_px=200 + TITLE_PX)
    expected = [colrow[0], colrow[1] + TITLE_PX]
    assert world_to_pixel(np.array(xy), frame).tolist() == [expected]
    assert np.allclose(pixel_to_world(np.array(expected), frame), [xy])


def test_save_png_round_trip(tmp_path, house: tuple[Scene, NavGraph, np.ndarray]) -> None:
    scene, navgraph, trajectory = house
    image = render_topdown(scene, navgraph, trajectory)
    path = save_png(tmp_path / "sub" / "topdown.png", image)
    loaded = cv2.imread(str(path))
    assert loaded is not None and np.array_equal(cv2.cvtColor(loaded, cv2.COLOR_BGR2RGB), image)
