"""The oracle on a generated 2-floor house: exact plans to the goal, determinism, the fallback."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from aerrnav.agent.evaluation import run_episode
from aerrnav.agent.oracle import OracleAgent
from aerrnav.datasets.action_search import heading_after
from aerrnav.datasets.env import Action
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

SEED = 4
SUCCESS_M = 0.1


@pytest.fixture(scope="module")
def world() -> tuple[EmbeddedSim, Episode]:
    """A 2-floor house and an inter-floor episode in it (25 m across the stairs)."""
    scene = generate_house(SEED, HouseConfig(n_floors=(2, 2)))
    sim = EmbeddedSim(scene, SimConfig(width_px=32, height_px=24))
    episodes = generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=1, inter_floor_share=1.0), SEED, "house.ply")
    assert episodes and episodes[0].inter_floor
    return sim, episodes[0]


def _oracle(sim: EmbeddedSim, **options) -> OracleAgent:
    return OracleAgent(sim.navgraph, sim.config.body, SUCCESS_M, **options)


def _start_plan(sim: EmbeddedSim, episode: Episode, agent: OracleAgent) -> tuple[list[Action], list]:
    pose = sim.reset(episode).extras["true_pose"]
    agent.reset(episode)
    return agent.plan(np.array(pose.xyz_world), pose.yaw_rad)


def _executes_exactly(sim: EmbeddedSim, episode: Episode, actions: list[Action], points: list) -> bool:
    """The simulator, given the plan, passes every expected pose point and ends at STOP."""
    observation = sim.reset(episode)
    for action, point in zip(actions, points, strict=True):
        if observation.extras["true_pose"].xyz_world != point:
            return False
        observation = sim.step(action)
    return sim.episode_over and actions[-1] == Action.STOP


@pytest.mark.parametrize("strategy", ["segments", "full"])
def test_oracle_reaches_the_goal_across_floors_with_an_exact_plan(world, strategy: str) -> None:
    sim, episode = world
    agent = _oracle(sim, strategy=strategy)
    actions, points = _start_plan(sim, episode, agent)
    assert actions and _executes_exactly(sim, episode, actions, points)

    agent = _oracle(sim, strategy=strategy)
    run = run_episode(sim, agent, episode, SUCCESS_M)
    assert run.result.success and run.result.floors_visited >= 2
    assert run.result.spl > 0.9
    # One search, at the first step: the plan was executed to its STOP without a replan.
    assert agent.stats.searches == 1 and agent.stats.fallbacks == 0
    assert run.actions == [int(a) for a in actions]


def test_segments_plan_is_deterministic(world) -> None:
    sim, episode = world
    first = _start_plan(sim, episode, _oracle(sim))
    second = _start_plan(sim, episode, _oracle(sim))
    assert first == second


def test_a_leg_out_of_budget_hands_the_rest_to_the_full_search(world) -> None:
    sim, episode = world
    # No leg fits in one expansion: the first one fails and the full search plans it all.
    agent = _oracle(sim, segment_max_expansions=1)
    actions, points = _start_plan(sim, episode, agent)
    assert agent.stats.fallbacks == 1
    assert (actions, points) == _start_plan(sim, episode, _oracle(sim, strategy="full"))


def test_a_fallback_midway_keeps_the_legs_so_far_and_stays_exact(world, monkeypatch) -> None:
    sim, episode = world
    agent = _oracle(sim)
    calls = {"n": 0}
    leg = agent._leg

    def third_leg_fails(*args):
        calls["n"] += 1
        return None if calls["n"] == 3 else leg(*args)

    monkeypatch.setattr(agent, "_leg", third_leg_fails)
    actions, points = _start_plan(sim, episode, agent)
    assert agent.stats.fallbacks == 1 and calls["n"] == 3
    assert _executes_exactly(sim, episode, actions, points)
    run = run_episode(sim, agent, episode, SUCCESS_M)
    assert run.result.success and agent.stats.searches == 1


def test_no_path_on_the_graph_stops_at_once(world) -> None:
    sim, episode = world
    agent = _oracle(sim)
    run = run_episode(sim, agent, dataclasses.replace(episode, goals=()), SUCCESS_M)
    assert run.actions == [int(Action.STOP)] and agent.stats.fallbacks == 0


def test_heading_after_turns_as_the_simulator(world) -> None:
    sim, episode = world
    rng = np.random.default_rng(0)
    turns = [Action(int(a)) for a in rng.choice([int(Action.TURN_LEFT), int(Action.TURN_RIGHT)], 40)]
    observation = sim.reset(episode)
    yaw = observation.extras["true_pose"].yaw_rad
    for action in turns:
        observation = sim.step(action)
        yaw = heading_after(yaw, [action], sim.config.body)
        assert observation.extras["true_pose"].yaw_rad == yaw


def test_unknown_strategy_is_refused(world) -> None:
    sim, _ = world
    with pytest.raises(ValueError, match="strategy"):
        _oracle(sim, strategy="corridor")


def test_the_bounded_goal_field_is_the_whole_field_within_its_bound(world) -> None:
    from aerrnav.datasets.goal_distance import GoalDistance

    sim, episode = world
    whole, bounded = GoalDistance(sim.navgraph, episode), GoalDistance(sim.navgraph, episode, limit_m=8.0)
    within = whole.field_m <= 8.0
    assert within.any() and (~within & np.isfinite(whole.field_m)).any()
    assert np.array_equal(bounded.field_m[within], whole.field_m[within])
    assert np.array_equal(bounded.predecessors[within], whole.predecessors[within])
    assert np.isinf(bounded.field_m[~within]).all()


def test_a_start_beyond_the_bounded_field_gets_the_whole_field(world) -> None:
    sim, episode = world
    agent = _oracle(sim)
    # The episode says its start is 2 m from the goal: the field is computed to 4 m only.
    run = run_episode(sim, agent, dataclasses.replace(episode, geodesic_distance_m=2.0), SUCCESS_M)
    assert run.result.success and agent.stats.whole_fields == 1 and agent.stats.searches == 1
    assert agent.goal is not None and np.isinf(agent.goal.limit_m)


class _Watching:
    """The oracle, wrapped: it asks for images and notes whether it got rendered ones."""

    needs_images = True

    def __init__(self, oracle: OracleAgent) -> None:
        self.oracle, self.name, self.rendered = oracle, oracle.name, []

    def reset(self, episode: Episode) -> None:
        self.oracle.reset(episode)

    def act(self, observation):
        self.rendered.append(bool(observation.rgb.any()))
        return self.oracle.act(observation)


def test_the_oracle_runs_without_rendering_and_takes_the_same_actions(world) -> None:
    sim, episode = world
    blind = run_episode(sim, _oracle(sim), episode, SUCCESS_M)
    watching = _Watching(_oracle(sim))
    seeing = run_episode(sim, watching, episode, SUCCESS_M)
    assert blind.actions == seeing.actions and blind.result.success
    assert any(watching.rendered) and sim.render_images  # rendering is back on after the episode
    observation = sim.reset(episode)
    assert observation.rgb.any()
