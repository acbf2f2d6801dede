"""benchmarks/hm3d_layout.py end to end on a small 2-floor house: export, official file, both paths."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from aerrnav.datasets.houses import HouseConfig

from tests.bench_support import load_benchmark


def _bench():
    return load_benchmark("hm3d_layout.py", "bench_hm3d_layout")


@pytest.mark.slow
def test_both_paths_on_a_small_house(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = _bench()
    house = HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0))
    figures, checks, rows = bench.run_benchmark(tmp_path, 3, 1, 2, 0.5, 160, 120, house)
    assert (tmp_path / "data/scene_datasets/hm3d/val/00000-house_00003/house_00003.semantic.glb").is_file()
    assert Path(figures["split_file"]).name == "val.json.gz"
    assert [c["floor_relation_mismatches"] for c in checks] == [[]] and figures["world_checks_ok"]
    assert sorted((r["path"], r["inter_floor"]) for r in rows) == [
        ("generated", False), ("generated", True), ("hm3d", False), ("hm3d", True)]  # fmt: skip
    for path in ("generated", "hm3d"):
        s = figures[path]
        assert (s["episodes"], s["inter_floor_episodes"], s["intra_floor_episodes"], s["unknown_floor_episodes"]) == (
            2, 1, 1, 0)  # fmt: skip
    assert figures["floor_relation_agreement"] == 1.0
    assert figures["sr_diff_points"] == pytest.approx(100.0 * (figures["hm3d"]["sr"] - figures["generated"]["sr"]))
    bench.report(figures, checks)
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"generated", "hm3d", "sr_diff_points", "sr_ratio", "within_10_points"} <= set(last)
