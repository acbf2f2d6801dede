"""benchmarks/agent.py's pieces (not a run): `--overrides` parsing and its config reaching the agent."""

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
