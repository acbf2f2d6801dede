"""Descriptive statistics of an episode set (counts, distances, goals) and a plain-text table."""

from __future__ import annotations

import logging
import math
import statistics
from collections import Counter
from typing import Any

from aerrnav.datasets.episode import Episode, EpisodeSet

logger = logging.getLogger(__name__)

FLOOR_RELATIONS = ("inter", "intra", "unknown")


def floor_relation(episode: Episode) -> str:
    """'inter' / 'intra' from `Episode.inter_floor`, 'unknown' when it is None (real HM3D files)."""
    if episode.inter_floor is None:
        return "unknown"
    return "inter" if episode.inter_floor else "intra"


def _distance_summary(distances_m: list[float]) -> dict[str, Any]:
    """min/mean/median/max of the finite distances (m), None when empty; count of the others."""
    finite = [d for d in distances_m if math.isfinite(d)]
    summary: dict[str, Any] = {"min": None, "mean": None, "median": None, "max": None}
    if finite:
        summary = {
            "min": min(finite),
            "mean": statistics.fmean(finite),
            "median": statistics.median(finite),
            "max": max(finite),
        }
    summary["unreachable"] = len(distances_m) - len(finite)
    return summary


def episode_statistics(episode_set: EpisodeSet) -> dict[str, Any]:
    """Counts per category / floor relation / scene, geodesic distances (m), goals and view points.

    Goals are counted once per (scene_id, object_id), since episodes of one scene and
    category share them; `view_points` is the total over those distinct goals.
    """
    episodes = episode_set.episodes
    goals = {(ep.scene_id, g.object_id): g for ep in episodes for g in ep.goals}
    relations = Counter(floor_relation(ep) for ep in episodes)
    return {
        "episodes": len(episodes),
        "scenes": len({ep.scene_id for ep in episodes}),
        "per_category": dict(sorted(Counter(ep.object_category for ep in episodes).items())),
        "per_floor_relation": {r: relations.get(r, 0) for r in FLOOR_RELATIONS},
        "per_scene": dict(sorted(Counter(ep.scene_id for ep in episodes).items())),
        "geodesic_distance_m": _distance_summary([ep.geodesic_distance_m for ep in episodes]),
        "goals": len(goals),
        "view_points": sum(len(g.view_points) for g in goals.values()),
        "mean_goals_per_episode": statistics.fmean(len(ep.goals) for ep in episodes) if episodes else None,
    }


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def _table(title: str, rows: dict[str, Any], total: int | None = None) -> list[str]:
    """Two aligned columns under a title, with a share column when `total` is given."""
    lines = [title]
    width = max((len(str(k)) for k in rows), default=0)
    for key, value in rows.items():
        share = f"  {100.0 * value / total:5.1f}%" if total else ""
        lines.append(f"  {key!s:<{width}}  {_fmt(value):>8}{share}")
    return lines


def format_statistics(stats: dict[str, Any]) -> str:
    """A readable plain-text report of `episode_statistics` output."""
    n = stats["episodes"]
    lines = _table(
        "episodes",
        {
            "episodes": n,
            "scenes": stats["scenes"],
            "goals": stats["goals"],
            "view points": stats["view_points"],
            "goals / episode": stats["mean_goals_per_episode"],
        },
    )
    lines += _table("per category", stats["per_category"], n)
    lines += _table("per floor relation", stats["per_floor_relation"], n)
    lines += _table("per scene", stats["per_scene"], n)
    lines += _table("geodesic distance (m)", stats["geodesic_distance_m"])
    return "\n".join(lines)
