"""benchmarks/perception.py's pieces (not a run): the sweep's noise blocks, scales, table and plot."""

from __future__ import annotations

from pathlib import Path

import pytest
from aerrnav.agent.config import PerceptionBackendConfig
from aerrnav.agent.perception_noise import REALISTIC, PerceptionNoise

from tests.bench_support import load_benchmark


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("perception.py", "bench_perception")


def test_the_baselines_are_both_benchmark_presets(bench) -> None:
    from aerrnav.agent.aerr_config import PRESETS

    assert bench.BASELINES == ("nearest_frontier", "greedy_value") and all(b in PRESETS for b in bench.BASELINES)


def test_sweep_settings_and_their_noise_blocks(bench) -> None:
    assert bench.sweep_setting(0.5) == "realistic@0.5" and bench.sweep_setting(1.0) == "realistic@1"
    assert bench.noise_block(bench.sweep_setting(0)) == {} == bench.noise_block("perfect")
    full = PerceptionNoise.model_validate(bench.noise_block(bench.sweep_setting(1)))
    assert all(getattr(full, c) == getattr(REALISTIC, c) for c in bench.COMPONENTS)
    half = PerceptionBackendConfig.model_validate({"noise": bench.noise_block("realistic@0.5")}).noise.resolved()
    assert half.detector is not None and REALISTIC.detector is not None
    assert half.detector.miss_probability == pytest.approx(0.5 * REALISTIC.detector.miss_probability)
    assert bench.noise_block("realistic") == {"preset": "realistic"}  # the preset's own setting is unchanged


def test_parse_scales(bench) -> None:
    assert bench.parse_scales("0,0.5,1,1.5") == [0.0, 0.5, 1.0, 1.5]
    for bad in ("", "0,-1", "1,1"):
        with pytest.raises(ValueError):
            bench.parse_scales(bad)


def _figures(bench):
    runs = {"aerr/realistic@0": {"sr": 1.0, "spl": 0.6, "inter_floor_sr": 1.0, "episodes": 2},
            "aerr/realistic@1": {"sr": 0.5, "spl": 0.3, "inter_floor_sr": None, "episodes": 2},
            "greedy_value/realistic@0": {"sr": 0.5, "spl": 0.2, "inter_floor_sr": 0.0, "episodes": 2}}
    return bench.sweep_figures(runs, ["aerr", "greedy_value"], [0.0, 1.0])


def test_sweep_table(bench) -> None:
    figures = _figures(bench)
    assert figures["greedy_value"][1] == {"scale": 1.0, "sr": None, "spl": None, "inter_floor_sr": None,
                                          "episodes": None}  # not run
    table = bench.sweep_table(figures).splitlines()
    assert table[0] == "| realistic × | aerr SR | aerr inter-floor SR | greedy_value SR | greedy_value inter-floor SR |"
    assert table[2] == "| 0 | 1.000 | 1.000 | 0.500 | 0.000 |"
    assert table[3] == "| 1 | 0.500 | — | — | — |"


def test_write_sweep(bench, tmp_path: Path) -> None:
    files = bench.write_sweep(_figures(bench), tmp_path, 600, "smoke")
    assert Path(files["table"]).read_text().startswith("smoke\n\n| realistic ×")
    assert Path(files["plot"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
