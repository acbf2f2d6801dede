"""The evaluation loop (habitat-lab's Benchmark role): reset -> act/step until over -> metrics."""

from __future__ import annotations

import logging
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from aerrnav.datasets.env import Action, Observation
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.floor_levels import with_floor_relation
from aerrnav.datasets.goal_distance import GoalDistance
from aerrnav.datasets.metrics import EpisodeResult, floors_visited, path_length_m, soft_spl, spl, success
from aerrnav.datasets.navgraph import NavGraph
from aerrnav.datasets.scene import Scene
from aerrnav.datasets.simulator import SimConfig, SimState

log = logging.getLogger(__name__)


class Agent(Protocol):
    """An agent; one that sets `needs_images = False` (reads poses only) gets blank images."""

    name: str

    def reset(self, episode: Episode) -> None: ...

    def act(self, observation: Observation) -> Action: ...


class EvaluatedEnv(Protocol):
    """The `Env` protocol plus the ground truth the loop's metrics read (`EmbeddedSim`, `HabitatEnv`)."""

    scene: Scene
    navgraph: NavGraph
    config: SimConfig
    state: SimState | None
    render_images: bool

    def reset(self, episode: Episode) -> Observation: ...

    def step(self, action: Action) -> Observation: ...

    @property
    def episode_over(self) -> bool: ...


@dataclass
class EpisodeRun:
    """What one episode produced: its metrics, the true trajectory and the actions taken."""

    result: EpisodeResult
    trajectory_xyz: np.ndarray
    actions: list[int]
    agent_seconds: float


def _steps(sim: EvaluatedEnv, agent: Agent, episode: Episode, goal: GoalDistance,
           on_step: Callable[[int, Observation, Action], None] | None) -> tuple[float, list[int], str | None, float]:
    """Reset, then act and step until the episode is over: the start distance (m), the actions, the
    failure so far ("agent_error" or None) and the agent's compute time (s)."""
    observation = sim.reset(episode)
    start_distance = goal.at(np.array(observation.extras["true_pose"].xyz_world))
    agent.reset(episode)
    actions: list[int] = []
    failure: str | None = None
    agent_seconds = 0.0
    while not sim.episode_over:
        t0 = time.perf_counter()
        try:
            action = agent.act(observation)
        except Exception:
            log.error("episode %s: agent raised at step %d:\n%s", episode.episode_id, len(actions), traceback.format_exc())
            failure = "agent_error"
            action = Action.STOP
        agent_seconds += time.perf_counter() - t0
        actions.append(int(action))
        observation = sim.step(action)
        if on_step is not None:
            on_step(len(actions), observation, action)
    return start_distance, actions, failure, agent_seconds


def run_episode(sim: EvaluatedEnv, agent: Agent, episode: Episode, success_distance_m: float,
                on_step: Callable[[int, Observation, Action], None] | None = None) -> EpisodeRun:
    """Run one episode to its end; an agent exception ends it with failure "agent_error".

    An episode without a floor relation (an official HM3D/MP3D file) gets it from the scene's
    floors (`floor_levels.with_floor_relation`), so its row counts as inter- or intra-floor.
    """
    episode = with_floor_relation(episode, sim.scene, sim.navgraph, sim.config.start_snap_m)
    goal = GoalDistance(sim.navgraph, episode)
    sim.render_images = getattr(agent, "needs_images", True)  # the oracle reads poses only
    try:
        start_distance, actions, failure, agent_seconds = _steps(sim, agent, episode, goal, on_step)
    finally:
        sim.render_images = True
    state = sim.state
    assert state is not None
    trajectory = np.array(state.trajectory_xyz)
    end_distance = goal.at(trajectory[-1])
    shortest = episode.geodesic_distance_m if math.isfinite(episode.geodesic_distance_m) else start_distance
    travelled = path_length_m(trajectory)
    ok = success(state.stop_called, end_distance, success_distance_m)
    if failure is None and not ok:
        failure = "stopped_away_from_goal" if state.stop_called else "step_budget_exhausted"
    scene = sim.scene
    result = EpisodeResult(
        episode_id=episode.episode_id, scene_id=episode.scene_id, object_category=episode.object_category,
        success=ok, spl=spl(ok, shortest, travelled),
        soft_spl=soft_spl(start_distance, end_distance, shortest, travelled),
        distance_to_goal_m=end_distance, path_length_m=travelled, steps=state.steps,
        floors_visited=floors_visited([scene.floor_of_height(float(z)) for z in trajectory[:, 2]]),
        inter_floor=episode.inter_floor, geodesic_distance_m=shortest, success_distance_m=success_distance_m,
        stop_called=state.stop_called, failure=failure,
    )  # fmt: skip
    return EpisodeRun(result, trajectory, actions, agent_seconds)
