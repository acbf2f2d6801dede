"""ObjectNav metrics that need ground truth: success, SPL, SoftSPL, DTS (REFERENCE.md table).

All distances are geodesic metres to the nearest goal view point unless a name says
otherwise; rates are fractions in [0, 1], not percentages.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

logger = logging.getLogger(__name__)


def success(stop_called: bool, distance_to_goal_m: float, success_distance_m: float) -> bool:
    """True iff STOP was called and the distance to the nearest view point is < success_distance_m.

    The paper uses success_distance_m = 0.1, Habitat's default config 0.2 (REFERENCE.md).
    A NaN distance is never a success.
    """
    if not success_distance_m >= 0.0:
        raise ValueError(f"success_distance_m must be >= 0, got {success_distance_m}")
    return bool(stop_called) and distance_to_goal_m < success_distance_m


def _path_efficiency(shortest_path_m: float, path_length_m: float) -> float:
    """l / max(l, p) in [0, 1]: 1.0 when both are 0, 0.0 when l is not finite (no credit)."""
    if not (shortest_path_m >= 0.0 and path_length_m >= 0.0):
        raise ValueError(f"path lengths must be >= 0, got l={shortest_path_m}, p={path_length_m}")
    if not math.isfinite(shortest_path_m):
        return 0.0
    longest = max(shortest_path_m, path_length_m)
    return 1.0 if longest == 0.0 else shortest_path_m / longest


def spl(succeeded: bool, shortest_path_m: float, path_length_m: float) -> float:
    """Success weighted by path length, S * l / max(l, p); l = start -> nearest view point (m)."""
    return _path_efficiency(shortest_path_m, path_length_m) if succeeded else 0.0


def soft_spl(
    start_distance_m: float, end_distance_m: float, shortest_path_m: float, path_length_m: float
) -> float:
    """(1 - d_T / d_0) clipped to [0, 1], times l / max(l, p).

    d_0 = `start_distance_m`, d_T = `end_distance_m` (geodesic to the goal, m). With
    d_0 == 0 the progress term is 1 if d_T == 0 else 0; an infinite d_0 gives 0.
    """
    if not (start_distance_m >= 0.0 and end_distance_m >= 0.0):
        raise ValueError(f"distances must be >= 0, got d_0={start_distance_m}, d_T={end_distance_m}")
    if start_distance_m == 0.0:
        progress = 1.0 if end_distance_m == 0.0 else 0.0
    elif not math.isfinite(start_distance_m):
        progress = 0.0
    else:
        progress = min(max(1.0 - end_distance_m / start_distance_m, 0.0), 1.0)
    return progress * _path_efficiency(shortest_path_m, path_length_m)


def path_length_m(positions_world: ArrayLike) -> float:
    """Sum of the 3D segment lengths of an (N, 3) trajectory in metres (0 for N < 2)."""
    points = np.asarray(positions_world, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"positions_world must be (N, 3), got shape {points.shape}")
    if len(points) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def floors_visited(floor_indices: Sequence[int]) -> int:
    """Number of distinct floors in a per-step sequence of floor indices."""
    return len(set(floor_indices))


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluated episode; one JSONL line of a run's results.

    Distances in metres: `distance_to_goal_m` is DTS (geodesic to the success region at
    the end), `geodesic_distance_m` the start distance l. `failure` names the failure
    mode (None on success). `error` is set on an error row (the episode could not be run:
    `unreachable_start`, `scene_missing`, ...); it counts as a failure. `reasoner`: the AERR
    agent's reasoner counts (calls, fallbacks, prompt_tokens, completion_tokens, cache_hits,
    retries), None for agents without a reasoner and error rows.
    """

    episode_id: str
    scene_id: str
    object_category: str
    success: bool
    spl: float
    soft_spl: float
    distance_to_goal_m: float
    path_length_m: float
    steps: int
    floors_visited: int
    inter_floor: bool | None
    geodesic_distance_m: float
    success_distance_m: float
    stop_called: bool
    failure: str | None = None
    error: str | None = None
    reasoner: dict[str, int] | None = dataclasses.field(default=None, hash=False)  # a dict: left out of hash()

    @classmethod
    def error_row(cls, episode_id: str, scene_id: str, object_category: str, reason: str,
                  geodesic_distance_m: float, success_distance_m: float,
                  inter_floor: bool | None = None) -> EpisodeResult:
        """The row of an episode that could not be run: a failure with `error` = `reason`."""
        return cls(episode_id, scene_id, object_category, False, 0.0, 0.0, math.nan, 0.0, 0, 0, inter_floor,
                   geodesic_distance_m, success_distance_m, False, failure="error", error=reason)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (JSON-ready apart from non-finite floats)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeResult:
        """Inverse of to_dict; unknown keys are ignored, missing ones (or no mapping) raise ValueError."""
        if not isinstance(data, dict):
            raise ValueError(f"EpisodeResult: expected a JSON object, got {type(data).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        required = {n for n, f in fields.items() if f.default is dataclasses.MISSING}
        missing = sorted(required - data.keys())
        if missing:
            raise ValueError(f"EpisodeResult: missing keys {missing}")
        values = {n: data[n] for n in fields if n in data}
        for name in (
            "spl",
            "soft_spl",
            "distance_to_goal_m",
            "path_length_m",
            "geodesic_distance_m",
            "success_distance_m",
        ):
            values[name] = math.nan if values[name] is None else float(values[name])  # JSON null: not finite
        for name in ("steps", "floors_visited"):
            values[name] = int(values[name])
        if values.get("reasoner") is not None:
            values["reasoner"] = {str(k): int(v) for k, v in dict(values["reasoner"]).items()}
        return cls(**values)


def _mean(values: Sequence[float]) -> float | None:
    """Mean of the finite values; None when there are none."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def _block(results: Sequence[EpisodeResult], prefix: str = "") -> dict[str, Any]:
    """episodes, sr, spl, soft_spl, dts_m (finite values), mean_steps; None where empty."""
    n = len(results)
    return {
        f"{prefix}episodes": n,
        f"{prefix}sr": _mean([float(r.success) for r in results]),
        f"{prefix}spl": _mean([r.spl for r in results]),
        f"{prefix}soft_spl": _mean([r.soft_spl for r in results]),
        f"{prefix}dts_m": _mean([r.distance_to_goal_m for r in results]),
        f"{prefix}mean_steps": _mean([float(r.steps) for r in results]),
    }


def summarize(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Aggregate metrics, overall and split by inter_floor (True/False; None goes to neither).

    Keys: episodes, sr, spl, soft_spl, dts_m, mean_steps, the same prefixed with
    `inter_floor_` and `intra_floor_`, `unknown_floor_episodes`, `success_distance_m`
    (None if the results mix several), `failures` (count per failure mode) and `errors`
    (error rows per reason; they count as failures everywhere). Means of an empty split are
    None; DTS averages only finite distances.
    """
    summary = _block(results)
    summary |= _block([r for r in results if r.inter_floor is True], "inter_floor_")
    summary |= _block([r for r in results if r.inter_floor is False], "intra_floor_")
    summary["unknown_floor_episodes"] = sum(r.inter_floor is None for r in results)
    distances = sorted({r.success_distance_m for r in results})
    if len(distances) > 1:
        logger.warning("results mix success distances %s m", distances)
    summary["success_distance_m"] = distances[0] if len(distances) == 1 else None
    summary["failures"] = dict(Counter(r.failure for r in results if r.failure is not None))
    summary["errors"] = dict(Counter(r.error for r in results if r.error is not None))
    return summary
