"""Triangle-mesh assembly from boxes and cylinders, each part carrying a colour and an instance id."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

RGB = tuple[int, int, int]

# Unit-cube corners and outward-facing triangles (counter-clockwise seen from outside).
_CUBE_CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float
)
_CUBE_TRIANGLES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # bottom (-z)
        [4, 5, 6], [4, 6, 7],  # top (+z)
        [0, 1, 5], [0, 5, 4],  # -y
        [2, 3, 7], [2, 7, 6],  # +y
        [1, 2, 6], [1, 6, 5],  # +x
        [3, 0, 4], [3, 4, 7],  # -x
    ],
    dtype=np.int32,
)  # fmt: skip


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [min_xyz, max_xyz] in metres."""

    min_xyz: tuple[float, float, float]
    max_xyz: tuple[float, float, float]
    color: RGB

    def is_empty(self) -> bool:
        return any(hi - lo <= 1e-6 for lo, hi in zip(self.min_xyz, self.max_xyz, strict=True))


@dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder: centre (x, y), z range, radius (m)."""

    center_xy: tuple[float, float]
    z_min: float
    z_max: float
    radius: float
    color: RGB
    segments: int = 12


Part = Box | Cylinder


def box_arrays(box: Box) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    lo, hi = np.array(box.min_xyz), np.array(box.max_xyz)
    return lo + _CUBE_CORNERS * (hi - lo), _CUBE_TRIANGLES.copy()


def cylinder_arrays(cyl: Cylinder) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    n = cyl.segments
    angles = np.arange(n) * (2 * math.pi / n)
    ring = np.stack([cyl.center_xy[0] + cyl.radius * np.cos(angles), cyl.center_xy[1] + cyl.radius * np.sin(angles)], 1)
    bottom = np.column_stack([ring, np.full(n, cyl.z_min)])
    top = np.column_stack([ring, np.full(n, cyl.z_max)])
    centers = np.array([[*cyl.center_xy, cyl.z_min], [*cyl.center_xy, cyl.z_max]])
    vertices = np.vstack([bottom, top, centers])
    i = np.arange(n)
    j = (i + 1) % n
    cb, ct = 2 * n, 2 * n + 1
    sides = np.concatenate([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)])
    caps = np.concatenate([np.stack([np.full(n, cb), j, i], 1), np.stack([np.full(n, ct), n + i, n + j], 1)])
    return vertices, np.concatenate([sides, caps]).astype(np.int32)


class MeshBuilder:
    """Collects parts; `build()` returns arrays with each instance's triangles contiguous."""

    def __init__(self) -> None:
        self._vertices: list[NDArray[np.float64]] = []
        self._triangles: list[NDArray[np.int32]] = []
        self._colors: list[NDArray[np.uint8]] = []
        self._instance_ids: list[NDArray[np.int32]] = []
        self._n_vertices = 0

    def add(self, part: Part, instance_id: int) -> None:
        if isinstance(part, Box):
            if part.is_empty():
                return
            vertices, triangles = box_arrays(part)
        else:
            vertices, triangles = cylinder_arrays(part)
        self._vertices.append(vertices)
        self._triangles.append(triangles + self._n_vertices)
        self._colors.append(np.tile(np.array(part.color, dtype=np.uint8), (len(vertices), 1)))
        self._instance_ids.append(np.full(len(triangles), instance_id, dtype=np.int32))
        self._n_vertices += len(vertices)

    def add_all(self, parts: list[Part], instance_id: int) -> None:
        for part in parts:
            self.add(part, instance_id)

    def build(self) -> tuple[NDArray[np.float64], NDArray[np.int32], NDArray[np.uint8], NDArray[np.int32]]:
        """(vertices (N,3), triangles (M,3), vertex colours (N,3) uint8, triangle instance ids (M,))."""
        vertices = np.vstack(self._vertices)
        triangles = np.vstack(self._triangles)
        ids = np.concatenate(self._instance_ids)
        order = np.argsort(ids, kind="stable")
        return vertices, triangles[order], np.vstack(self._colors), ids[order]


def transform_parts(parts: list[Part], quarter_turns: int, offset_xyz: tuple[float, float, float]) -> list[Part]:
    """Rotate parts about the local origin by `quarter_turns` x 90 deg (about +z), then translate."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    ox, oy, oz = offset_xyz

    def xy(x: float, y: float) -> tuple[float, float]:
        return c * x - s * y + ox, s * x + c * y + oy

    out: list[Part] = []
    for part in parts:
        if isinstance(part, Box):
            a = xy(part.min_xyz[0], part.min_xyz[1])
            b = xy(part.max_xyz[0], part.max_xyz[1])
            out.append(
                Box(
                    (min(a[0], b[0]), min(a[1], b[1]), part.min_xyz[2] + oz),
                    (max(a[0], b[0]), max(a[1], b[1]), part.max_xyz[2] + oz),
                    part.color,
                )
            )
        else:
            out.append(
                Cylinder(xy(*part.center_xy), part.z_min + oz, part.z_max + oz, part.radius, part.color, part.segments)
            )
    return out
