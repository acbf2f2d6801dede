"""benchmarks/agent.py's pieces (not a run): `--overrides` parsing and its config reaching the agent; failure causes."""

from __future__ import annotations

import argparse

import pytest

from tests.bench_support import load_benchmark


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("agent.py", "bench_agent")


def test_overrides_are_a_yaml_or_json_mapping(bench) -> None:
    assert bench.parse_overrides("{motion: {contact_max_detour_m: 2.5}}") == {"motion": {"contact_max_detour_m": 2.5}}
    assert bench.parse_overrides('{"climb": {"walk_to_foot": false}}') == {"climb": {"walk_to_foot": False}}
    for bad in ("[1, 2]", "just text", "{unclosed: [", "3"):
        with pytest.raises(argparse.ArgumentTypeError):
            bench.parse_overrides(bad)


def test_overrides_reach_every_preset_and_a_wrong_field_is_named(bench) -> None:
    from aerrnav.agent.config import ConfigError
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.houses import HouseConfig, generate_house

    scene = generate_house(1, HouseConfig(n_floors=(2, 2)))
    overrides = bench.parse_overrides("{motion: {contact_max_detour_m: 2.5}, climb: {walk_to_foot: false}}")
    for preset in ("aerr", "greedy_value"):
        agent = make_aerr_agent(scene, preset, False, 0, overrides=overrides)
        assert agent.config.motion.contact_max_detour_m == 2.5 and not agent.config.climb.walk_to_foot
    with pytest.raises(ConfigError, match="no_such_field"):
        make_aerr_agent(scene, "aerr", False, 0, overrides={"motion": {"no_such_field": 1}})
    parser = argparse.ArgumentParser()
    with pytest.raises(SystemExit):  # before any worker starts: the parser's one-line error
        bench.check_overrides(parser, {"motion": {"no_such_field": 1}}, ["aerr", "greedy_value"])
    bench.check_overrides(parser, overrides, ["aerr", "greedy_value"])


def _row(**kw) -> dict:
    base = {"success": False, "steps": 40, "inter_floor": False, "floors_reached": [0], "stop_called": True,
            "final_mode": "done", "modes": {"spin": 12, "explore": 27, "done": 1}, "done_by": ""}
    return base | kw


def test_a_stop_at_a_false_target_is_told_from_giving_up(bench) -> None:
    """NAVIGATE can confirm and reach a target within one step: no step is recorded in NAVIGATE, but
    the transition into DONE says it was a STOP at a target."""
    assert bench.failure_cause(_row(done_by="reached")) == "stopped at a target outside the success radius (or a false one)"
    assert bench.failure_cause(_row(done_by="exhausted")) == "gave up: nothing left to explore"
    assert bench.failure_cause(_row(success=True)) == "success"


def test_episode_facts_name_the_event_that_ended_the_episode(bench) -> None:
    from types import SimpleNamespace

    from aerrnav.agent.records import StepRecord

    records = [StepRecord(0, "spin", [], "TURN_LEFT", 0),
               StepRecord(1, "done", ["target_confirmed", "reached"], "STOP", 0,
                          transitions=["inspect -> navigate (target_confirmed)", "navigate -> done (reached)"])]
    agent = SimpleNamespace(records=records, errors=0, mode=SimpleNamespace(value="done"))
    facts = bench.episode_facts(agent)
    assert facts["done_by"] == "reached" and facts["modes"] == {"spin": 1, "done": 1} and facts["floors_reached"] == [0]
