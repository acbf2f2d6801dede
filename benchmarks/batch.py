"""Batch throughput (episodes per hour) serially, on 2 local workers and on Ray, and a randomized
stress run in which every requested episode must end as a row.

    .venv/bin/python benchmarks/batch.py --seed 700                 # throughput: 1 worker, 2 workers, Ray
    .venv/bin/python benchmarks/batch.py --seed 900 --stress 500    # + 500 randomized episodes, broken ones included

Throughput: generated houses of 2–3 floors, the full AERR agent at 320x240 (the agent
benchmark's camera), the same episodes five times: on one spawned single-threaded worker
process (`one_process`, what each of two workers is), on the same confined to one core
(`one_core`: the libraries' own thread pools, which no variable sizes, get one core, as each of
N workers gets on N cores), with `run_batch`'s one worker (serial,
in this process, its libraries free to use more threads), with `--workers 2` local processes,
and as Ray tasks on a local Ray instance (`--ray local`). Figures: episodes per hour of each,
the cores each run kept busy on average (CPU seconds / wall seconds), and the ratios of two
workers and Ray to the three kinds of one worker; whether the five runs'
rows are identical (they must be). Stress: `--stress N` episodes over
random houses of 1–3 floors with short step budgets, about a tenth of them broken on purpose
(a start outside the house, a NaN start, a missing scene, a corrupt scene file) run on 2
workers; figures: rows written, error rows by reason, and whether any exception escaped.
The last printed line is one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import random
import resource
import tempfile
import time
from pathlib import Path


def make_world(root: Path, seed: int, houses: int, per_house: int, floors: tuple[int, int], sim) -> list:
    """Houses saved under root/scenes and their episodes (half inter-floor where a house allows)."""
    from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.scene import save_scene
    from aerrnav.datasets.simulator import EmbeddedSim

    episodes = []
    for house_seed in range(seed, seed + houses):
        scene = generate_house(house_seed, HouseConfig(n_floors=floors))
        path = save_scene(scene, root / "scenes")
        config = EpisodeGenConfig(episodes_per_scene=per_house, inter_floor_share=0.5)
        episodes += generate_episodes(EmbeddedSim(scene, sim), config, house_seed, path.name)
    return episodes


def timed_run(episodes: list, root: Path, out: Path, config, **backend) -> tuple[float, dict]:
    from aerrnav.agent.batch import run_batch

    t0 = time.perf_counter()
    summary = run_batch(episodes, root / "scenes", out, config, show_progress=False, **backend)
    return time.perf_counter() - t0, summary


def rows_of(out: Path) -> dict[str, str]:
    from aerrnav.agent.batch import RESULTS_FILE

    return {json.loads(line)["episode_id"]: line for line in (out / RESULTS_FILE).read_text().splitlines()}


def one_worker_process(episodes: list, root: Path, config, one_core: bool = False) -> tuple[float, dict[str, str]]:
    """The scene groups on one spawned single-threaded worker process (what each of the two workers
    is), confined to one core if `one_core`: its time (s) and rows, as `run_batch` writes them."""
    from aerrnav.agent import distribute, worker_env
    from aerrnav.agent.batch import _json_line, scene_groups

    initializer = worker_env.one_core_worker if one_core else worker_env.single_threaded_worker
    t0 = time.perf_counter()
    groups = scene_groups(episodes, root / "scenes", config, False)
    outputs = [o for _, group_outputs in distribute.local_pool_outputs(groups, 1, initializer) for o in group_outputs]
    seconds = time.perf_counter() - t0
    return seconds, {o.result.episode_id: _json_line(o.result) for o in outputs}


def cpu_s() -> float:
    """CPU seconds used so far by this process and its finished child processes (Ray's are not its own)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def throughput(args: argparse.Namespace, root: Path) -> dict:
    from aerrnav.agent.config import RunConfig
    from aerrnav.datasets.simulator import SimConfig

    sim = SimConfig(width_px=320, height_px=240)
    episodes = make_world(root, args.seed, args.houses, args.episodes, (2, 3), sim)
    config = RunConfig(agent="aerr", sim=sim)
    backends: dict[str, dict] = {"one_worker": {}, "two_workers": {"workers": 2}, "ray": {"ray_address": "local"}}
    seconds: dict[str, float] = {}
    cores_used: dict[str, float] = {}
    rows: dict[str, dict[str, str]] = {}
    for name in ("one_process", "one_core", *backends):
        cpu0 = cpu_s()
        if name in backends:
            seconds[name], _ = timed_run(episodes, root, root / name, config, **backends[name])
            rows[name] = rows_of(root / name)
        else:
            seconds[name], rows[name] = one_worker_process(episodes, root, config, one_core=name == "one_core")
        cores_used[name] = (cpu_s() - cpu0) / seconds[name]
    per_hour = {name: 3600 * len(episodes) / s for name, s in seconds.items()}
    for name, s in seconds.items():
        cores = "" if name == "ray" else f", {cores_used[name]:.2f} cores busy on average"
        print(f"{name:12s} {len(episodes)} episodes in {s:7.1f} s: {per_hour[name]:7.1f} episodes/h{cores}")
    identical = all(rows[name] == rows["one_process"] for name in rows)
    ratios = {f"{name}_vs_{base}": per_hour[name] / per_hour[base]
              for name in ("two_workers", "ray") for base in ("one_worker", "one_process", "one_core")}
    print(f"two workers / one: {ratios['two_workers_vs_one_worker']:.2f}x (/ one worker process: "
          f"{ratios['two_workers_vs_one_process']:.2f}x, / one worker on one core: "
          f"{ratios['two_workers_vs_one_core']:.2f}x); Ray / one: {ratios['ray_vs_one_worker']:.2f}x "
          f"({ratios['ray_vs_one_process']:.2f}x, {ratios['ray_vs_one_core']:.2f}x); rows identical: {identical}")
    return {"episodes": len(episodes), "cpu_count": os.cpu_count(),
            **{f"{k}_episodes_per_hour": round(v, 1) for k, v in per_hour.items()},
            **{f"{k}_cores_busy": round(v, 2) for k, v in cores_used.items() if k != "ray"},
            **{k: round(v, 3) for k, v in ratios.items()}, "rows_identical": identical}


def broken(episodes: list, root: Path, rng: random.Random) -> list:
    """About a tenth of the episodes broken: starts outside the house or NaN, missing or corrupt scenes."""
    corrupt = root / "scenes" / "corrupt.ply"
    corrupt.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")  # cut short
    out = []
    for k, episode in enumerate(episodes):
        kind = rng.choice(["outside", "nan", "missing", "corrupt"]) if rng.random() < 0.1 else None
        changes = {"outside": {"start_xyz_world": (500.0, 500.0, 0.0)}, "nan": {"start_xyz_world": (math.nan, 0.0, 0.0)},
                   "missing": {"scene_id": "nowhere.ply"}, "corrupt": {"scene_id": corrupt.name}, None: {}}[kind]
        out.append(dataclasses.replace(episode, episode_id=f"stress_{k:04d}", **changes))
    return out


def stress(args: argparse.Namespace, root: Path) -> dict:
    from aerrnav.agent.batch import read_results
    from aerrnav.agent.config import RunConfig
    from aerrnav.datasets.simulator import SimConfig

    rng = random.Random(args.seed)
    sim = SimConfig(width_px=160, height_px=120, max_steps=120)
    houses = max(1, args.stress // 10)
    episodes = make_world(root / "stress", args.seed + 10_000, houses, math.ceil(args.stress / houses), (1, 3), sim)
    episodes = broken(rng.sample(episodes, min(args.stress, len(episodes))), root / "stress", rng)
    escaped = None
    t0 = time.perf_counter()
    try:
        timed_run(episodes, root / "stress", root / "stress" / "run", RunConfig(agent="aerr", sim=sim), workers=2)
    except Exception as error:  # what the acceptance forbids: it is reported, not raised
        escaped = f"{type(error).__name__}: {error}"
    results = read_results(root / "stress" / "run" / "episodes.jsonl")
    errors: dict[str, int] = {}
    for r in results:
        if r.error is not None:
            errors[r.error] = errors.get(r.error, 0) + 1
    print(f"stress: {len(episodes)} episodes requested, {len(results)} rows in {time.perf_counter() - t0:.0f} s; "
          f"error rows {errors}; exception escaped: {escaped}")
    return {"stress_requested": len(episodes), "stress_rows": len(results),
            "stress_unique_rows": len({r.episode_id for r in results}), "stress_errors": errors,
            "stress_exception": escaped}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=700, help="First house seed.")
    parser.add_argument("--houses", type=int, default=6, help="Houses of the throughput runs.")
    parser.add_argument("--episodes", type=int, default=4, help="Episodes per house of the throughput runs.")
    parser.add_argument("--stress", type=int, default=0, help="Episodes of the randomized stress run (0: none).")
    parser.add_argument("--skip-throughput", action="store_true", help="Only the stress run.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.CRITICAL)  # the stress run's broken episodes log errors by design
    figures: dict = {"seed": args.seed}
    with tempfile.TemporaryDirectory(prefix="aerr_bench_batch_") as tmp:
        if not args.skip_throughput:
            figures |= throughput(args, Path(tmp))
        if args.stress:
            figures |= stress(args, Path(tmp))
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
