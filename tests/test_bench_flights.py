"""benchmarks/flights.py: how a true staircase is scored against the map's detections."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from aerrnav.datasets.scene import Staircase
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.stairs import StairDetection

from tests.bench_support import load_benchmark

FRAME = GridFrame((0.0, 0.0), 0.05, (200, 200))


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("flights.py", "bench_flights")


def _world():
    """Floors at 0 and 2.8 m (map ids 10 and 11); a straight flight along +x from x = 2 to 5 at y = 2–3."""
    scene = SimpleNamespace(floors=[SimpleNamespace(index=0, z_m=0.0), SimpleNamespace(index=1, z_m=2.8)])
    levels = {10: SimpleNamespace(z_m=0.01), 11: SimpleNamespace(z_m=2.79)}
    mapper = SimpleNamespace(floor_registry=SimpleNamespace(get=levels.__getitem__), surfaces=SimpleNamespace(frame=FRAME))
    truth = Staircase(0, "straight", (0, 1), ((2.0, 2.0, 5.0, 3.0),), (1.5, 2.5, 0.0), (5.5, 2.5, 2.8), 0.175, 0.28,
                      1.0, 16)
    return scene, mapper, truth


def _detection(x0: float, x1: float, lower: int | None, upper: int | None, bottom, top, n_treads: int) -> StairDetection:
    i, j = np.meshgrid(np.arange(int(x0 / 0.05), int(x1 / 0.05)), np.arange(40, 60), indexing="ij")
    cells = np.column_stack([i.ravel(), j.ravel()])
    return StairDetection(lower, upper, np.array([[x0, 2.0], [x1, 2.0], [x1, 3.0], [x0, 3.0]]), cells, bottom, top,
                          0.0, 0.0, 0.175, 0.28, n_treads, (0.175, 2.6), 0.9)


def test_a_whole_flight_has_both_entries_and_every_tread(bench) -> None:
    scene, mapper, truth = _world()
    whole = _detection(2.0, 5.0, 10, 11, (1.6, 2.5, 0.0), (5.4, 2.6, 2.8), 15)
    score = bench.score_flight(scene, mapper, truth, [whole])
    assert score == {"found": True, "both_entries": True, "tread_coverage": 1.0, "parts": 1}


def test_two_parts_of_one_flight_are_found_but_neither_has_both_entries(bench) -> None:
    scene, mapper, truth = _world()
    foot = _detection(2.0, 3.0, 10, None, (1.6, 2.5, 0.0), None, 5)
    head = _detection(4.0, 5.0, None, 11, None, (5.4, 2.6, 2.8), 5)
    score = bench.score_flight(scene, mapper, truth, [foot, head])
    assert score["found"] and not score["both_entries"] and score["parts"] == 2
    assert score["tread_coverage"] == pytest.approx(5 / 15)


def test_a_detection_elsewhere_or_between_other_floors_does_not_count(bench) -> None:
    scene, mapper, truth = _world()
    far = _detection(8.0, 9.0, 10, 11, (7.6, 2.5, 0.0), (9.4, 2.5, 2.8), 15)
    wrong_floors = _detection(2.0, 5.0, 11, None, (1.6, 2.5, 0.0), None, 15)
    score = bench.score_flight(scene, mapper, truth, [far, wrong_floors])
    assert not score["found"] and score["parts"] == 1  # the wrong-floor one lies on the footprint


def test_the_summary_counts_every_staircase(bench) -> None:
    flight = {"found": True, "both_entries": False, "tread_coverage": 0.5, "parts": 2}
    missed = {"found": False, "both_entries": False, "tread_coverage": 0.0, "parts": 0}
    houses = [{"flights": [{"before": flight, "after": flight}, {"before": missed, "after": missed}]}]
    assert bench.summarise(houses, "before") == {"found": 0.5, "both_entries": 0.0, "tread_coverage": 0.25, "one_part": 0.0}


def test_off_flight_frames_keep_only_feet_on_a_floor_level(bench) -> None:
    scene, _, _ = _world()
    assert bench.on_a_floor(scene, 0.02) and bench.on_a_floor(scene, 2.78)
    assert not bench.on_a_floor(scene, 0.175)  # on the first tread
    assert not bench.on_a_floor(scene, 1.4)  # on a landing half way up
