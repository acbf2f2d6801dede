"""Episode set statistics (datasets/episode_stats.py)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from aerrnav.datasets.episode import Episode, EpisodeSet, ObjectGoal, ViewPoint
from aerrnav.datasets.episode_stats import episode_statistics, floor_relation, format_statistics
from aerrnav.datasets.habitat_io import load_episode_set

SPLIT = Path(__file__).parent / "data" / "hm3d_v2_val_mini" / "val_mini" / "val_mini.json.gz"


def _episode(
    i: int, scene: str, category: str, goals: tuple[ObjectGoal, ...], geodesic_m: float, inter: bool | None
) -> Episode:
    return Episode(str(i), scene, (0.0, 0.0, 0.0), 0.0, category, goals, geodesic_m, 1.0, inter_floor=inter)


def _goal(object_id: int, category: str, n_view_points: int) -> ObjectGoal:
    view_points = tuple(ViewPoint((float(k), 0.0, 0.0)) for k in range(n_view_points))
    return ObjectGoal(object_id, category, (0.0, 0.0, 1.0), view_points)


def test_statistics_hand_computed() -> None:
    chairs = (_goal(1, "chair", 3), _goal(2, "chair", 2))
    bed = (_goal(7, "bed", 4),)
    episodes = [
        _episode(0, "a", "chair", chairs, 2.0, True),
        _episode(1, "a", "chair", chairs, 4.0, False),
        _episode(2, "a", "bed", bed, 9.0, False),
        _episode(3, "b", "bed", (_goal(7, "bed", 1),), math.inf, None),  # same id, other scene
    ]
    stats = episode_statistics(EpisodeSet(episodes, {"chair": 0, "bed": 1}, {}))
    assert stats["episodes"] == 4 and stats["scenes"] == 2
    assert stats["per_category"] == {"bed": 2, "chair": 2}
    assert stats["per_floor_relation"] == {"inter": 1, "intra": 2, "unknown": 1}
    assert stats["per_scene"] == {"a": 3, "b": 1}
    assert stats["geodesic_distance_m"] == {
        "min": 2.0,
        "mean": 5.0,
        "median": 4.0,
        "max": 9.0,
        "unreachable": 1,
    }
    assert stats["goals"] == 4
    assert stats["view_points"] == 3 + 2 + 4 + 1
    assert stats["mean_goals_per_episode"] == pytest.approx(6 / 4)
    text = format_statistics(stats)
    assert "per floor relation" in text and "unreachable" in text
    assert any(line.split()[:2] == ["chair", "2"] for line in text.splitlines())


def test_floor_relation() -> None:
    goals = (_goal(1, "chair", 1),)
    assert [floor_relation(_episode(0, "a", "chair", goals, 1.0, v)) for v in (True, False, None)] == [
        "inter",
        "intra",
        "unknown",
    ]


def test_statistics_empty_set() -> None:
    stats = episode_statistics(EpisodeSet([], {}, {}))
    assert stats["episodes"] == 0 and stats["geodesic_distance_m"]["mean"] is None
    assert stats["mean_goals_per_episode"] is None
    assert "episodes" in format_statistics(stats)


def test_statistics_on_real_hm3d_files() -> None:
    stats = episode_statistics(load_episode_set(SPLIT))
    assert stats["episodes"] == 30 and stats["scenes"] == 2
    assert stats["per_floor_relation"] == {"inter": 0, "intra": 0, "unknown": 30}
    assert sum(stats["per_category"].values()) == 30
    assert set(stats["per_category"]) <= {"chair", "bed", "plant", "toilet", "tv_monitor", "sofa"}
    distances = stats["geodesic_distance_m"]
    assert 0.0 < distances["min"] <= distances["median"] <= distances["max"]
    assert distances["min"] == pytest.approx(1.05396) and distances["max"] == pytest.approx(10.1391)
    assert stats["goals"] > 0 and stats["view_points"] > stats["goals"]
    text = format_statistics(stats)
    assert "TEEsavR23oF" in text and "tv_monitor" in text
