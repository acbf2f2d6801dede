"""ObjectNav metrics, hand-computed (datasets/metrics.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from aerrnav.datasets.metrics import (
    EpisodeResult,
    floors_visited,
    path_length_m,
    soft_spl,
    spl,
    success,
    summarize,
)


@pytest.mark.parametrize(
    ("stop_called", "distance_m", "success_distance_m", "expected"),
    [
        (True, 0.05, 0.1, True),
        (True, 0.1, 0.1, False),  # strictly less than
        (True, 0.15, 0.2, True),
        (False, 0.0, 0.1, False),  # no STOP, no success
        (True, math.inf, 0.1, False),
        (True, math.nan, 0.1, False),
    ],
)
def test_success(stop_called: bool, distance_m: float, success_distance_m: float, expected: bool) -> None:
    assert success(stop_called, distance_m, success_distance_m) is expected


def test_success_rejects_negative_radius() -> None:
    with pytest.raises(ValueError, match="success_distance_m"):
        success(True, 0.0, -0.1)


@pytest.mark.parametrize(
    ("succeeded", "l_m", "p_m", "expected"),
    [
        (True, 5.0, 10.0, 0.5),
        (True, 5.0, 5.0, 1.0),
        (True, 5.0, 4.0, 1.0),  # shorter than the geodesic (goal radius): capped at 1
        (False, 5.0, 5.0, 0.0),
        (True, 0.0, 0.0, 1.0),  # started in the success region and stopped
        (True, 0.0, 2.0, 0.0),
        (True, 3.0, 12.0, 0.25),
        (True, math.inf, 3.0, 0.0),
    ],
)
def test_spl(succeeded: bool, l_m: float, p_m: float, expected: float) -> None:
    assert spl(succeeded, l_m, p_m) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("d0_m", "dT_m", "l_m", "p_m", "expected"),
    [
        (4.0, 1.0, 4.0, 8.0, 0.75 * 0.5),
        (4.0, 0.0, 4.0, 4.0, 1.0),
        (4.0, 6.0, 4.0, 8.0, 0.0),  # ended farther than it started: clipped at 0
        (4.0, 4.0, 4.0, 0.0, 0.0),
        (2.0, 0.5, 2.0, 1.0, 0.75),  # p < l: efficiency 1
        (0.0, 0.0, 0.0, 0.0, 1.0),
        (0.0, 1.0, 0.0, 2.0, 0.0),
        (math.inf, 1.0, math.inf, 2.0, 0.0),
    ],
)
def test_soft_spl(d0_m: float, dT_m: float, l_m: float, p_m: float, expected: float) -> None:
    assert soft_spl(d0_m, dT_m, l_m, p_m) == pytest.approx(expected)


def test_metrics_reject_negative_lengths() -> None:
    with pytest.raises(ValueError):
        spl(True, -1.0, 2.0)
    with pytest.raises(ValueError):
        soft_spl(1.0, -1.0, 1.0, 1.0)


def test_path_length() -> None:
    positions = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 2], [3, 4, 2]], dtype=float)
    assert path_length_m(positions) == pytest.approx(5.0 + 2.0)
    assert path_length_m(np.zeros((1, 3))) == 0.0
    assert path_length_m(np.zeros((0, 3))) == 0.0
    assert path_length_m([[0, 0, 0], [1, 1, 1]]) == pytest.approx(math.sqrt(3.0))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        path_length_m(np.zeros((4, 2)))


@pytest.mark.parametrize(
    ("floors", "expected"), [([], 0), ([0, 0, 0], 1), ([0, 1, 0, 2, 1], 3), ([-1, 0], 2)]
)
def test_floors_visited(floors: list[int], expected: int) -> None:
    assert floors_visited(floors) == expected


def _result(i: int, ok: bool, inter: bool | None, dts: float, steps: int, **kw: object) -> EpisodeResult:
    values = {
        "episode_id": str(i),
        "scene_id": "s",
        "object_category": "chair",
        "success": ok,
        "spl": 0.5 if ok else 0.0,
        "soft_spl": 0.6 if ok else 0.2,
        "distance_to_goal_m": dts,
        "path_length_m": 10.0,
        "steps": steps,
        "floors_visited": 2 if inter else 1,
        "inter_floor": inter,
        "geodesic_distance_m": 5.0,
        "success_distance_m": 0.1,
        "stop_called": ok,
        "failure": None if ok else "timeout",
    }
    values.update(kw)
    return EpisodeResult(**values)  # type: ignore[arg-type]


def test_episode_result_json_roundtrip() -> None:
    result = _result(3, False, True, 2.5, 500, failure="stuck_on_stairs")
    line = json.dumps(result.to_dict())
    assert EpisodeResult.from_dict(json.loads(line)) == result
    assert EpisodeResult.from_dict({**result.to_dict(), "extra": 1}) == result
    partial = result.to_dict()
    del partial["spl"]
    with pytest.raises(ValueError, match="spl"):
        EpisodeResult.from_dict(partial)


def test_summarize_hand_computed() -> None:
    results = [
        _result(0, True, False, 0.05, 100),
        _result(1, False, False, 2.0, 500),
        _result(2, True, True, 0.0, 300),
        _result(3, False, None, math.inf, 500, failure="unreachable"),
    ]
    s = summarize(results)
    assert s["episodes"] == 4
    assert s["sr"] == pytest.approx(0.5)
    assert s["spl"] == pytest.approx(0.25)
    assert s["soft_spl"] == pytest.approx((0.6 + 0.2 + 0.6 + 0.2) / 4)
    assert s["dts_m"] == pytest.approx((0.05 + 2.0 + 0.0) / 3)  # finite distances only
    assert s["mean_steps"] == pytest.approx(350.0)
    assert (s["intra_floor_episodes"], s["intra_floor_sr"], s["intra_floor_spl"]) == (2, 0.5, 0.25)
    assert s["intra_floor_mean_steps"] == pytest.approx(300.0)
    assert (s["inter_floor_episodes"], s["inter_floor_sr"], s["inter_floor_spl"]) == (1, 1.0, 0.5)
    assert s["inter_floor_dts_m"] == 0.0
    assert s["unknown_floor_episodes"] == 1
    assert s["success_distance_m"] == 0.1
    assert s["failures"] == {"timeout": 1, "unreachable": 1}


def test_summarize_empty_splits_are_none() -> None:
    s = summarize([_result(0, True, False, 0.0, 10)])
    assert s["inter_floor_episodes"] == 0
    assert all(s[f"inter_floor_{k}"] is None for k in ("sr", "spl", "soft_spl", "dts_m", "mean_steps"))
    empty = summarize([])
    assert empty["episodes"] == 0 and empty["sr"] is None and empty["success_distance_m"] is None
    mixed = summarize(
        [_result(0, True, False, 0.0, 10), _result(1, True, False, 0.0, 10, success_distance_m=0.2)]
    )
    assert mixed["success_distance_m"] is None
