"""Fast-thinking frontier choice: J(f) = α(k)·V(f) + β(k)·I(f | F) (paper Sec. 3.5, Eqs. 3–6).

    ER(k) = σ1·|U(k)|/|E| + σ2·N_frontier(k)/N_total + σ3·(1 − k/K_max)
    β(k)  = β_max · ER(k),     α(k) = α_min · (1 − ER(k))

The terms of ER on our layers (each ratio clipped to [0, 1], 0 when its denominator is 0):

- |U(k)|: unknown cells that the current floor frontiers would reveal, |∪_f S1(f) ∩ U|
  (`InformationGains.union_revealable_cells`): the part of the floor known to exist but
  not yet seen.
- |E|: the explorable environment as far as the agent can tell: explored cells of the
  floor plus |U(k)| (`explorable_cells`). The true floor area is unknown to the agent.
- N_frontier(k): floor frontiers now; N_total: distinct floor frontiers seen on this floor
  since arriving (the caller accumulates it, e.g. with `count_new_frontiers`), so the ratio
  is the share of discovered frontiers still open.
- k: steps taken in the episode, K_max its budget (500).

As the paper writes α(k), α ≤ α_min for every k: "α_min" is α's ceiling, reached only
when ER = 0. With α_min = β_max = 1 (the defaults) α + β = 1 at every step, so J stays on
one scale and the fixed preset (α = β = 0.5) is the dynamic rule at ER = 0.5.

Travel cost in I(f): the paper's I(f | F) counts what a frontier would reveal but not what
reaching it costs, and S_dist enters J only through α(k)·V(f). Early in an episode ER is
high, so α(k) is small and S_dist weighs little (0.3·(1 − ER) ≈ 0.09 at ER = 0.7 with the
defaults): the agent crossed the house again and again for slightly larger gains. With
`information_travel_scale_m` = λ > 0, I(f) is the classic gain·exp(−cost) of next-best-view
exploration (González-Baños and Latombe): I(f) = I_raw(f)·exp(−d(r, f)/λ), rescaled so the
best frontier has 1 (`travel_discounted_information`). λ = 0 gives the paper's I(f).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from aerrnav.planning.information import normalise_information
from aerrnav.planning.value_map import frontier_value
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

ObjectiveMode = Literal["dynamic", "fixed", "semantic_only", "uncertainty_only"]


class ObjectiveConfig(BaseModel):
    """Weights of ER(k), α(k), β(k), V(f) and the choice rule; `mode` selects the paper's Table 4 variants.

    mode: 'dynamic' (e, f): α(k), β(k) from ER(k); 'fixed' (c, d): α = fixed_alpha, β = fixed_beta;
    'semantic_only' (a): α = 1, β = 0; 'uncertainty_only' (b): α = 0, β = 1.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: ObjectiveMode = Field(default="dynamic", description="Which α, β rule (Table 4 rows a–f).")
    sigma1: float = Field(default=0.4, ge=0, description="σ1: weight of the unexplored-area ratio |U(k)|/|E| in ER "
                          "(largest: the most direct measure of the floor's remaining potential).")
    sigma2: float = Field(default=0.3, ge=0, description="σ2: weight of the open-frontier ratio N_frontier(k)/N_total.")
    sigma3: float = Field(default=0.3, ge=0, description="σ3: weight of the time term 1 − k/K_max.")
    K_max: int = Field(default=500, gt=0, description="K_max: the episode's step budget (steps); the benchmark's 500.")
    alpha_min: float = Field(default=1.0, ge=0, description="α_min: α(k) = α_min·(1 − ER(k)), so α's largest value.")
    beta_max: float = Field(default=1.0, ge=0, description="β_max: β(k) = β_max·ER(k).")
    fixed_alpha: float = Field(default=0.5, ge=0, description="α of the 'fixed' mode (Table 4 c, d: 0.5).")
    fixed_beta: float = Field(default=0.5, ge=0, description="β of the 'fixed' mode (Table 4 c, d: 0.5).")
    d_max_m: float = Field(default=10.0, gt=0, description="d_max of S_dist (m): frontiers this far (geodesic) or more get "
                           "no proximity bonus; twice the 5 m sensor range.")
    value_sem_weight: float = Field(default=0.7, ge=0, description="Weight of S_sem in V(f) (the paper's constant α of "
                                    "Eq. 1; not α(k)). Semantics lead, as in VLFM.")
    value_dist_weight: float = Field(default=0.3, ge=0, description="Weight of S_dist in V(f) (the paper's constant β "
                                     "of Eq. 1; not β(k)): proximity breaks near-ties.")
    information_travel_scale_m: float = Field(
        default=5.0, ge=0, description="λ of I(f) = I_raw(f)·exp(−d(r, f)/λ) (m, geodesic; module docstring); 0: the "
        "paper's I(f) without travel cost. 5 m, one sensor range: a frontier a view away keeps 37 % of its gain.")
    hysteresis_margin: float = Field(default=0.01, ge=0, description="Keep the current frontier unless its J has fallen "
                                     "by more than this (J units) since chosen; VLFM's 0.01.")
    match_radius_m: float = Field(default=0.5, ge=0, description="A frontier within this of the current goal is the "
                                  "current goal (m); ids change between steps (VLFM matches within 0.5 m).")
    tie_tolerance: float = Field(default=1e-9, ge=0, description="J values this close count as a tie (J units).")

    @model_validator(mode="after")
    def _er_in_unit_interval(self) -> ObjectiveConfig:
        if self.sigma1 + self.sigma2 + self.sigma3 > 1.0 + 1e-9:
            raise ValueError("sigma1 + sigma2 + sigma3 must be at most 1 so that ER(k) lies in [0, 1]")
        return self


@dataclass(frozen=True)
class FrontierScore:
    """The terms of J for one frontier at one step (for logs)."""

    frontier_id: int
    V: float
    I: float  # noqa: E741 - the paper's symbol
    alpha: float
    beta: float
    ER: float
    J: float


@dataclass(frozen=True)
class FrontierChoice:
    """The chosen frontier: its index in the candidate list, target xy (m) and the J it is held to."""

    index: int
    xy_m: tuple[float, float]
    reference_score: float
    kept: bool


def _ratio(num: float, den: float) -> float:
    return float(min(1.0, max(0.0, num / den))) if den > 0 else 0.0


def explorable_cells(n_explored_cells: int, n_unexplored_cells: int) -> int:
    """|E| = explored cells + |U(k)| (module docstring)."""
    return int(n_explored_cells) + int(n_unexplored_cells)


def exploration_reward(n_unexplored_cells: int, n_explorable_cells: int, n_frontiers: int, n_frontiers_total: int,
                       k: int, K_max: int, sigmas: tuple[float, float, float] = (0.4, 0.3, 0.3)) -> float:
    """ER(k) = σ1·|U(k)|/|E| + σ2·N_frontier(k)/N_total + σ3·(1 − k/K_max), each ratio clipped to [0, 1]."""
    s1, s2, s3 = sigmas
    return (s1 * _ratio(n_unexplored_cells, n_explorable_cells) + s2 * _ratio(n_frontiers, n_frontiers_total)
            + s3 * (1.0 - _ratio(k, K_max)))


def exploration_reward_from(config: ObjectiveConfig, n_unexplored_cells: int, n_explored_cells: int,
                            n_frontiers: int, n_frontiers_total: int, k: int) -> float:
    """ER(k) with the config's σ and K_max and |E| = explored + |U(k)|."""
    return exploration_reward(n_unexplored_cells, explorable_cells(n_explored_cells, n_unexplored_cells),
                              n_frontiers, n_frontiers_total, k, config.K_max,
                              (config.sigma1, config.sigma2, config.sigma3))


def alpha_beta(er: float, config: ObjectiveConfig) -> tuple[float, float]:
    """(α(k), β(k)) of the configured mode; 'dynamic': (α_min·(1 − ER), β_max·ER)."""
    if config.mode == "fixed":
        return config.fixed_alpha, config.fixed_beta
    if config.mode == "semantic_only":
        return 1.0, 0.0
    if config.mode == "uncertainty_only":
        return 0.0, 1.0
    return config.alpha_min * (1.0 - er), config.beta_max * er


def frontier_values(s_sem: NDArray[np.float64], distance_m: NDArray[np.float64],
                    config: ObjectiveConfig) -> NDArray[np.float64]:
    """V(f) of the candidates with the config's weights and d_max."""
    return frontier_value(s_sem, distance_m, config.d_max_m, config.value_sem_weight, config.value_dist_weight)


def travel_discounted_information(raw_gain: NDArray[np.float64], distance_m: NDArray[np.float64],
                                  config: ObjectiveConfig) -> NDArray[np.float64]:
    """I(f) in [0, 1]: I_raw(f)·exp(−d(r, f)/λ) over its maximum (λ = 0: I_raw over its maximum).

    `raw_gain` in any unit (value·m²), `distance_m` geodesic from the agent (inf: unreachable, 0).
    """
    raw = np.asarray(raw_gain, float)
    if config.information_travel_scale_m > 0:
        d = np.asarray(distance_m, float)
        raw = raw * np.where(np.isfinite(d), np.exp(-np.maximum(d, 0.0) / config.information_travel_scale_m), 0.0)
    return normalise_information(raw)


def score_frontiers(values: NDArray[np.float64], informations: NDArray[np.float64], config: ObjectiveConfig,
                    er: float) -> NDArray[np.float64]:
    """J(f) = α(k)·V(f) + β(k)·I(f | F) for each candidate."""
    alpha, beta = alpha_beta(er, config)
    return alpha * np.asarray(values, float) + beta * np.asarray(informations, float)


def score_records(frontier_ids: list[int], values: NDArray[np.float64], informations: NDArray[np.float64],
                  config: ObjectiveConfig, er: float) -> list[FrontierScore]:
    """One `FrontierScore` per candidate, in order."""
    alpha, beta = alpha_beta(er, config)
    J = score_frontiers(values, informations, config, er)
    return [FrontierScore(int(fid), float(v), float(i), alpha, beta, float(er), float(j))
            for fid, v, i, j in zip(frontier_ids, values, informations, J, strict=True)]


def choose_frontier(J: NDArray[np.float64], frontier_xy_m: NDArray[np.float64], config: ObjectiveConfig,
                    current: FrontierChoice | None = None) -> FrontierChoice | None:
    """argmax J (ties: the first candidate), with VLFM's hysteresis; None without candidates.

    When `current` is given and a candidate lies within `match_radius_m` of its target (the
    nearest such), that candidate is kept as long as its J has not fallen more than
    `hysteresis_margin` below `current.reference_score`, the J it had when it was chosen (kept
    choices keep their reference, so a slow decline cannot hold the goal forever).
    """
    J = np.asarray(J, float)
    xy = np.asarray(frontier_xy_m, float).reshape(-1, 2)
    if J.size == 0:
        return None
    if current is not None:
        d = np.hypot(xy[:, 0] - current.xy_m[0], xy[:, 1] - current.xy_m[1])
        k = int(np.argmin(d))
        if d[k] <= config.match_radius_m and J[k] >= current.reference_score - config.hysteresis_margin:
            return FrontierChoice(k, (float(xy[k, 0]), float(xy[k, 1])), current.reference_score, True)
    best = int(np.flatnonzero(J.max() - config.tie_tolerance <= J)[0])
    return FrontierChoice(best, (float(xy[best, 0]), float(xy[best, 1])), float(J[best]), False)


def count_new_frontiers(seen_xy_m: NDArray[np.float64], current_xy_m: NDArray[np.float64], match_radius_m: float) -> int:
    """Current frontier targets farther than `match_radius_m` from every target seen before (for N_total)."""
    cur = np.asarray(current_xy_m, float).reshape(-1, 2)
    seen = np.asarray(seen_xy_m, float).reshape(-1, 2)
    if seen.shape[0] == 0:
        return int(cur.shape[0])
    d = np.hypot(cur[:, None, 0] - seen[None, :, 0], cur[:, None, 1] - seen[None, :, 1])
    return int((d.min(axis=1) > match_radius_m).sum())


__all__ = [
    "FrontierChoice", "FrontierScore", "ObjectiveConfig", "ObjectiveMode", "alpha_beta", "choose_frontier",
    "count_new_frontiers", "explorable_cells", "exploration_reward", "exploration_reward_from", "frontier_values",
    "score_frontiers", "score_records", "travel_discounted_information",
]
