"""Tread levels of a stair region cleaned of levels that are no tread.

Between two treads a few cells can show a height of their own: a nosing seen at a grazing
angle, two treads' heights mixed in one cell. Such a level breaks the regular rise the stair
test asks for, and the flight under the agent's feet vanished from the map. Heights in m, z up.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def without_minor_levels(treads: list[NDArray[np.int64]], tread_z_m: NDArray[np.float64],
                         min_rise_m: float) -> tuple[list[NDArray[np.int64]], NDArray[np.float64]]:
    """Tread levels (cell index arrays, lowest first) and their heights (m), with each pair of levels
    closer than `min_rise_m` resolved by leaving out the one of fewer cells."""
    kept, z = list(treads), np.asarray(tread_z_m, float)
    while len(kept) >= 2 and (close := np.flatnonzero(np.diff(z) < min_rise_m)).size:
        k = int(close[0])
        drop = k if len(kept[k]) < len(kept[k + 1]) else k + 1
        del kept[drop]
        z = np.delete(z, drop)
    return kept, z
