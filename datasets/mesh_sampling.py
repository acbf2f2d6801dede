"""Seeded, area-weighted point sampling on triangle meshes (ground truth for map evaluation)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def sample_surface_points(vertices: NDArray[np.float64], triangles: NDArray[np.int32], n_points: int,
                          seed: int = 0) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """`n_points` points (N, 3) uniform over the surface, and the triangle each lies on."""
    tri = vertices[triangles]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if tri.shape[0] == 0 or areas.sum() <= 0 or n_points <= 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tri), size=n_points, p=areas / areas.sum())
    u, v = rng.random((2, n_points))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[pick]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), pick
