"""The AERR agent's step pipeline: errors counted or raised, budget, determinism, records, presets."""

from __future__ import annotations

import json

import pytest
from aerrnav.agent.aerr import AerrAgent, detector_seed
from aerrnav.agent.aerr_config import PRESETS
from aerrnav.agent.factory import make_aerr_agent
from aerrnav.agent.modes import Act, Mode
from aerrnav.agent.records import read_records, write_records
from aerrnav.datasets.env import Action

from tests.agent_support import context, small_world, warmed_agent


@pytest.fixture(scope="module")
def world():
    return small_world()


class _Boom:
    def enter(self, ctx) -> None: ...

    def give_up(self, ctx) -> None: ...

    def step(self, ctx) -> Act:
        raise ValueError("reasoner answered garbage")


def test_a_failing_step_is_logged_counted_and_safe(world) -> None:
    scene, sim, episode = world
    agent = make_aerr_agent(scene, "aerr")
    assert isinstance(agent, AerrAgent) and not agent.config.strict
    agent.reset(episode)
    obs = sim.reset(episode)
    agent.parts.modes[Mode.SPIN] = _Boom()
    assert agent.act(obs) is Action.TURN_LEFT
    assert agent.errors == 1 and "garbage" in agent.records[-1].error and "Traceback" in agent.records[-1].error
    assert "error" in agent.records[-1].events


def test_a_strict_agent_raises(world) -> None:
    agent, obs = warmed_agent(world)
    agent.parts.modes[agent.mode] = _Boom()
    with pytest.raises(ValueError, match="garbage"):
        agent.act(obs)


def test_budget_is_respected(world) -> None:
    scene, sim, episode = world
    agent = make_aerr_agent(scene, "aerr", strict=True)
    agent.config = agent.config.model_copy(update={"K_max": 5})
    agent.reset(episode)
    obs = sim.reset(episode)
    actions = []
    for _ in range(5):
        actions.append(agent.act(obs))
        obs = sim.step(actions[-1]) if actions[-1] is not Action.STOP else obs
    assert actions[-1] is Action.STOP and Action.STOP not in actions[:-1]


def test_the_noise_seed_of_an_episode_is_the_same_in_every_process() -> None:
    assert detector_seed("house_00200_000") == 0x627FAEB4  # crc32: no per-process hash salt


def test_same_seed_same_trajectory(world) -> None:
    runs = []
    for _ in range(2):
        agent, obs = warmed_agent(world)
        actions = []
        for _ in range(30):
            action = agent.act(obs)
            actions.append(action)
            obs = world[1].step(action)
        runs.append(actions)
    assert runs[0] == runs[1]
    assert all(r.compute_ms > 0 for r in agent.records)


def test_step_records_round_trip_as_jsonl(world, tmp_path) -> None:
    agent, _obs = warmed_agent(world, steps=14)
    path = tmp_path / "records.jsonl"
    write_records(agent.records, path)
    lines = path.read_text().splitlines()
    assert len(lines) == len(agent.records) and all(json.loads(line)["mode"] for line in lines)
    back = read_records(path)
    assert [r.action for r in back] == [r.action for r in agent.records]
    assert any(r.transitions for r in back) and any(r.J_terms for r in back)


def test_the_agent_reads_like_the_paper(world) -> None:
    """A fresh agent maps, perceives and dispatches: the floor is found and SPIN turns."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    assert ctx.layers is not None and ctx.floor_id == agent.floor_id
    assert all(r.action == Action.TURN_LEFT.name for r in agent.records)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_runs_strict(world, preset: str) -> None:
    agent, _obs = warmed_agent(world, preset, steps=20)
    assert agent.errors == 0 and len(agent.records) >= 20


def test_a_run_config_lays_aerr_overrides_over_the_preset(world) -> None:
    from aerrnav.agent.config import ConfigError, RunConfig, load_config
    from aerrnav.agent.factory import preset_config

    run = load_config(RunConfig, None, agent="exp", aerr={"strict": True, "explore": {"floor_budget_steps": 0}})
    config = preset_config(run.agent, run.aerr)
    assert config.strict and config.explore.floor_budget_steps == 0 and not config.use_reminiscing
    agent = make_aerr_agent(world[0], run.agent, overrides=run.aerr)
    assert agent.config == config
    with pytest.raises(ConfigError, match="floor_budget_stepz"):
        load_config(RunConfig, None, agent="aerr", aerr={"explore": {"floor_budget_stepz": 0}})
