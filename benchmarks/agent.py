"""Benchmark of the AERR agent against a nearest-frontier and a greedy-value (VLFM-like) baseline.

    .venv/bin/python benchmarks/agent.py --split dev     # houses 200–208, 12 episodes each: trace and debug here
    .venv/bin/python benchmarks/agent.py --split test    # houses 3000–3014, 8 episodes each: run only to report

The splits (`SPLITS`) fix the first house seed, the number of houses and the episodes per
house; `--seed`, `--houses` and `--episodes` override them (the figures then say "custom").
The rule, in docs/BENCHMARKS.md: the agent is traced and debugged on the dev split only; the
test split is run to report, and its figures are the ones quoted.

Generated houses of 2–3 floors, episodes with the requested inter-floor share (the share
is kept across houses: a house whose goal categories are on every floor can have none),
embedded backends. Runs: the full agent with a perfect detector, the full agent with the
noisy detector, and the two baselines, all on the same episodes. Per-episode results go to
`--out` as JSONL while the run goes on, house by house; `--summarize <jsonl>` reports on
the houses every run finished (a run cut short); `--overrides YAML` lays a partial agent config
over every run's preset (a switch tried on the dev split; the JSON line records it). Once the runs are done, the first house's
first `--timing-episodes` episodes are run again in this process alone, full agent and
greedy-value baseline: `agent_step_ms` is the full agent's median compute per step there
(the runs' own median, measured while the workers share the cores, is
`agent_step_ms_under_load`). The last printed line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import statistics
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from aerrnav.agent.worker_env import single_threaded_worker  # light: no numerical library

SPLITS = {  # split -> (first house seed, houses, episodes per house)
    "dev": (200, 9, 12),
    "test": (3000, 15, 8),
}

RUNS = {  # run name -> (preset, noisy detector); the default runs
    "aerr": ("aerr", False),
    "aerr_noisy": ("aerr", True),
    "nearest_frontier": ("nearest_frontier", False),
    "greedy_value": ("greedy_value", False),
}
ABLATIONS = {name: (name, False) for name in ("exp", "exp_rec", "exp_rem", "semantic_only", "uncertainty_only",
                                               "fixed_no_mllm", "fixed_mllm", "dynamic_no_mllm")}
ALL_RUNS = RUNS | ABLATIONS  # `--runs aerr,exp,exp_rec,exp_rem` checks the paper's Table 3 ordering


def _sim_config(width: int, height: int):
    from aerrnav.datasets.simulator import SimConfig

    return SimConfig(width_px=width, height_px=height)


def make_episodes(seed: int, houses: int, per_house: int, share: float, width: int, height: int) -> list[tuple[int, list]]:
    """(house seed, episodes) per house, asking each house for the share that keeps the total on target."""
    from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim

    out, n_done, n_inter = [], 0, 0
    for k in range(houses):
        house_seed = seed + k
        scene = generate_house(house_seed, HouseConfig(n_floors=(2, 3)))
        sim = EmbeddedSim(scene, _sim_config(width, height))
        want = min(1.0, max(0.0, (share * (n_done + per_house) - n_inter) / per_house))
        episodes = generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=per_house, inter_floor_share=want),
                                     house_seed, f"{scene.name}.ply")
        n_done += len(episodes)
        n_inter += sum(bool(e.inter_floor) for e in episodes)
        out.append((house_seed, episodes))
    return out


def run_house(job: tuple[int, list, str, int, int, str, str | None, dict | None]) -> list[dict]:
    """Run one preset on one house's episodes; per-episode dicts (also appended to the JSONL file).
    With a records folder, each episode's step records go to `<folder>/<run>/<episode id>.jsonl`;
    overrides: a partial AerrConfig laid over every preset (`--overrides`)."""
    from aerrnav.agent.evaluation import run_episode
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.agent.records import write_records
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim

    house_seed, episodes, run_name, width, height, out_file, records_dir, overrides = job
    logging.getLogger("aerrnav").setLevel(logging.ERROR)
    if os.environ.get("OMP_NUM_THREADS") == "1":
        import cv2

        cv2.setNumThreads(1)
    preset, noisy = ALL_RUNS[run_name]
    scene = generate_house(house_seed, HouseConfig(n_floors=(2, 3)))
    sim = EmbeddedSim(scene, _sim_config(width, height))
    rows = []
    for episode in episodes:
        agent = make_aerr_agent(scene, preset, noisy, house_seed, overrides=overrides)
        run = run_episode(sim, agent, episode, 0.1)
        compute = [r.compute_ms for r in agent.records]
        row = run.result.to_dict() | {"run": run_name, "house": house_seed, "agent_step_ms": statistics.median(compute),
                                      **episode_facts(agent), "image_px": [width, height]}
        rows.append(row)
        if records_dir is not None:
            write_records(agent.records, Path(records_dir) / run_name / f"{episode.episode_id}.jsonl")
        with open(out_file, "a") as f:
            f.write(json.dumps(row) + "\n")
    return rows


def timing_pass(house_seed: int, episodes: list, presets: list[str], width: int, height: int) -> dict[str, float]:
    """Median agent compute per step (ms, all steps of `episodes`) of each preset, run in this
    process once the workers are done: the run's own figure is measured while the workers share
    the cores with each other's multi-threaded rendering."""
    from aerrnav.agent.evaluation import run_episode
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim

    scene = generate_house(house_seed, HouseConfig(n_floors=(2, 3)))
    sim = EmbeddedSim(scene, _sim_config(width, height))
    medians = {}
    for preset in presets:
        compute: list[float] = []
        for episode in episodes:
            agent = make_aerr_agent(scene, preset, False, house_seed)
            run_episode(sim, agent, episode, 0.1)
            compute += [r.compute_ms for r in agent.records]
        medians[preset] = statistics.median(compute)
    return medians


BUDGET_STEPS = 500  # the ObjectNav step budget (AerrConfig.K_max)


def episode_facts(agent) -> dict:
    """What an episode's row says of the agent's run: errors, final mode, steps per mode, floors
    reached, and the event that ended it in DONE (`done_by`: "reached" for NAVIGATE's STOP)."""
    done_by = next((t.rsplit("(", 1)[-1].rstrip(")") for r in reversed(agent.records) for t in r.transitions
                    if t.split(" (")[0].endswith("-> done")), "")
    return {"errors": agent.errors, "final_mode": agent.mode.value, "modes": dict(Counter(r.mode for r in agent.records)),
            "floors_reached": sorted({r.floor_id for r in agent.records if r.floor_id is not None}), "done_by": done_by}


def failure_cause(row: dict) -> str:
    """Why an episode failed, from its record (final mode, floors reached, STOP called)."""
    if row["success"]:
        return "success"
    at_budget = row["steps"] >= BUDGET_STEPS  # the agent's STOP at its last step is not a choice
    if row["inter_floor"] and len(row["floors_reached"]) <= 1 and (at_budget or not row["stop_called"]):
        return "never left the start floor"
    if not row["inter_floor"] and len(row["floors_reached"]) > 1 and (at_budget or not row["stop_called"]):
        return "target on the start floor, but the agent changed floors"
    if at_budget or not row["stop_called"]:
        return f"step budget spent in {row['final_mode']}"
    if row["final_mode"] == "done" and (row.get("done_by") == "reached" or row["modes"].get("navigate")):
        return "stopped at a target outside the success radius (or a false one)"
    return "gave up: nothing left to explore"


def summary_of(rows: list[dict]) -> dict[str, float]:
    from aerrnav.datasets.metrics import EpisodeResult, summarize

    s = summarize([EpisodeResult.from_dict({k: v for k, v in r.items() if k in EpisodeResult.__dataclass_fields__})
                   for r in rows])
    return {"sr": s["sr"], "spl": s["spl"], "inter_floor_sr": s["inter_floor_sr"], "intra_floor_sr": s["intra_floor_sr"],
            "episodes": s["episodes"], "inter_floor_episodes": s["inter_floor_episodes"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=sorted(SPLITS), default="dev",
                        help="Houses and episodes: dev (trace and debug here) or test (run only to report).")
    parser.add_argument("--seed", type=int, default=None, help="Seed of the first house (overrides the split's).")
    parser.add_argument("--houses", type=int, default=None, help="Houses, 2–3 floors (overrides the split's).")
    parser.add_argument("--episodes", type=int, default=None, help="Episodes per house (overrides the split's).")
    parser.add_argument("--inter-floor-share", type=float, default=0.5, help="Wanted share of inter-floor episodes.")
    parser.add_argument("--width", type=int, default=320, help="Image width (px) of the agent's camera.")
    parser.add_argument("--height", type=int, default=240, help="Image height (px).")
    parser.add_argument("--runs", default=",".join(RUNS), help="Comma-separated runs: " + ", ".join(ALL_RUNS))
    parser.add_argument("--workers", type=int, default=2, help="Processes.")
    parser.add_argument("--timing-episodes", type=int, default=2,
                        help="Episodes of the first house re-run alone after the runs, for agent_step_ms (0: none).")
    parser.add_argument("--out", type=Path, default=Path("out/bench_agent"), help="Folder for the per-episode JSONL.")
    parser.add_argument("--records", type=Path, default=None,
                        help="Folder for each episode's per-step records (JSONL; dev split only: the test split is not traced).")
    parser.add_argument("--overrides", type=parse_overrides, default=None,
                        help="A partial agent config laid over every run's preset, as YAML or JSON (for example "
                             "'{motion: {contact_max_detour_m: 2.5}}'): a switch tried on the dev split.")
    parser.add_argument("--summarize", type=Path, default=None,
                        help="Only report on an existing per-episode JSONL (a run cut short): the houses every run finished.")
    args = parser.parse_args()
    resolve_split(args)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    runs = [r for r in args.runs.split(",") if r]
    if unknown := [r for r in runs if r not in ALL_RUNS]:
        parser.error(f"unknown runs {unknown}; known: {', '.join(ALL_RUNS)}")
    if args.overrides:
        check_overrides(parser, args.overrides, [ALL_RUNS[run][0] for run in runs])
    t0 = time.time()
    if args.summarize is not None:
        report(finished_houses(args.summarize, runs), runs, args, None, None)
        return
    args.out.mkdir(parents=True, exist_ok=True)
    out_file = str(args.out / f"episodes_seed{args.seed}.jsonl")
    Path(out_file).write_text("")
    houses = make_episodes(args.seed, args.houses, args.episodes, args.inter_floor_share, args.width, args.height)
    # House by house, every run on it: a run cut short still compares the runs on the same episodes.
    records = None if args.records is None else str(args.records)
    jobs = [(seed, episodes, run, args.width, args.height, out_file, records, args.overrides)
            for seed, episodes in houses for run in runs]
    spawn = multiprocessing.get_context("spawn")  # fresh workers: the thread limits apply before numpy loads
    with ProcessPoolExecutor(args.workers, mp_context=spawn, initializer=single_threaded_worker) as pool:
        results = [row for rows in pool.map(run_house, jobs) for row in rows]
    timing = None
    if args.timing_episodes > 0 and houses and houses[0][1]:
        timing = timing_pass(houses[0][0], houses[0][1][: args.timing_episodes], ["aerr", "greedy_value"],
                             args.width, args.height)
    report(results, runs, args, t0, timing)


def parse_overrides(text: str) -> dict:
    """`--overrides`: a YAML (or JSON) mapping, checked against AerrConfig on the first agent built."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise argparse.ArgumentTypeError(f"not YAML: {e}") from e
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"a mapping of config sections is needed, got {text!r}")
    return value


def check_overrides(parser: argparse.ArgumentParser, overrides: dict, presets: list[str]) -> None:
    """Each preset with `overrides` laid over it validates (else a one-line parser error naming the field)."""
    from aerrnav.agent.config import ConfigError
    from aerrnav.agent.factory import preset_config

    for preset in presets:
        try:
            preset_config(preset, overrides)
        except ConfigError as e:
            parser.error(f"--overrides: {e}")


def resolve_split(args: argparse.Namespace) -> None:
    """Fill `seed`, `houses` and `episodes` from the split; any of them given makes it "custom"."""
    seed, houses, episodes = SPLITS[args.split]
    if any(v is not None for v in (args.seed, args.houses, args.episodes)):
        args.split = "custom"
    args.seed = seed if args.seed is None else args.seed
    args.houses = houses if args.houses is None else args.houses
    args.episodes = episodes if args.episodes is None else args.episodes


def _image_px(rows: list[dict]) -> list[int] | None:
    sizes = {tuple(r["image_px"]) for r in rows if "image_px" in r}
    return list(sizes.pop()) if len(sizes) == 1 else None


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def finished_houses(path: Path, runs: list[str]) -> list[dict]:
    """Rows of the houses on which every run finished the same episodes (a JSONL cut short)."""
    try:
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"{path}: cannot read the per-episode JSONL ({e})") from e
    episodes: dict[tuple[int, str], set[str]] = {(r["house"], r["run"]): set() for r in rows}
    for r in rows:
        episodes[(r["house"], r["run"])].add(r["episode_id"])
    done = [h for h in sorted({r["house"] for r in rows})
            if len({frozenset(episodes.get((h, run), ())) for run in runs}) == 1 and episodes.get((h, runs[0]))]
    log = logging.getLogger("bench_agent")
    log.warning("%s: %d of %d houses finished by every run", path, len(done), len({r['house'] for r in rows}))
    return [r for r in rows if r["house"] in done and r["run"] in runs]


def report(results: list[dict], runs: list[str], args: argparse.Namespace, t0: float | None,
           timing: dict[str, float] | None) -> None:
    """Print per-run summaries and, last, the figures as one JSON object (t0: the start of a
    live run; None when summarizing a JSONL, whose image size comes from its rows, if recorded).
    timing: `timing_pass` medians by preset; agent_step_ms is the full agent's there, else
    the run's own (under load)."""
    by_run = {run: [r for r in results if r["run"] == run] for run in runs}
    summaries = {run: summary_of(rows) for run, rows in by_run.items() if rows}
    for run, s in summaries.items():
        causes = Counter(failure_cause(r) for r in by_run[run] if not r["success"])
        print(f"{run:17s} SR {s['sr']:.3f} SPL {s['spl']:.3f} inter-floor SR {_fmt(s['inter_floor_sr'])} "
              f"intra-floor SR {_fmt(s['intra_floor_sr'])} ({s['episodes']} episodes); failures: {dict(causes)}")
    main_rows = by_run.get("aerr", [])
    ratios = {}
    for base in ("nearest_frontier", "greedy_value"):  # the full agent against each baseline of the same run
        if "aerr" in summaries and base in summaries and summaries[base]["sr"] > 0:
            ratios[f"sr_ratio_to_{base}"] = summaries["aerr"]["sr"] / summaries[base]["sr"]
            inter_base = summaries[base]["inter_floor_sr"]
            if inter_base and summaries["aerr"]["inter_floor_sr"] is not None:
                ratios[f"inter_floor_sr_ratio_to_{base}"] = summaries["aerr"]["inter_floor_sr"] / inter_base
    under_load = statistics.median([r["agent_step_ms"] for r in main_rows]) if main_rows else None
    if timing:
        ratios["agent_step_ms_ratio_to_greedy_value"] = timing["aerr"] / timing["greedy_value"]
        print(f"agent step, alone: {timing['aerr']:.1f} ms (greedy value {timing['greedy_value']:.1f} ms); "
              f"in the run, {args.workers} workers sharing the cores: {_fmt(under_load)} ms")
    for name, value in ratios.items():
        print(f"{name}: {value:.2f}")
    figures = {
        "split": getattr(args, "split", None),
        "overrides": getattr(args, "overrides", None),
        "first_house_seed": args.seed, "houses": args.houses,
        "episodes": summaries.get("aerr", {}).get("episodes", 0),
        "inter_floor_share": (summaries["aerr"]["inter_floor_episodes"] / max(1, summaries["aerr"]["episodes"]))
        if "aerr" in summaries else 0.0,
        "sr": summaries.get("aerr", {}).get("sr"), "spl": summaries.get("aerr", {}).get("spl"),
        "inter_floor_sr": summaries.get("aerr", {}).get("inter_floor_sr"),
        "noisy_sr": summaries.get("aerr_noisy", {}).get("sr"),
        "nearest_frontier_sr": summaries.get("nearest_frontier", {}).get("sr"),
        "nearest_frontier_inter_floor_sr": summaries.get("nearest_frontier", {}).get("inter_floor_sr"),
        "greedy_value_sr": summaries.get("greedy_value", {}).get("sr"),
        "greedy_value_inter_floor_sr": summaries.get("greedy_value", {}).get("inter_floor_sr"),
        "agent_step_ms": timing["aerr"] if timing else under_load,
        "agent_step_ms_under_load": under_load,
        "agent_errors": sum(r["errors"] for r in results),
        **ratios,
        "runs": {run: {k: summaries[run][k] for k in ("sr", "spl", "inter_floor_sr", "intra_floor_sr", "episodes")}
                 for run in summaries},
        "image_px": _image_px(results) or ([args.width, args.height] if t0 is not None else None),
        "wall_s": round(time.time() - t0, 1) if t0 is not None else None,
    }
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()}))


if __name__ == "__main__":
    main()
