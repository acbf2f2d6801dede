"""benchmarks/loop_edges.py: loop closure replayed over a recorded survey, each edge against the truth."""

from __future__ import annotations

import numpy as np
import pytest

from tests.bench_support import load_benchmark


def test_a_replay_with_the_true_poses_stays_on_them(tmp_path) -> None:
    """Fed the survey's own true poses, loop closure finds loops on the revisits of a second lap and
    keeps the trajectory where it was; the oracle's edges are the edges found."""
    from aerrnav.agent.record import record_sequence
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.sequences import RgbdSequence
    from aerrnav.datasets.simulator import SimConfig
    from aerrnav.datasets.survey import SurveyConfig

    loop_edges = load_benchmark("loop_edges.py", "loop_edges")
    scene = generate_house(1, HouseConfig(n_floors=(1, 1), floor_area_m2=(40.0, 50.0)))
    out = tmp_path / "survey"
    record_sequence(scene, out, SimConfig(width_px=80, height_px=60), SurveyConfig(max_steps=120, laps=2), seed=0)
    T_true = np.stack(RgbdSequence.open(out).T_world_cam)
    row = loop_edges.replay(out, T_true, {"fragment_frames": 4})
    assert row["frames"] == len(T_true)
    assert row["odometry_ate_m"] == pytest.approx(0.0, abs=1e-9)
    assert row["loops_found"] > 0 and row["edges_off_over_5cm"] == 0
    assert row["loops_ate_m"] < 0.02 and row["oracle_edges_ate_m"] < 0.02
