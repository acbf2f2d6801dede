"""benchmarks/odometry_drift.py: the per-frame drift attribution (no tracking)."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest

from tests.bench_support import load_benchmark
from tests.planes import motion


def _drift_module() -> ModuleType:
    return load_benchmark("odometry_drift.py", "odometry_drift")


def test_drift_attribution_finds_the_one_bad_frame() -> None:
    from aerrnav.mapping3d.frames import T_world_cam_from_pose

    drift = _drift_module()
    start = T_world_cam_from_pose(np.zeros(3), 0.0, 0.0, 0.88)  # level: camera z horizontal in the world
    motions_true = np.stack([motion((0.0, 0.0, 0.25)) if k % 3 else motion((0, 0, 0), 30.0) for k in range(30)])
    T_true = drift.compose(start, motions_true)
    motions_est = motions_true.copy()
    motions_est[10] = motion((0.0, 0.0, 0.0))  # a forward step missed
    T_est = drift.compose(start, motions_est)
    trans_m, rot_deg = drift.motion_errors(T_est, T_true)
    assert trans_m[10] == pytest.approx(0.25) and np.allclose(np.delete(trans_m, 10), 0.0, atol=1e-9)
    assert np.allclose(rot_deg, 0.0, atol=1e-3)
    savings = drift.ate_savings(T_est, T_true)
    assert int(np.argmax(savings)) == 10 and np.allclose(np.delete(savings, 10), 0.0, atol=1e-9)
    assert drift.ate_fixing_worst(T_est, T_true, np.array([10]), (1,))[1] == pytest.approx(0.0, abs=1e-9)
    assert [drift.motion_class(motions_true[k], T_true[k]) for k in (0, 1)] == ["turn", "forward"]
