"""Recognisable composite furniture meshes built from boxes and cylinders.

Every model is in a local frame: footprint centred on the origin, x across its width,
its front facing +y, z up from the floor (m). A model may hold several objects (a TV on
its stand, cushions on a sofa), each with its own category and so its own instance.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from aerrnav.datasets.meshes import RGB, Box, Cylinder, Part

HM3D_CATEGORIES = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
# REFERENCE.md, "MP3D 21 categories".
MP3D_CATEGORIES = (
    "chair", "table", "picture", "cabinet", "cushion", "sofa", "bed", "chest_of_drawers", "plant", "sink",
    "toilet", "stool", "towel", "tv_monitor", "shower", "bathtub", "counter", "fireplace", "gym_equipment",
    "seating", "clothes",
)  # fmt: skip


@dataclass(frozen=True)
class FurnitureModel:
    """Local-frame parts grouped by object: [(category, parts), ...]; footprint width x depth (m)."""

    width_m: float
    depth_m: float
    height_m: float
    objects: tuple[tuple[str, tuple[Part, ...]], ...]
    against_wall: bool = True


def _b(x0: float, y0: float, z0: float, x1: float, y1: float, z1: float, color: RGB) -> Box:
    return Box((x0, y0, z0), (x1, y1, z1), color)


def _jitter(rng: np.random.Generator, color: RGB, amount: int = 18) -> RGB:
    c = np.clip(np.array(color) + rng.integers(-amount, amount + 1, 3), 0, 255)
    return (int(c[0]), int(c[1]), int(c[2]))


def _legs(w: float, d: float, h: float, t: float, color: RGB) -> list[Part]:
    xs, ys = (-w / 2, w / 2 - t), (-d / 2, d / 2 - t)
    return [_b(x, y, 0, x + t, y + t, h, color) for x in xs for y in ys]


def bed(rng: np.random.Generator) -> FurnitureModel:
    w, d = float(rng.choice([1.0, 1.4, 1.6, 1.8])), 2.0
    wood, sheet = _jitter(rng, (120, 85, 55)), _jitter(rng, (225, 225, 235))
    parts: list[Part] = [
        _b(-w / 2, -d / 2, 0, w / 2, d / 2, 0.3, wood),
        _b(-w / 2 + 0.03, -d / 2 + 0.05, 0.3, w / 2 - 0.03, d / 2 - 0.02, 0.52, sheet),
        _b(-w / 2, -d / 2, 0, w / 2, -d / 2 + 0.06, 1.0, wood),
    ]
    n_pillows = 1 if w < 1.2 else 2
    pw = (w - 0.2) / n_pillows
    for k in range(n_pillows):
        x0 = -w / 2 + 0.1 + k * pw
        parts.append(_b(x0 + 0.03, -d / 2 + 0.1, 0.52, x0 + pw - 0.03, -d / 2 + 0.45, 0.62, (245, 245, 250)))
    return FurnitureModel(w, d, 1.0, (("bed", tuple(parts)),))


def toilet(rng: np.random.Generator) -> FurnitureModel:
    white = _jitter(rng, (240, 240, 240), 8)
    parts: list[Part] = [
        _b(-0.2, -0.35, 0, 0.2, 0.25, 0.4, white),
        _b(-0.22, -0.35, 0.4, 0.22, 0.28, 0.44, (230, 230, 225)),
        _b(-0.23, -0.35, 0.4, 0.23, -0.15, 0.8, white),
    ]
    return FurnitureModel(0.46, 0.63, 0.8, (("toilet", tuple(parts)),))


def sink(rng: np.random.Generator) -> FurnitureModel:
    cab, white = _jitter(rng, (170, 150, 120)), (235, 238, 240)
    parts: list[Part] = [
        _b(-0.3, -0.22, 0, 0.3, 0.22, 0.8, cab),
        _b(-0.32, -0.24, 0.8, 0.32, 0.24, 0.86, white),
        _b(-0.05, -0.22, 0.86, 0.05, -0.12, 1.05, (180, 180, 190)),
    ]
    return FurnitureModel(0.64, 0.48, 1.05, (("sink", tuple(parts)),))


def bathtub(rng: np.random.Generator) -> FurnitureModel:
    white = _jitter(rng, (240, 242, 245), 6)
    w, d, h, t = 1.6, 0.75, 0.55, 0.08
    parts: list[Part] = [
        _b(-w / 2, -d / 2, 0, w / 2, d / 2, 0.12, white),
        _b(-w / 2, -d / 2, 0, w / 2, -d / 2 + t, h, white),
        _b(-w / 2, d / 2 - t, 0, w / 2, d / 2, h, white),
        _b(-w / 2, -d / 2, 0, -w / 2 + t, d / 2, h, white),
        _b(w / 2 - t, -d / 2, 0, w / 2, d / 2, h, white),
    ]
    return FurnitureModel(w, d, h, (("bathtub", tuple(parts)),))


def shower(rng: np.random.Generator) -> FurnitureModel:
    glass, tray = (190, 215, 225), (230, 230, 230)
    s = 0.9
    parts: list[Part] = [
        _b(-s / 2, -s / 2, 0, s / 2, s / 2, 0.06, tray),
        _b(-s / 2, s / 2 - 0.02, 0, s / 2, s / 2, 2.0, glass),
        _b(-s / 2, -s / 2, 0, -s / 2 + 0.02, s / 2, 2.0, glass),
        _b(-0.03, -s / 2, 1.8, 0.03, -s / 2 + 0.25, 1.86, (160, 160, 170)),
    ]
    return FurnitureModel(s, s, 2.0, (("shower", tuple(parts)),))


def towel(rng: np.random.Generator) -> FurnitureModel:
    color = _jitter(rng, tuple(int(v) for v in rng.choice([[200, 60, 60], [60, 120, 190], [240, 240, 230]])), 10)
    parts: list[Part] = [_b(-0.25, -0.04, 0.9, 0.25, 0.0, 1.5, color), _b(-0.3, -0.06, 1.45, 0.3, 0.0, 1.5, (150, 150, 155))]
    return FurnitureModel(0.6, 0.06, 1.5, (("towel", tuple(parts)),))


def sofa(rng: np.random.Generator) -> FurnitureModel:
    w, d = float(rng.uniform(1.7, 2.3)), 0.9
    fabric = _jitter(rng, tuple(int(v) for v in rng.choice([[90, 100, 140], [140, 110, 90], [110, 130, 100]])), 15)
    parts: list[Part] = [
        _b(-w / 2, -d / 2, 0, w / 2, d / 2, 0.42, fabric),
        _b(-w / 2, -d / 2, 0.42, w / 2, -d / 2 + 0.22, 0.85, fabric),
        _b(-w / 2, -d / 2, 0.42, -w / 2 + 0.2, d / 2, 0.62, fabric),
        _b(w / 2 - 0.2, -d / 2, 0.42, w / 2, d / 2, 0.62, fabric),
    ]
    objects: list[tuple[str, tuple[Part, ...]]] = [("sofa", tuple(parts))]
    if rng.random() < 0.6:
        accent = _jitter(rng, (210, 170, 60))
        for x in (-w / 2 + 0.35, w / 2 - 0.35):
            objects.append(("cushion", (_b(x - 0.2, -d / 2 + 0.22, 0.42, x + 0.2, -d / 2 + 0.34, 0.78, accent),)))
    return FurnitureModel(w, d, 0.85, tuple(objects))


def seating(rng: np.random.Generator) -> FurnitureModel:
    fabric = _jitter(rng, (150, 80, 70))
    w, d = 0.85, 0.85
    parts: list[Part] = [
        _b(-w / 2, -d / 2, 0.1, w / 2, d / 2, 0.42, fabric),
        _b(-w / 2, -d / 2, 0.42, w / 2, -d / 2 + 0.18, 0.9, fabric),
        _b(-w / 2, -d / 2, 0.42, -w / 2 + 0.15, d / 2, 0.6, fabric),
        _b(w / 2 - 0.15, -d / 2, 0.42, w / 2, d / 2, 0.6, fabric),
        *_legs(w, d, 0.1, 0.05, (60, 40, 30)),
    ]
    return FurnitureModel(w, d, 0.9, (("seating", tuple(parts)),))


def tv_monitor(rng: np.random.Generator) -> FurnitureModel:
    """A TV on a low cabinet."""
    w = float(rng.uniform(1.0, 1.6))
    stand = _jitter(rng, (70, 60, 55))
    screen_w = w * 0.8
    screen: list[Part] = [
        _b(-screen_w / 2, -0.12, 0.55, screen_w / 2, -0.06, 0.55 + screen_w * 0.58, (15, 15, 20)),
        _b(-0.1, -0.16, 0.5, 0.1, -0.02, 0.56, (40, 40, 45)),
    ]
    cab: list[Part] = [_b(-w / 2, -0.2, 0, w / 2, 0.2, 0.5, stand)]
    return FurnitureModel(w, 0.4, 0.55 + screen_w * 0.58, (("tv_monitor", tuple(screen)), ("cabinet", tuple(cab))))


def chair(rng: np.random.Generator) -> FurnitureModel:
    wood = _jitter(rng, (130, 90, 60))
    seat = _jitter(rng, (150, 60, 50)) if rng.random() < 0.5 else wood
    s = 0.46
    parts: list[Part] = [
        *_legs(s, s, 0.43, 0.04, wood),
        _b(-s / 2, -s / 2, 0.43, s / 2, s / 2, 0.48, seat),
        _b(-s / 2, -s / 2, 0.48, s / 2, -s / 2 + 0.05, 0.95, wood),
    ]
    return FurnitureModel(s, s, 0.95, (("chair", tuple(parts)),), against_wall=False)


def table(rng: np.random.Generator, width_m: float | None = None, depth_m: float | None = None,
          height_m: float = 0.75) -> FurnitureModel:
    w = width_m if width_m is not None else float(rng.uniform(1.1, 1.8))
    d = depth_m if depth_m is not None else float(rng.uniform(0.7, 1.0))
    wood = _jitter(rng, (150, 110, 70))
    parts: list[Part] = [*_legs(w, d, height_m - 0.04, 0.06, wood), _b(-w / 2, -d / 2, height_m - 0.04, w / 2, d / 2, height_m, wood)]
    return FurnitureModel(w, d, height_m, (("table", tuple(parts)),), against_wall=False)


def coffee_table(rng: np.random.Generator) -> FurnitureModel:
    return table(rng, float(rng.uniform(0.8, 1.2)), float(rng.uniform(0.5, 0.6)), 0.42)


def desk(rng: np.random.Generator) -> FurnitureModel:
    model = table(rng, float(rng.uniform(1.1, 1.5)), 0.65)
    return FurnitureModel(model.width_m, model.depth_m, model.height_m, model.objects, against_wall=True)


def plant(rng: np.random.Generator) -> FurnitureModel:
    pot_r, pot_h = float(rng.uniform(0.13, 0.2)), float(rng.uniform(0.25, 0.4))
    green = _jitter(rng, (50, 130, 55), 25)
    top = pot_h + float(rng.uniform(0.5, 1.0))
    parts: list[Part] = [
        Cylinder((0.0, 0.0), 0.0, pot_h, pot_r, _jitter(rng, (170, 90, 60))),
        Cylinder((0.0, 0.0), pot_h, top, pot_r * 0.25, (70, 90, 40), 6),
        Cylinder((0.0, 0.0), pot_h + 0.25 * (top - pot_h), top, pot_r * 1.6, green, 8),
    ]
    r = pot_r * 1.6
    return FurnitureModel(2 * r, 2 * r, top, (("plant", tuple(parts)),), against_wall=False)


def cabinet(rng: np.random.Generator) -> FurnitureModel:
    w, h = float(rng.uniform(0.6, 1.2)), float(rng.uniform(0.8, 1.9))
    body, door = _jitter(rng, (200, 190, 170)), _jitter(rng, (170, 155, 130))
    parts: list[Part] = [_b(-w / 2, -0.22, 0, w / 2, 0.22, h, body)]
    parts += [_b(x0 + 0.02, 0.22, 0.05, x0 + w / 2 - 0.02, 0.24, h - 0.05, door) for x0 in (-w / 2, 0.0)]
    return FurnitureModel(w, 0.48, h, (("cabinet", tuple(parts)),))


def chest_of_drawers(rng: np.random.Generator) -> FurnitureModel:
    w = float(rng.uniform(0.8, 1.3))
    body, front = _jitter(rng, (140, 100, 70)), _jitter(rng, (170, 130, 90))
    parts: list[Part] = [_b(-w / 2, -0.25, 0, w / 2, 0.23, 0.95, body)]
    parts += [_b(-w / 2 + 0.03, 0.23, 0.05 + k * 0.3, w / 2 - 0.03, 0.25, 0.3 + k * 0.3, front) for k in range(3)]
    return FurnitureModel(w, 0.5, 0.95, (("chest_of_drawers", tuple(parts)),))


def counter(rng: np.random.Generator) -> FurnitureModel:
    w = float(rng.uniform(1.6, 2.8))
    body, top = _jitter(rng, (230, 225, 215)), _jitter(rng, (90, 90, 95))
    parts: list[Part] = [_b(-w / 2, -0.3, 0, w / 2, 0.28, 0.86, body), _b(-w / 2, -0.3, 0.86, w / 2, 0.3, 0.9, top)]
    return FurnitureModel(w, 0.6, 0.9, (("counter", tuple(parts)),))


def stool(rng: np.random.Generator) -> FurnitureModel:
    metal, seat = (120, 120, 130), _jitter(rng, (60, 60, 70))
    parts: list[Part] = [Cylinder((0, 0), 0, 0.62, 0.03, metal, 6), Cylinder((0, 0), 0.62, 0.68, 0.18, seat),
                         Cylinder((0, 0), 0, 0.03, 0.18, metal)]
    return FurnitureModel(0.36, 0.36, 0.68, (("stool", tuple(parts)),), against_wall=False)


def fireplace(rng: np.random.Generator) -> FurnitureModel:
    stone = _jitter(rng, (150, 140, 130))
    parts: list[Part] = [
        _b(-0.75, -0.25, 0, -0.4, 0.2, 1.1, stone), _b(0.4, -0.25, 0, 0.75, 0.2, 1.1, stone),
        _b(-0.75, -0.25, 0.75, 0.75, 0.2, 1.1, stone), _b(-0.4, -0.25, 0, 0.4, -0.05, 0.75, (30, 25, 25)),
        _b(-0.85, -0.25, 1.1, 0.85, 0.25, 1.16, (120, 90, 70)),
    ]
    return FurnitureModel(1.7, 0.5, 1.16, (("fireplace", tuple(parts)),))


def picture(rng: np.random.Generator) -> FurnitureModel:
    w, h = float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.4, 0.8))
    z0 = float(rng.uniform(1.2, 1.5))
    parts: list[Part] = [_b(-w / 2, -0.03, z0, w / 2, 0.0, z0 + h, (60, 45, 30)),
                         _b(-w / 2 + 0.05, 0.0, z0 + 0.05, w / 2 - 0.05, 0.01, z0 + h - 0.05, _jitter(rng, (120, 150, 170), 60))]
    return FurnitureModel(w, 0.04, z0 + h, (("picture", tuple(parts)),))


def gym_equipment(rng: np.random.Generator) -> FurnitureModel:
    dark = (45, 45, 50)
    parts: list[Part] = [_b(-0.35, -0.8, 0, 0.35, 0.8, 0.2, dark), _b(-0.35, -0.8, 0.2, -0.3, -0.6, 1.3, dark),
                         _b(0.3, -0.8, 0.2, 0.35, -0.6, 1.3, dark), _b(-0.35, -0.8, 1.2, 0.35, -0.55, 1.35, (90, 90, 100))]
    return FurnitureModel(0.7, 1.6, 1.35, (("gym_equipment", tuple(parts)),))


def clothes(rng: np.random.Generator) -> FurnitureModel:
    metal = (150, 150, 155)
    parts: list[Part] = [_b(-0.5, -0.2, 0, -0.47, 0.2, 1.6, metal), _b(0.47, -0.2, 0, 0.5, 0.2, 1.6, metal),
                         _b(-0.5, -0.02, 1.57, 0.5, 0.02, 1.6, metal)]
    garments = [_b(-0.4 + 0.2 * k, -0.18, 0.7, -0.25 + 0.2 * k, 0.18, 1.55, _jitter(rng, (120, 80, 140), 70)) for k in range(4)]
    return FurnitureModel(1.0, 0.4, 1.6, (("cabinet", tuple(parts)), ("clothes", tuple(garments))))


BUILDERS: dict[str, Callable[[np.random.Generator], FurnitureModel]] = {
    "bed": bed, "toilet": toilet, "sink": sink, "bathtub": bathtub, "shower": shower, "towel": towel,
    "sofa": sofa, "seating": seating, "tv_monitor": tv_monitor, "chair": chair, "table": table,
    "coffee_table": coffee_table, "desk": desk, "plant": plant, "cabinet": cabinet,
    "chest_of_drawers": chest_of_drawers, "counter": counter, "stool": stool, "fireplace": fireplace,
    "picture": picture, "gym_equipment": gym_equipment, "clothes": clothes,
}  # fmt: skip
