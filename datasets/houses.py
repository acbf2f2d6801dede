"""Seeded procedural multi-floor houses.

Layout of every storey (top view, x along the long side):

    +--------+---------+--------+----------+
    | stair  |  room   |  room  |  stair   |   stair bays sit at the ends of the
    |  bay   +--d------+---d----+   bay    |   floors they join; the corridor runs
    | (0->1) |     corridor       door/arch|   between two strips of rooms and
    |        +--d------+---d----+  (1->2)  |   every room has a door onto it
    |        |  room   |  room  |          |
    +--------+---------+--------+----------+

Doors are openings with a lintel above them, so they can be found from geometry. The
stair bay opens onto the corridor through an arch (stairs "in a hallway") or a door
(stairs "behind a door"). Furniture is placed with room-conditioned priors, keeping the
doors reachable from each other.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from aerrnav.datasets.furniture_placement import furnish_room
from aerrnav.datasets.meshes import Box, MeshBuilder, Part
from aerrnav.datasets.scene import Door, Floor, InstanceInfo, Room, Scene, Staircase
from aerrnav.datasets.stairs_geometry import StairLayout, StairSpec, layout_stairs
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

log = logging.getLogger(__name__)

GENERATOR_VERSION = "aerrnav.houses/1"

FLOOR_FINISH_M = 0.02  # coloured floor layer on top of each slab
RAIL_HEIGHT_M = 1.0


class HouseConfig(BaseModel):
    """Ranges the generator samples from (all lengths in metres)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_floors: tuple[int, int] = Field((1, 3), description="Inclusive range of the number of storeys.")
    floor_area_m2: tuple[float, float] = Field((60.0, 200.0), description="Footprint area range per storey (m^2).")
    aspect_ratio: tuple[float, float] = Field((1.2, 1.8), description="Long side over short side of the footprint.")
    min_depth_m: float = Field(6.0, description="Smallest short side of the footprint (m).")
    storey_height_m: tuple[float, float] = Field((2.6, 3.2), description="Floor-to-floor height range (m).")
    slab_thickness_m: float = Field(0.15, description="Floor slab thickness (m).")
    wall_thickness_m: float = Field(0.1, description="Interior wall thickness (m).")
    riser_m: tuple[float, float] = Field((0.15, 0.20), description="Stair riser range (m).")
    tread_m: tuple[float, float] = Field((0.25, 0.32), description="Stair tread range (m).")
    stair_width_m: tuple[float, float] = Field((0.9, 1.2), description="Stair flight width range (m).")
    stair_kinds: tuple[Literal["straight", "L", "U"], ...] = Field(
        ("straight", "L", "U"), min_length=1, description="Staircase kinds to draw from."
    )
    stairs_behind_door_p: float = Field(0.5, ge=0, le=1, description="Chance a stair bay opens through a door.")
    corridor_width_m: tuple[float, float] = Field((1.3, 1.7), description="Corridor width range (m).")
    room_width_m: tuple[float, float] = Field((2.6, 4.6), description="Target room width range along the corridor (m).")
    door_width_m: tuple[float, float] = Field((0.85, 1.0), description="Door clear width range (m).")
    door_height_m: tuple[float, float] = Field((2.0, 2.1), description="Door clear height range (m).")
    connecting_door_p: float = Field(0.3, ge=0, le=1, description="Chance of a door between neighbouring rooms.")

    @model_validator(mode="after")
    def _ranges_are_positive_and_ordered(self) -> HouseConfig:
        """Every (low, high) range: 0 < low <= high (a house has at least one storey)."""
        for name, info in type(self).model_fields.items():
            if info.annotation in (tuple[int, int], tuple[float, float]):
                low, high = getattr(self, name)
                if not 0 < low <= high:
                    raise ValueError(f"{name}: expected 0 < low <= high, got ({low}, {high})")
        return self


@dataclass
class _Storey:
    index: int
    z_m: float
    height_m: float
    x_lo: float
    x_hi: float
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)


@dataclass
class _Builder:
    """Mesh plus instance table under construction."""

    mesh: MeshBuilder = field(default_factory=MeshBuilder)
    instances: dict[int, InstanceInfo] = field(default_factory=dict)

    def new_instance(self, category: str, floor: int | None, room_id: int | None = None) -> int:
        instance_id = len(self.instances) + 1
        self.instances[instance_id] = InstanceInfo(category, floor, room_id, f"{category}_{instance_id}")
        return instance_id

    def add(self, parts: list[Part], category: str, floor: int | None, room_id: int | None = None) -> int:
        instance_id = self.new_instance(category, floor, room_id)
        self.mesh.add_all(parts, instance_id)
        return instance_id


def _u(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _stair_spec(rng: np.random.Generator, config: HouseConfig, height_m: float, kind: str) -> StairSpec:
    n_min = math.ceil(height_m / config.riser_m[1])
    n_max = max(n_min, math.floor(height_m / config.riser_m[0]))
    n = int(rng.integers(n_min, n_max + 1))
    return StairSpec(kind, n, height_m / n, _u(rng, config.tread_m), _u(rng, config.stair_width_m))


def _choose_stairs(
    rng: np.random.Generator, config: HouseConfig, height_m: float, depth_m: float
) -> tuple[StairLayout, StairSpec]:
    """A staircase kind that fits a bay as long as the footprint depth, trying others in turn."""
    kinds = list(rng.permutation(list(config.stair_kinds)))
    for kind in [*kinds, "U", "L"]:
        spec = _stair_spec(rng, config, height_m, str(kind))
        layout = layout_stairs(spec)
        if layout.bay_length_m <= depth_m - 0.1:
            return layout, spec
    raise ValueError(f"no staircase fits a {depth_m:.2f} m deep footprint for a {height_m:.2f} m storey")


@dataclass(frozen=True)
class _PlacedStairs:
    layout: StairLayout
    spec: StairSpec
    lower_floor: int
    side: str  # "left" (x = 0 end) or "right"
    flip_v: bool


class _BayFrame:
    """Maps bay (u, v) to world (x, y)."""

    def __init__(self, side: str, width_m: float, depth_m: float, flip_v: bool) -> None:
        self.side, self.width_m, self.depth_m, self.flip_v = side, width_m, depth_m, flip_v

    def xy(self, u: float, v: float) -> tuple[float, float]:
        x = u if self.side == "left" else self.width_m - u
        y = self.depth_m - v if self.flip_v else v
        return x, y

    def rect(self, rect: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        (xa, ya), (xb, yb) = self.xy(rect[0], rect[1]), self.xy(rect[2], rect[3])
        return min(xa, xb), min(ya, yb), max(xa, xb), max(ya, yb)


def _rgb(values: NDArray[np.integer]) -> tuple[int, int, int]:
    """An (r, g, b) colour of three integers."""
    return int(values[0]), int(values[1]), int(values[2])


def _box_xy(rect: tuple[float, float, float, float], z0: float, z1: float, color: tuple[int, int, int]) -> Box:
    return Box((rect[0], rect[1], z0), (rect[2], rect[3], z1), color)


def _subtract_rects(outer: tuple[float, float, float, float], holes: list[tuple[float, float, float, float]]):
    """Axis-aligned rectangles covering `outer` minus `holes` (grid decomposition)."""
    xs = sorted({outer[0], outer[2], *(min(max(h[0], outer[0]), outer[2]) for h in holes),
                 *(min(max(h[2], outer[0]), outer[2]) for h in holes)})
    ys = sorted({outer[1], outer[3], *(min(max(h[1], outer[1]), outer[3]) for h in holes),
                 *(min(max(h[3], outer[1]), outer[3]) for h in holes)})
    out = []
    for x0, x1 in itertools.pairwise(xs):
        for y0, y1 in itertools.pairwise(ys):
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            if x1 - x0 > 1e-6 and y1 - y0 > 1e-6 and not any(h[0] < cx < h[2] and h[1] < cy < h[3] for h in holes):
                out.append((x0, y0, x1, y1))
    return out


def _wall_with_openings(
    axis: str, at: float, start: float, end: float, openings: list[tuple[float, float, float]],
    z0: float, z1: float, thickness: float, color: tuple[int, int, int],
) -> tuple[list[Part], list[Part]]:
    """Wall boxes along x (axis "x": y = at) or y; openings are (centre, width, height).

    Returns (wall parts, lintel parts)."""
    walls: list[Part] = []
    lintels: list[Part] = []
    cursor = start
    half = thickness / 2

    def seg(a: float, b: float, za: float, zb: float) -> Box:
        if axis == "x":
            return Box((a, at - half, za), (b, at + half, zb), color)
        return Box((at - half, a, za), (at + half, b, zb), color)

    for center, width, height in sorted(openings):
        a, b = center - width / 2, center + width / 2
        walls.append(seg(cursor, a, z0, z1))
        lintels.append(seg(a, b, z0 + height, z1))
        cursor = b
    walls.append(seg(cursor, end, z0, z1))
    return walls, lintels


def _split_strip(rng: np.random.Generator, x_lo: float, x_hi: float, config: HouseConfig) -> list[float]:
    """Cut positions (incl. ends) dividing [x_lo, x_hi] into rooms of roughly the configured width."""
    length = x_hi - x_lo
    n = max(1, round(length / _u(rng, config.room_width_m)))
    weights = rng.uniform(0.7, 1.3, n)
    cuts = x_lo + np.concatenate([[0.0], np.cumsum(weights) / weights.sum()]) * length
    return [float(c) for c in cuts]


_TYPES_GROUND = ["living_room", "kitchen", "dining_room", "office", "laundry", "bedroom", "gym", "office"]
_TYPES_UPPER = ["bedroom", "bedroom", "office", "bedroom", "living_room", "laundry", "gym", "bedroom"]
_TYPES_SINGLE = ["living_room", "bedroom", "kitchen", "dining_room", "bedroom", "office", "laundry", "gym"]


def _room_types(rng: np.random.Generator, areas: list[float], storey: int, n_storeys: int) -> list[str]:
    """Largest rooms get the first types of the storey's list; the smallest is a bathroom."""
    base = _TYPES_SINGLE if n_storeys == 1 else (_TYPES_GROUND if storey == 0 else _TYPES_UPPER)
    sequence = base[:2] + list(rng.permutation(base[2:]))
    order = np.argsort(areas)[::-1]
    types = [""] * len(areas)
    smallest = int(order[-1])
    types[smallest] = "bathroom"
    rest = [int(i) for i in order if int(i) != smallest]
    for rank, i in enumerate(rest):
        types[i] = sequence[rank % len(sequence)]
    return types


def generate_house(seed: int, config: HouseConfig | None = None, name: str | None = None) -> Scene:
    """A furnished multi-floor house; the same seed and config give the same scene."""
    config = config or HouseConfig()
    rng = np.random.default_rng(seed)
    n_storeys = int(rng.integers(config.n_floors[0], config.n_floors[1] + 1))
    heights = [_u(rng, config.storey_height_m) for _ in range(n_storeys)]
    levels = [float(v) for v in np.concatenate([[0.0], np.cumsum(heights)])]
    area = _u(rng, config.floor_area_m2)
    aspect = _u(rng, config.aspect_ratio)
    depth = max(config.min_depth_m, math.sqrt(area / aspect))
    width = area / depth

    placed: list[_PlacedStairs] = []
    first_side = str(rng.choice(["left", "right"]))
    for lower in range(n_storeys - 1):
        layout, spec = _choose_stairs(rng, config, heights[lower], depth)
        side = first_side if lower % 2 == 0 else ("right" if first_side == "left" else "left")
        placed.append(_PlacedStairs(layout, spec, lower, side, bool(rng.random() < 0.5)))
    bay_total = sum(p.layout.bay_width_m for p in placed[:2])
    width = max(width, bay_total + 5.5)

    corridor_w = _u(rng, config.corridor_width_m)
    y_corridor = (depth - corridor_w) / 2 + float(rng.uniform(-0.15, 0.15)) * (depth - corridor_w)
    b = _Builder()
    wt = config.wall_thickness_m
    storeys: list[_Storey] = []
    stairs_meta: list[Staircase] = []
    room_id = 0
    wall_color = _rgb(rng.integers(215, 245, 3))
    floor_color = _rgb(np.array([150, 110, 75]) + rng.integers(-20, 20, 3))
    ceiling_color = (236, 236, 232)

    for f in range(n_storeys):
        z, h = levels[f], heights[f]
        bays = [p for p in placed if p.lower_floor in (f, f - 1)]
        x_lo = max((p.layout.bay_width_m for p in bays if p.side == "left"), default=0.0)
        x_hi = width - max((p.layout.bay_width_m for p in bays if p.side == "right"), default=0.0)
        st = _Storey(f, z, h, x_lo, x_hi)
        storeys.append(st)
        z_ceiling = z + h - config.slab_thickness_m
        door_h = _u(rng, config.door_height_m)
        wall_parts: list[Part] = []
        lintel_parts: list[list[Part]] = []

        # Slab: structure (the ceiling of the storey below) and the floor finish, cut by stair openings.
        holes = [
            _BayFrame(p.side, width, depth, p.flip_v).rect(r)
            for p in placed if p.lower_floor == f - 1 for r in p.layout.opening
        ]  # fmt: skip
        slab_rects = _subtract_rects((0.0, 0.0, width, depth), holes)
        b.add([_box_xy(r, z - config.slab_thickness_m, z - FLOOR_FINISH_M, ceiling_color) for r in slab_rects],
              "ceiling" if f > 0 else "floor", f - 1 if f > 0 else 0)
        b.add([_box_xy(r, z - FLOOR_FINISH_M, z, floor_color) for r in slab_rects], "floor", f)

        # Exterior walls.
        ext = 0.15
        wall_parts += [
            Box((-ext, -ext, z), (width + ext, 0.0, z_ceiling), wall_color),
            Box((-ext, depth, z), (width + ext, depth + ext, z_ceiling), wall_color),
            Box((-ext, 0.0, z), (0.0, depth, z_ceiling), wall_color),
            Box((width, 0.0, z), (width + ext, depth, z_ceiling), wall_color),
        ]

        # Corridor and the two strips of rooms.
        corridor_rect = (x_lo, y_corridor, x_hi, y_corridor + corridor_w)
        corridor_id = room_id
        st.rooms.append(Room(corridor_id, f, "hallway", _rect_polygon(corridor_rect)))
        room_id += 1
        strips = [(0.0, y_corridor, y_corridor), (y_corridor + corridor_w, depth, y_corridor + corridor_w)]
        strip_rooms: list[tuple[int, tuple[float, float, float, float], float]] = []  # id, rect, corridor wall y
        for y0, y1, wall_y in strips:
            cuts = _split_strip(rng, x_lo, x_hi, config)
            for k in range(len(cuts) - 1):
                strip_rooms.append((room_id, (cuts[k], y0, cuts[k + 1], y1), wall_y))
                room_id += 1
            # Walls between neighbouring rooms, some with a connecting door.
            for k in range(1, len(cuts) - 1):
                openings = []
                if rng.random() < config.connecting_door_p:
                    dw = _u(rng, config.door_width_m)
                    c = float(rng.uniform(y0 + dw / 2 + 0.3, y1 - dw / 2 - 0.3))
                    openings.append((c, dw, door_h))
                    left_id, right_id = strip_rooms[-(len(cuts) - 1) + k - 1][0], strip_rooms[-(len(cuts) - 1) + k][0]
                    st.doors.append(Door(f, (cuts[k], c), dw, door_h, 0.0, (left_id, right_id)))
                walls, lintels = _wall_with_openings("y", cuts[k], y0, y1, openings, z, z_ceiling, wt, wall_color)
                wall_parts += walls
                lintel_parts += [[p] for p in lintels]
        areas = [(r[2] - r[0]) * (r[3] - r[1]) for _, r, _ in strip_rooms]
        types = _room_types(rng, areas, f, n_storeys)
        for wall_y in (y_corridor, y_corridor + corridor_w):
            openings = []
            for rid, rect, wy in strip_rooms:
                if wy != wall_y:
                    continue
                dw = _u(rng, config.door_width_m)
                c = float(rng.uniform(rect[0] + dw / 2 + 0.25, rect[2] - dw / 2 - 0.25))
                openings.append((c, dw, door_h))
                normal = -math.pi / 2 if wall_y == y_corridor else math.pi / 2
                st.doors.append(Door(f, (c, wall_y), dw, door_h, normal, (corridor_id, rid)))
            walls, lintels = _wall_with_openings("x", wall_y, x_lo, x_hi, openings, z, z_ceiling, wt, wall_color)
            wall_parts += walls
            lintel_parts += [[p] for p in lintels]
        for (rid, rect, _), room_type in zip(strip_rooms, types, strict=True):
            st.rooms.append(Room(rid, f, room_type, _rect_polygon(rect)))

        # Stair bays on this storey: their inner wall (arch or door onto the corridor) and the stairs.
        for p in bays:
            frame = _BayFrame(p.side, width, depth, p.flip_v)
            bay_x = p.layout.bay_width_m if p.side == "left" else width - p.layout.bay_width_m
            bay_rect = (0.0, 0.0, bay_x, depth) if p.side == "left" else (bay_x, 0.0, width, depth)
            bay_id = room_id
            room_id += 1
            st.rooms.append(Room(bay_id, f, "hallway", _rect_polygon(bay_rect)))
            behind_door = rng.random() < config.stairs_behind_door_p
            opening_w = _u(rng, config.door_width_m) if behind_door else corridor_w - 0.2
            c = y_corridor + corridor_w / 2
            walls, lintels = _wall_with_openings("y", bay_x, 0.0, depth, [(c, opening_w, door_h)], z, z_ceiling, wt, wall_color)
            wall_parts += walls
            lintel_parts += [[p_] for p_ in lintels]
            normal = 0.0 if p.side == "left" else math.pi
            st.doors.append(Door(f, (bay_x, c), opening_w, door_h, normal, (corridor_id, bay_id)))
            if p.lower_floor == f:
                stairs_meta.append(_build_stairs(b, p, frame, len(stairs_meta), levels, f))
        b.add(wall_parts, "wall", f)
        for lintel in lintel_parts:
            b.add(lintel, "door_frame", f)
        # Furniture.
        for room in st.rooms:
            if room.room_type == "hallway" and room.room_id != corridor_id:
                continue  # stair bays stay clear
            room_doors = [d for d in st.doors if room.room_id in d.rooms]
            furnish_room(b, rng, room, room_doors, z, wall_items_only=room.room_id == corridor_id)

    # Roof.
    z_top = levels[-1]
    b.add([Box((-0.15, -0.15, z_top - config.slab_thickness_m), (width + 0.15, depth + 0.15, z_top), ceiling_color)],
          "ceiling", n_storeys - 1)

    vertices, triangles, colors, ids = b.mesh.build()
    return Scene(
        name=name or f"house_{seed:05d}",
        vertices_world=vertices,
        triangles=triangles,
        vertex_colors=colors,
        triangle_instance_ids=ids,
        instances=b.instances,
        rooms=[r for s in storeys for r in s.rooms],
        floors=[Floor(i, levels[i], heights[i]) for i in range(n_storeys)],
        stairs=stairs_meta,
        doors=[d for s in storeys for d in s.doors],
        metadata={
            "generator": GENERATOR_VERSION, "seed": int(seed), "footprint_m": [round(width, 4), round(depth, 4)],
            "config": config.model_dump(mode="json"),
        },
    )  # fmt: skip


def _rect_polygon(rect: tuple[float, float, float, float]) -> tuple[tuple[float, float], ...]:
    x0, y0, x1, y1 = (round(v, 4) for v in rect)
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _build_stairs(b: _Builder, p: _PlacedStairs, frame: _BayFrame, stair_id: int, levels: list[float], f: int) -> Staircase:
    z0, z1 = levels[f], levels[f + 1]
    tread_color, rail_color = (165, 125, 90), (90, 80, 75)
    steps = [_box_xy(frame.rect(rect), z0, z0 + top, tread_color) for rect, top in p.layout.steps]
    b.add(steps, "stairs", f)
    rails = [_box_xy(frame.rect(r), z1, z1 + RAIL_HEIGHT_M, rail_color) for r in p.layout.rails]
    rails += [_box_xy(frame.rect(r), z0, z1 + RAIL_HEIGHT_M, rail_color) for r in p.layout.dividers]
    b.add(rails, "railing", f + 1)
    bx, by = frame.xy(*p.layout.bottom_entry_uv)
    tx, ty = frame.xy(*p.layout.top_entry_uv)
    return Staircase(
        stair_id=stair_id, kind=p.spec.kind, floors=(f, f + 1),
        footprint_rects_xy=tuple(tuple(round(v, 4) for v in frame.rect(r)) for r in p.layout.flights_and_landings),
        bottom_entry_xyz=(round(bx, 4), round(by, 4), z0), top_entry_xyz=(round(tx, 4), round(ty, 4), z1),
        riser_m=p.spec.riser_m, tread_m=p.spec.tread_m, width_m=p.spec.width_m, n_risers=p.spec.n_risers,
    )  # fmt: skip
