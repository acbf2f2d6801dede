"""Synthetic staircases: the walkable graph and the simulator's motion on stairs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from aerrnav.datasets.env import Action
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.navgraph import build_navgraph
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

from .synthetic import STOREY_M, staircase_scene

SMALL = SimConfig(width_px=64, height_px=48)


def _joined(scene) -> bool:
    graph = build_navgraph(scene)
    stair = scene.stairs[0]
    bottom, top = graph.locate(np.array(stair.bottom_entry_xyz)), graph.locate(np.array(stair.top_entry_xyz))
    assert bottom >= 0 and top >= 0, "stair entry points must be walkable"
    return bool(graph.component[bottom] == graph.component[top])


@pytest.mark.parametrize("kind", ["straight", "L", "U"])
@pytest.mark.parametrize("riser_m", [0.15, 0.19])
def test_stairs_join_the_floors(kind: str, riser_m: float) -> None:
    assert _joined(staircase_scene(kind, riser_m=riser_m))


def test_floors_connect_only_through_stairs() -> None:
    scene = staircase_scene("straight", with_stairs=False)
    graph = build_navgraph(scene)
    z = graph.node_xyz[:, 2]
    lower = set(graph.component[np.abs(z) < 0.05])
    upper = set(graph.component[np.abs(z - STOREY_M) < 0.05])
    assert lower and upper and not lower & upper


def test_riser_above_max_climb_blocks() -> None:
    assert not _joined(staircase_scene("straight", riser_m=0.25))


def _episode(xyz, yaw: float) -> Episode:
    return Episode("t", "synthetic", tuple(float(v) for v in xyz), yaw, "chair", (), 0.0, 0.0)


def test_agent_walks_up_and_down_a_staircase() -> None:
    scene = staircase_scene("straight")
    sim = EmbeddedSim(scene, SMALL)
    stair = scene.stairs[0]
    sim.reset(_episode(stair.bottom_entry_xyz, math.pi / 2))  # the flight rises toward +y
    heights = []
    for _ in range(40):
        obs = sim.step(Action.MOVE_FORWARD)
        heights.append(obs.pose.xyz_world[2])
    assert max(heights) == pytest.approx(STOREY_M, abs=1e-3)
    assert all(b >= a - 1e-6 for a, b in itertools.pairwise(heights))  # never falls back
    assert max(np.diff([0.0, *heights])) <= sim.config.body.max_climb_m + 1e-6
    for _ in range(6):
        sim.step(Action.TURN_LEFT)
    for _ in range(45):
        obs = sim.step(Action.MOVE_FORWARD)
    assert obs.pose.xyz_world[2] == pytest.approx(0.0, abs=1e-3)


def test_blocked_move_does_not_slide() -> None:
    scene = staircase_scene("straight")
    sim = EmbeddedSim(scene, SMALL)
    sim.reset(_episode((4.5, 4.0, 0.0), 0.0))  # facing the +x exterior wall at x = 6
    positions = [sim.step(Action.MOVE_FORWARD).pose.xyz_world for _ in range(12)]
    last = sim.step(Action.MOVE_FORWARD)
    assert last.collided
    assert last.pose.xyz_world == positions[-1]
    assert last.pose.xyz_world[1] == pytest.approx(4.0)  # no sideways component
    assert 6.0 - last.pose.xyz_world[0] >= sim.config.body.radius_m - 1e-6


def test_turns_and_tilt_limits() -> None:
    sim = EmbeddedSim(staircase_scene("straight"), SMALL)
    start = sim.reset(_episode((4.5, 4.0, 0.0), 0.0))
    assert sim.step(Action.TURN_LEFT).pose.yaw_rad == pytest.approx(math.radians(30))
    for _ in range(5):
        obs = sim.step(Action.LOOK_DOWN)
    assert obs.pose.pitch_rad == pytest.approx(-math.radians(60))
    assert start.depth_m.dtype == np.float32 and start.rgb.shape == (48, 64, 3)
    valid = start.depth_m[start.depth_m > 0]
    assert valid.min() >= 0.5 and valid.max() <= 5.0


def test_same_seed_same_observations() -> None:
    scene = staircase_scene("U")
    a = EmbeddedSim(scene, SMALL)
    b = EmbeddedSim(scene, SMALL)
    ep = _episode(scene.stairs[0].bottom_entry_xyz, 1.0)
    oa, ob = a.reset(ep), b.reset(ep)
    for action in [Action.MOVE_FORWARD, Action.TURN_RIGHT, Action.MOVE_FORWARD, Action.LOOK_UP]:
        oa, ob = a.step(action), b.step(action)
    assert oa.rgb.tobytes() == ob.rgb.tobytes() and oa.depth_m.tobytes() == ob.depth_m.tobytes()
    assert np.array_equal(oa.semantic_ids, ob.semantic_ids)


def test_unreachable_start_is_a_clear_error() -> None:
    from aerrnav.datasets.simulator import UnreachableStartError

    sim = EmbeddedSim(staircase_scene("straight"), SMALL)
    with pytest.raises(UnreachableStartError, match="start_position"):
        sim.reset(_episode((-5.0, -5.0, 0.0), 0.0))


def test_no_standing_place_under_a_step_edge() -> None:
    """Generated houses put a 2 cm floor finish on the slab; under the first tread's edge the
    slab shows through a column whose next surface (the tread, a riser up) is within max_climb:
    no walkable node may have another surface less than the body height above it."""
    from aerrnav.datasets.env import AgentBody
    from aerrnav.datasets.houses import HouseConfig, generate_house

    graph = build_navgraph(generate_house(204, HouseConfig(n_floors=(2, 3))))
    level, i, j = np.nonzero(graph.node_of >= 0)
    above = np.full(level.shape, np.inf)
    has_next = level + 1 < graph.heights.shape[0]
    nxt = graph.heights[np.minimum(level + 1, graph.heights.shape[0] - 1), i, j]
    above[has_next] = np.where(np.isnan(nxt[has_next]), np.inf, nxt[has_next] - graph.heights[level, i, j][has_next])
    assert level.size > 1000 and (above >= AgentBody().height_m).all()


def _locate_through_column_of(graph, xyz, tolerance_m=None) -> int:
    """`NavGraph.locate` as it was (the column through `column_of`'s array path): the reference."""
    tolerance = graph.body.max_climb_m + 0.05 if tolerance_m is None else tolerance_m
    with np.errstate(invalid="ignore"):
        i, j, inside = graph.column_of(np.asarray(xyz, float)[:2])
    if not inside[0]:
        return -1
    nodes = graph.node_of[:, i[0], j[0]]
    dz = np.where(nodes >= 0, np.abs(graph.heights[:, i[0], j[0]] - float(xyz[2])), np.inf)
    level = int(np.argmin(dz))
    return int(nodes[level]) if dz[level] <= tolerance else -1


def test_locate_and_locate_many_find_the_reference_nodes() -> None:
    graph = build_navgraph(staircase_scene("U"))
    rng = np.random.default_rng(0)
    nodes = graph.node_xyz[rng.integers(0, graph.n_nodes, 1500)]
    cell_corner = np.floor((nodes[:, :2] - graph.origin_xy) / graph.cell_m) * graph.cell_m + graph.origin_xy
    lo, hi = graph.origin_xy - 1.0, graph.origin_xy + np.array(graph.heights.shape[1:]) * graph.cell_m + 1.0
    points = np.concatenate([
        nodes,  # cell centres
        nodes + rng.normal(0.0, [0.05, 0.05, 0.15], nodes.shape),  # near them, some between levels
        np.column_stack([cell_corner, nodes[:, 2] + graph.body.max_climb_m + 0.05]),  # cell borders, tolerance edge
        np.column_stack([rng.uniform(lo, hi, (1500, 2)), rng.uniform(-1.0, 4.0, 1500)]),  # anywhere, off the grid too
        [[np.nan, 0.0, 0.0], [0.0, np.nan, 0.0], [1.0, 1.0, np.nan], [np.inf, 0.0, 0.0], [1e30, -1e30, 0.0]],
    ])
    for tolerance in (None, 0.05):
        expected = np.array([_locate_through_column_of(graph, p, tolerance) for p in points])
        assert (expected >= 0).sum() >= 1500  # the cell centres at least
        assert np.array_equal([graph.locate(p, tolerance) for p in points], expected)
        with np.errstate(invalid="ignore"):
            assert np.array_equal(graph.locate_many(points, tolerance), expected)
