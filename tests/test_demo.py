"""`make demo`'s job end to end on a small run: tables, a video, a report, pictures (issue 16)."""

from __future__ import annotations

from pathlib import Path

import pytest
from aerrnav.agent.demo import DEMO_AGENTS, run_demo


@pytest.mark.slow
def test_the_demo_writes_tables_a_video_and_a_report(tmp_path: Path) -> None:
    text = run_demo(tmp_path, seed=0, n_episodes=2, videos=1)
    for agent in DEMO_AGENTS:
        assert f"{agent}\nsplit" in text
        assert len((tmp_path / "results" / agent / "episodes.jsonl").read_text().splitlines()) == 2
    assert len(list((tmp_path / "results" / "aerr" / "videos").glob("*.mp4"))) == 1
    assert not (tmp_path / "results" / "nearest_frontier" / "videos").exists()
    assert {"report.md", "report.csv", "report.json"} <= {p.name for p in (tmp_path / "report").iterdir()}
    assert len(list((tmp_path / "pictures").glob("*_topdown.png"))) == 2 * len(DEMO_AGENTS)
