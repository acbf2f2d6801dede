"""Whole flights (mapping3d/flights.py): synthetic staircases seen only from their foot, only from their
head, and from both ends (the middle never in view), mapped from rendered views."""

from __future__ import annotations

import dataclasses
import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from aerrnav.datasets.env import Pose
from aerrnav.datasets.scene import Staircase
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
from aerrnav.mapping3d.flights import FlightConfig, join_flights
from aerrnav.mapping3d.mapper import Mapper, MapperConfig
from aerrnav.mapping3d.stairs import StairDetection

from tests.synthetic import STOREY_M, staircase_scene

ENTRY_M = 0.35  # a mapped entry this close to the true one is right
RISER_M = 0.175  # 16 risers, 15 treads (landings included) between the two floors


def _rect_centre(rect: tuple[float, float, float, float]) -> np.ndarray:
    return np.array([(rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2])


def _end_views(sim: EmbeddedSim, truth: Staircase, end: str):
    """Frames from 0.3 m behind an entry, facing the flight's end tread: from the foot level and tilted
    30° down, from the head tilted down; three headings 15° apart each."""
    if end == "bottom":
        entry, target, pitches = np.array(truth.bottom_entry_xyz), _rect_centre(truth.footprint_rects_xy[0]), (0.0, -30.0)
    else:
        entry, target, pitches = np.array(truth.top_entry_xyz), _rect_centre(truth.footprint_rects_xy[-1]), (-30.0,)
    heading = (target - entry[:2]) / np.linalg.norm(target - entry[:2])
    xy, yaw = entry[:2] - 0.3 * heading, math.atan2(heading[1], heading[0])
    for pitch_deg in pitches:
        for k in (-1, 0, 1):
            yield sim.render_pose(Pose((float(xy[0]), float(xy[1]), float(entry[2])), yaw + math.radians(15.0 * k),
                                       math.radians(pitch_deg)))


def _map(kind: str, ends: tuple[str, ...], riser_m: float = RISER_M) -> tuple[Mapper, Staircase]:
    """A mapper fed the views from the given ends of a `kind` staircase (not joined yet), and its truth."""
    scene = staircase_scene(kind, riser_m=riser_m, tread_m=0.28)
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    mapper = Mapper(MapperConfig(fuse_tsdf=False))
    for end in ends:
        for obs in _end_views(sim, scene.stairs[0], end):
            mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
    return mapper, scene.stairs[0]


_mapped = cache(_map)  # shared by the tests that only read the mapper


def _joined(mapper: Mapper, stairs: list[StairDetection] | None = None,
            config: FlightConfig | None = None) -> list[StairDetection]:
    assert mapper.surfaces is not None
    return join_flights(mapper.stairs if stairs is None else stairs, mapper.floors, mapper.surfaces.frame.cell_m,
                        config)


def _entry_error(seen: tuple[float, float, float] | None, true: tuple[float, float, float]) -> float:
    return math.inf if seen is None else float(np.linalg.norm(np.subtract(seen, true)))


def _is_whole(stair: StairDetection, truth: Staircase) -> bool:
    return (_entry_error(stair.bottom_entry_xyz_m, truth.bottom_entry_xyz) < ENTRY_M
            and _entry_error(stair.top_entry_xyz_m, truth.top_entry_xyz) < ENTRY_M
            and stair.n_treads == truth.n_risers - 1)


@pytest.mark.parametrize("kind", ["straight", "L", "U"])
def test_a_flight_seen_from_both_ends_is_found_in_two_parts(kind: str) -> None:
    """What the mapping step alone gives: the lower part with the bottom entry, the upper part with the top
    entry, neither with the whole tread count."""
    mapper, truth = _mapped(kind, ("bottom", "top"))
    parts = sorted(mapper.stairs, key=lambda s: s.z_range_m[0])
    assert len(parts) == 2, [(s.z_range_m, s.n_treads) for s in parts]
    assert _entry_error(parts[0].bottom_entry_xyz_m, truth.bottom_entry_xyz) < ENTRY_M
    assert parts[0].top_entry_xyz_m is None and parts[1].bottom_entry_xyz_m is None
    assert _entry_error(parts[1].top_entry_xyz_m, truth.top_entry_xyz) < ENTRY_M
    assert sum(s.n_treads for s in parts) < truth.n_risers - 1


@pytest.mark.parametrize("riser_m", [RISER_M, 0.2])
@pytest.mark.parametrize("kind", ["straight", "L", "U"])
def test_a_flight_seen_from_both_ends_joins_into_one_with_both_entries_and_every_tread(kind: str,
                                                                                       riser_m: float) -> None:
    mapper, truth = _mapped(kind, ("bottom", "top"), riser_m)
    (stair,) = _joined(mapper)
    floors = {f.floor_id: f.z_m for f in mapper.floors}
    assert (floors[stair.lower_floor_id], floors[stair.upper_floor_id]) == pytest.approx((0.0, STOREY_M), abs=0.05)
    assert _is_whole(stair, truth), (stair.bottom_entry_xyz_m, stair.top_entry_xyz_m, stair.n_treads)
    assert stair.rise_m == pytest.approx(truth.riser_m, abs=0.01)
    assert stair.z_range_m[0] < stair.z_range_m[1] and stair.treads_xyz_m is not None
    assert np.all(np.diff(stair.treads_xyz_m[:, 2]) > 0)
    assert len(np.unique(np.concatenate([s.cells_ij for s in mapper.stairs]), axis=0)) == len(stair.cells_ij)
    assert stair.direction_from(stair.lower_floor_id) == "up" and stair.direction_from(stair.upper_floor_id) == "down"
    assert 0.0 < stair.confidence <= 1.0


@pytest.mark.parametrize("kind", ["straight", "U"])
@pytest.mark.parametrize("end", ["bottom", "top"])
def test_a_flight_seen_from_one_end_stays_as_it_is(kind: str, end: str) -> None:
    mapper, _ = _mapped(kind, (end,))
    assert len(mapper.stairs) == 1
    assert _joined(mapper) == mapper.stairs


def test_the_mapper_joins_when_asked_and_repaints_its_layers() -> None:
    mapper, truth = _map("L", ("bottom", "top"))
    assert mapper.map is not None
    painted = {f: int(mapper.map[f].stairs.sum()) for f in (0, 1)}
    assert mapper.join_flights() == 1 and len(mapper.stairs) == 1 and _is_whole(mapper.stairs[0], truth)
    assert {f: int(mapper.map[f].stairs.sum()) for f in (0, 1)} == painted  # the same cells, one staircase
    assert mapper.join_flights() == 0


def _moved(stair: StairDetection, dxy_m: tuple[float, float] = (0.0, 0.0), dz_m: float = 0.0,
           cell_m: float = 0.1, **changes: object) -> StairDetection:
    """The detection shifted by (dx, dy, dz) metres (cells by whole cells), with other fields changed."""
    d = np.array([*dxy_m, dz_m])
    shift = lambda p: None if p is None else tuple(float(v) for v in np.add(p, d))  # noqa: E731
    fields: dict[str, object] = {
        "footprint_xy_m": stair.footprint_xy_m + d[:2],
        "cells_ij": stair.cells_ij + np.round(d[:2] / cell_m).astype(np.int64),
        "bottom_entry_xyz_m": shift(stair.bottom_entry_xyz_m), "top_entry_xyz_m": shift(stair.top_entry_xyz_m),
        "z_range_m": (stair.z_range_m[0] + dz_m, stair.z_range_m[1] + dz_m),
        "treads_xyz_m": None if stair.treads_xyz_m is None else stair.treads_xyz_m + d,
    }
    return dataclasses.replace(stair, **(fields | changes))  # type: ignore[arg-type]


def _parts(kind: str = "straight") -> tuple[Mapper, Staircase, StairDetection, StairDetection]:
    mapper, truth = _mapped(kind, ("bottom", "top"))
    low, high = sorted(mapper.stairs, key=lambda s: s.z_range_m[0])
    return mapper, truth, low, high


@pytest.mark.parametrize(("case", "change"), [
    ("half a riser off the lower part's levels", lambda hi: _moved(hi, dz_m=0.5 * RISER_M)),
    ("another rise", lambda hi: dataclasses.replace(hi, rise_m=hi.rise_m + 0.03)),
    ("out of reach of the risers between", lambda hi: _moved(hi, dxy_m=(4.5, 0.0))),
    ("another upper floor", lambda hi: dataclasses.replace(hi, upper_floor_id=7)),
    ("a bottom entry of its own", lambda hi: dataclasses.replace(hi, bottom_entry_xyz_m=(0.0, 0.0, 0.0))),
])
def test_parts_that_cannot_be_one_flight_stay_apart(case: str, change) -> None:
    mapper, _, low, high = _parts()
    assert len(_joined(mapper, [low, change(high)])) == 2, case


def test_a_lower_part_that_reaches_the_upper_floor_takes_no_part_above_it() -> None:
    mapper, _, low, high = _parts()
    ends_high = dataclasses.replace(low, top_entry_xyz_m=(0.0, 0.0, STOREY_M))
    assert len(_joined(mapper, [ends_high, high])) == 2


def test_a_part_beyond_the_floors_stays_apart() -> None:
    """Moved up by the risers left above it, the upper part would reach past the upper floor."""
    mapper, _, low, high = _parts()
    assert len(_joined(mapper, [low, _moved(high, dz_m=2 * RISER_M, top_entry_xyz_m=None)])) == 2


def test_the_same_treads_seen_twice_join_into_one() -> None:
    mapper, _, low, _ = _parts()
    (stair,) = _joined(mapper, [low, _moved(low, dxy_m=(0.1, 0.0), bottom_entry_xyz_m=None)])
    assert stair.n_treads == low.n_treads + (round(low.z_range_m[0] / low.rise_m) - 1)
    assert stair.bottom_entry_xyz_m == low.bottom_entry_xyz_m
    apart = _moved(low, dxy_m=(1.5, 0.0), bottom_entry_xyz_m=None)
    assert len(_joined(mapper, [low, apart])) == 2


def test_two_flights_side_by_side_join_each_with_its_own_parts() -> None:
    """Two straight staircases 2.5 m apart, each seen from both ends: the parts of one are nearer each other
    than those of the other, and each whole flight ends at its floors, so it takes no more parts."""
    mapper, truth, low, high = _parts()
    other = [_moved(s, dxy_m=(2.5, 0.0)) for s in (high, low)]
    joined = sorted(_joined(mapper, [low, *other, high]), key=lambda s: s.center_xy_m[0])
    assert len(joined) == 2
    assert _is_whole(joined[0], truth)
    assert np.subtract(joined[1].bottom_entry_xyz_m, truth.bottom_entry_xyz)[0] == pytest.approx(2.5, abs=ENTRY_M)
    assert np.subtract(joined[1].top_entry_xyz_m, truth.top_entry_xyz)[0] == pytest.approx(2.5, abs=ENTRY_M)


def test_map_sequence_writes_the_joined_flight(tmp_path: Path) -> None:
    """The offline path (`aerr-nav map`): a recording of both ends gives one staircase in stairs.json."""
    from aerrnav.datasets.sequences import SequenceWriter
    from aerrnav.mapping3d.batch_map import map_sequence

    scene = staircase_scene("U", riser_m=RISER_M, tread_m=0.28)
    truth = scene.stairs[0]
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    frames = [obs for end in ("bottom", "top") for obs in _end_views(sim, truth, end)]
    with SequenceWriter(tmp_path / "seq", frames[0].K, 320, 240) as writer:
        for k, obs in enumerate(frames):
            writer.write(0.1 * k, obs.rgb, obs.depth_m, obs.T_world_cam)
    run = map_sequence(tmp_path / "seq", tmp_path / "map", MapperConfig(fuse_tsdf=False))
    assert (run.stairs, run.stair_parts_joined) == (1, 1)
    (stair,) = json.loads((tmp_path / "map" / "stairs.json").read_text())
    assert _entry_error(stair["bottom_entry_xyz_m"], truth.bottom_entry_xyz) < ENTRY_M
    assert _entry_error(stair["top_entry_xyz_m"], truth.top_entry_xyz) < ENTRY_M
    assert stair["n_treads"] == truth.n_risers - 1
