"""Time per episode of the oracle on 3-floor houses: the old full search against the segmented one.

    .venv/bin/python benchmarks/oracle.py --seed 0 --houses 4 --episodes-per-house 4

Generated houses of `--floors` floors (3 by default), episodes of which about half are
inter-floor. Each episode is run by three oracles, one after another (the order turns from
episode to episode), on the same simulator:

    old    the oracle of commit 685a2d6: one weighted A* to the goal (strategy="full") with the
           array-based `NavGraph.locate` of that commit, put back for this run (its A* is
           today's `plan_actions`: that of 685a2d6, but plans unwind along the poses they were
           generated at, headings wrapped as the simulator wraps them, and execute exactly)
    full   strategy="full" on today's primitives (the scalar `locate`, which finds the same nodes)
    fast   strategy="segments", the default (agent/oracle.py): legs along the geodesic field,
           which it computes out to the start's distance plus 2 m only

An episode's time is the oracle's own compute, `reset` (the goal's distance field) and every
`act` (the searches), in CPU seconds of the thread that runs them (`*_s_per_episode`, of which
`*_reset_s_per_episode`; other jobs sharing the cores change CPU time least) and on the wall
clock (`*_oracle_wall_s_per_episode`). `*_wall_s_per_episode` is the whole episode on the wall
clock, the simulator's steps included: the old run renders every step at `--width` × `--height`
(as 685a2d6 did), full and fast do not (the oracle sets `needs_images = False`, so the simulator
hands it blank images); `episode_speedup` is old over fast on the whole episode. `speedup` is
old over fast per episode on the mean, `search_speedup` the same without `reset`. The old and
full oracles must take the same actions; the benchmark checks it. Other jobs may share the
cores: compare the runs of one invocation only. The last printed line is one JSON object with
the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import statistics
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

RUNS = ("old", "full", "fast")


class TimedAgent:
    """An agent whose `reset` and `act` calls are timed, summed over the episode: `cpu_s` in CPU
    time of the calling thread (the oracle computes on it alone; other jobs on the cores, and the
    renderer's worker threads spinning on after a step, change it least), `seconds` on the wall
    clock."""

    def __init__(self, agent, needs_images: bool) -> None:
        self.agent = agent
        self.name = agent.name
        self.needs_images = needs_images
        self.cpu_s = 0.0
        self.reset_cpu_s = 0.0
        self.seconds = 0.0

    def _timed(self, call, *args):
        t0, c0 = time.perf_counter(), time.thread_time()
        out = call(*args)
        self.cpu_s += time.thread_time() - c0
        self.seconds += time.perf_counter() - t0
        return out

    def reset(self, episode) -> None:
        before = self.cpu_s
        self._timed(self.agent.reset, episode)
        self.reset_cpu_s += self.cpu_s - before

    def act(self, observation):
        return self._timed(self.agent.act, observation)


def _former_locate(self, xyz, tolerance_m=None) -> int:
    """`NavGraph.locate` as of commit 685a2d6 (the column through `column_of`'s array path)."""
    tolerance = self.body.max_climb_m + 0.05 if tolerance_m is None else tolerance_m
    i, j, inside = self.column_of(np.asarray(xyz, float)[:2])
    if not inside[0]:
        return -1
    nodes = self.node_of[:, i[0], j[0]]
    dz = np.abs(self.heights[:, i[0], j[0]] - float(xyz[2]))
    dz = np.where(nodes >= 0, dz, np.inf)
    level = int(np.argmin(dz))
    return int(nodes[level]) if dz[level] <= tolerance else -1


def _former_locate_many(self, xyz, tolerance_m=None):
    """The goal's view points as commit 685a2d6 located them: one `locate` each."""
    return np.array([_former_locate(self, p, tolerance_m) for p in np.asarray(xyz, float).reshape(-1, 3)], np.int64)


@contextmanager
def former_locate() -> Iterator[None]:
    """Inside: `NavGraph.locate` and `locate_many` are those of commit 685a2d6 (for everyone)."""
    from aerrnav.datasets.navgraph import NavGraph

    saved = NavGraph.locate, NavGraph.locate_many
    setattr(NavGraph, "locate", _former_locate)  # noqa: B010  (a method swapped for one run)
    setattr(NavGraph, "locate_many", _former_locate_many)  # noqa: B010
    try:
        yield
    finally:
        setattr(NavGraph, "locate", saved[0])  # noqa: B010
        setattr(NavGraph, "locate_many", saved[1])  # noqa: B010


def run_one(run: str, sim, episode, success_distance_m: float) -> dict:
    """One episode by one of `RUNS`: its result row (times, SPL, searches, actions)."""
    from aerrnav.agent.evaluation import run_episode
    from aerrnav.agent.oracle import OracleAgent

    oracle = OracleAgent(sim.navgraph, sim.config.body, success_distance_m,
                         strategy="segments" if run == "fast" else "full")
    agent = TimedAgent(oracle, needs_images=run == "old" or oracle.needs_images)  # 685a2d6 rendered every step
    t0 = time.perf_counter()
    if run == "old":
        with former_locate():
            episode_run = run_episode(sim, agent, episode, success_distance_m)
    else:
        episode_run = run_episode(sim, agent, episode, success_distance_m)
    wall = time.perf_counter() - t0
    return {"run": run, "result": episode_run.result, "oracle_s": agent.cpu_s, "reset_s": agent.reset_cpu_s,
            "oracle_wall_s": agent.seconds, "wall_s": wall, "searches": oracle.stats.searches, "fallbacks": oracle.stats.fallbacks,
            "whole_fields": oracle.stats.whole_fields, "actions": episode_run.actions}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="Seed of the first house.")
    parser.add_argument("--houses", type=int, default=4, help="Houses (seeds seed, seed + 1, ...).")
    parser.add_argument("--episodes-per-house", type=int, default=4, help="Episodes drawn per house.")
    parser.add_argument("--floors", type=int, default=3, help="Floors of every house.")
    parser.add_argument("--width", type=int, default=640, help="Image width (px) the old run renders at.")
    parser.add_argument("--height", type=int, default=480, help="Image height (px).")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")

    from aerrnav.agent.config import RunConfig
    from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.metrics import summarize
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    success_distance_m = RunConfig().success_distance_m
    rows: dict[str, list[dict]] = {run: [] for run in RUNS}
    same_actions = True
    for k in range(args.houses):
        scene = generate_house(args.seed + k, HouseConfig(n_floors=(args.floors, args.floors)))
        sim = EmbeddedSim(scene, SimConfig(width_px=args.width, height_px=args.height))
        episodes = generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=args.episodes_per_house),
                                     args.seed + k, f"{scene.name}.ply")
        for n, episode in enumerate(episodes):
            # The three runs of an episode follow each other (a load change hits all of them), in
            # an order that turns from one episode to the next (no run is always first).
            order = RUNS[n % len(RUNS):] + RUNS[:n % len(RUNS)]
            done = {run: run_one(run, sim, episode, success_distance_m) for run in order}
            by_run = {run: done[run] for run in RUNS}
            same_actions &= by_run["old"]["actions"] == by_run["full"]["actions"]
            for run, row in by_run.items():
                rows[run].append(row)
            r = by_run["fast"]["result"]
            print(f"{episode.episode_id} {r.geodesic_distance_m:5.1f} m {'inter' if episode.inter_floor else 'intra'}: "
                  + "  ".join(f"{run} {row['oracle_s']:.3f} CPU s (episode {row['wall_s']:.2f} s) SPL {row['result'].spl:.3f} "
                              f"{row['result'].steps} steps {row['searches']} searches"
                              + (f" {row['fallbacks']} fallbacks" if row["fallbacks"] else "")
                              + (" whole field" if row["whole_fields"] else "")
                              for run, row in by_run.items()), flush=True)

    figures: dict[str, object] = {"episodes": len(rows["fast"]), "floors": args.floors,
                                  "inter_floor_episodes": sum(bool(r["result"].inter_floor) for r in rows["fast"])}
    for run in RUNS:
        summary = summarize([r["result"] for r in rows[run]])
        figures[f"{run}_s_per_episode"] = statistics.fmean(r["oracle_s"] for r in rows[run])
        figures[f"{run}_s_max"] = max(r["oracle_s"] for r in rows[run])
        figures[f"{run}_reset_s_per_episode"] = statistics.fmean(r["reset_s"] for r in rows[run])
        figures[f"{run}_oracle_wall_s_per_episode"] = statistics.fmean(r["oracle_wall_s"] for r in rows[run])
        figures[f"{run}_wall_s_per_episode"] = statistics.fmean(r["wall_s"] for r in rows[run])
        figures[f"{run}_sr"] = summary["sr"]
        figures[f"{run}_spl"] = summary["spl"]
    figures["speedup"] = figures["old_s_per_episode"] / figures["fast_s_per_episode"]  # type: ignore[operator]
    figures["speedup_vs_full"] = figures["full_s_per_episode"] / figures["fast_s_per_episode"]  # type: ignore[operator]
    figures["speedup_wall"] = figures["old_oracle_wall_s_per_episode"] / figures["fast_oracle_wall_s_per_episode"]  # type: ignore[operator]
    figures["episode_speedup"] = figures["old_wall_s_per_episode"] / figures["fast_wall_s_per_episode"]  # type: ignore[operator]
    figures["search_speedup"] = ((figures["old_s_per_episode"] - figures["old_reset_s_per_episode"])  # type: ignore[operator]
                                 / (figures["fast_s_per_episode"] - figures["fast_reset_s_per_episode"]))  # type: ignore[operator]
    figures["speedup_median"] = statistics.median(o["oracle_s"] / f["oracle_s"] for o, f in zip(rows["old"], rows["fast"], strict=True))
    figures["fast_fallbacks"] = sum(r["fallbacks"] for r in rows["fast"])
    figures["fast_whole_fields"] = sum(r["whole_fields"] for r in rows["fast"])
    figures["replans"] = {run: sum(r["searches"] - 1 for r in rows[run]) for run in RUNS}
    figures["old_full_same_actions"] = same_actions
    figures["success_distance_m"] = success_distance_m
    figures["image_px"] = [args.width, args.height]
    for run in RUNS:
        print(f"{run:5s}: {figures[f'{run}_s_per_episode']:.3f} CPU s per episode (max {figures[f'{run}_s_max']:.3f} s, "
              f"reset {figures[f'{run}_reset_s_per_episode']:.3f} s; "
              f"wall clock {figures[f'{run}_oracle_wall_s_per_episode']:.3f} s), whole episode "
              f"{figures[f'{run}_wall_s_per_episode']:.2f} s, SR {figures[f'{run}_sr']:.3f}, SPL {figures[f'{run}_spl']:.3f}")
    print(f"speed-up: {figures['speedup']:.1f}x against the old oracle (median per episode "
          f"{figures['speedup_median']:.1f}x; wall clock {figures['speedup_wall']:.1f}x), "
          f"{figures['speedup_vs_full']:.1f}x against the full search today; searches alone "
          f"{figures['search_speedup']:.1f}x; whole episodes {figures['episode_speedup']:.1f}x; "
          f"fast fallbacks {figures['fast_fallbacks']}, whole fields {figures['fast_whole_fields']}; replans "
          f"{figures['replans']}; old and full take the same actions: {same_actions}")
    print(json.dumps({k: round(v, 4) if isinstance(v, float) and math.isfinite(v) else v for k, v in figures.items()}))


if __name__ == "__main__":
    main()
