"""Staircase geometry (straight, L, U) in a stair bay's local frame, as solid step boxes.

Bay frame: u runs from the bay's exterior wall (u = 0) toward the building inside
(u = bay width), v along the bay's length (0..length), z world height. The staircase
rises from floor height `z_bottom_m` to `z_bottom_m + n_risers * riser_m`.
"""

from __future__ import annotations

from dataclasses import dataclass

APPROACH_M = 1.0  # free floor kept before the first and after the last step
LANE_M = 1.0  # walking lane beside the stair core, inside the bay
MARGIN_M = 0.08  # clearance between the core and the bay's exterior wall
GAP_M = 0.1  # between the two flights of a U staircase (holds a dividing wall)

Rect = tuple[float, float, float, float]  # (u0, v0, u1, v1)


@dataclass(frozen=True)
class StairSpec:
    kind: str  # "straight" | "L" | "U"
    n_risers: int
    riser_m: float
    tread_m: float
    width_m: float


@dataclass(frozen=True)
class StairLayout:
    """A staircase in bay coordinates.

    steps: (rect, top height relative to the bottom floor) per solid block (treads and
    landings); opening: rects cut from the upper slab; rails: rects of 1 m high guard
    rails on the upper floor; dividers: walls from the bottom floor to rail height (the
    U's wall between its flights); bottom/top entry: (u, v) points.
    """

    steps: tuple[tuple[Rect, float], ...]
    flights_and_landings: tuple[Rect, ...]
    opening: tuple[Rect, ...]
    rails: tuple[Rect, ...]
    dividers: tuple[Rect, ...]
    bottom_entry_uv: tuple[float, float]
    top_entry_uv: tuple[float, float]
    bay_width_m: float
    bay_length_m: float


def required_length_m(spec: StairSpec) -> float:
    return layout_stairs(spec, v_start=0.0).bay_length_m


def layout_stairs(spec: StairSpec, v_start: float | None = None) -> StairLayout:
    """Lay out `spec` in a bay; `v_start` shifts the core along v (default: at the bay's start)."""
    n, r, tr, w = spec.n_risers, spec.riser_m, spec.tread_m, spec.width_m
    m = MARGIN_M
    rail = 0.05
    if spec.kind == "straight":
        v0 = m + APPROACH_M if v_start is None else v_start
        length = (n - 1) * tr
        steps = tuple(((m, v0 + (k - 1) * tr, m + w, v0 + k * tr), k * r) for k in range(1, n))
        flight = (m, v0, m + w, v0 + length)
        rails: tuple[Rect, ...] = ((m + w, v0, m + w + rail, v0 + length), (m, v0 - rail, m + w + rail, v0))
        return StairLayout(
            steps, (flight,), (flight,), rails, (), (m + w / 2, v0 - 0.5), (m + w / 2, v0 + length + 0.5),
            bay_width_m=2 * m + w + LANE_M, bay_length_m=v0 + length + APPROACH_M + m,
        )  # fmt: skip
    n1 = n // 2
    if spec.kind == "U":
        g = GAP_M
        n2 = n - n1 - 1  # treads of flight 2
        overhang = max(0.0, (n2 - (n1 - 1)) * tr)  # flight 2 may end past flight 1's start
        v0 = m + APPROACH_M + overhang if v_start is None else v_start
        l1 = (n1 - 1) * tr
        u2 = m + w + g
        steps_list = [((m, v0 + (k - 1) * tr, m + w, v0 + k * tr), k * r) for k in range(1, n1)]
        landing = (m, v0 + l1, u2 + w, v0 + l1 + w)
        steps_list.append((landing, n1 * r))
        steps_list += [((u2, v0 + l1 - j * tr, u2 + w, v0 + l1 - (j - 1) * tr), (n1 + j) * r) for j in range(1, n2 + 1)]
        v_end = v0 + l1 - n2 * tr
        v_lo = min(v0, v_end)
        core = (m, v_lo, u2 + w, v0 + l1 + w)
        rails = (
            (u2 + w, v_lo, u2 + w + rail, v0 + l1 + w + rail),
            (m, v_lo - rail, u2, v_lo),
            (m, v0 + l1 + w, u2 + w, v0 + l1 + w + rail),
        )
        dividers = ((m + w, v_lo, u2, v0 + l1),)
        flights = ((m, v0, m + w, v0 + l1), landing, (u2, v_end, u2 + w, v0 + l1))
        return StairLayout(
            tuple(steps_list), flights, (core,), rails, dividers, (m + w / 2, v0 - 0.5), (u2 + w / 2, v_end - 0.5),
            bay_width_m=2 * m + 2 * w + g + LANE_M, bay_length_m=v0 + l1 + w + m + rail,
        )  # fmt: skip
    if spec.kind == "L":
        v0 = m + APPROACH_M if v_start is None else v_start
        l1 = (n1 - 1) * tr
        n2 = n - n1 - 1
        steps_list = [((m, v0 + (k - 1) * tr, m + w, v0 + k * tr), k * r) for k in range(1, n1)]
        landing = (m, v0 + l1, m + w, v0 + l1 + w)
        steps_list.append((landing, n1 * r))
        steps_list += [((m + w + (j - 1) * tr, v0 + l1, m + w + j * tr, v0 + l1 + w), (n1 + j) * r) for j in range(1, n2 + 1)]
        u_end = m + w + n2 * tr
        flights = ((m, v0, m + w, v0 + l1), landing, (m + w, v0 + l1, u_end, v0 + l1 + w))
        rails = (
            (m + w, v0, m + w + rail, v0 + l1),
            (m, v0 - rail, m + w + rail, v0),
            (m + w, v0 + l1 - rail, u_end, v0 + l1),
            (m, v0 + l1 + w, u_end, v0 + l1 + w + rail),
        )
        return StairLayout(
            tuple(steps_list), flights, flights, rails, (), (m + w / 2, v0 - 0.5), (u_end + 0.5, v0 + l1 + w / 2),
            bay_width_m=u_end + LANE_M + m, bay_length_m=v0 + l1 + w + m + rail,
        )  # fmt: skip
    raise ValueError(f"unknown staircase kind {spec.kind!r} (expected straight, L or U)")
