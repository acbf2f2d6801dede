"""Benchmark of perception noise: the AERR agent and the two baselines, perfect and noisy.

    .venv/bin/python benchmarks/perception.py                       # houses 600–602, 4 episodes each, 320×240
    .venv/bin/python benchmarks/perception.py --seed 700 --houses 5
    .venv/bin/python benchmarks/perception.py --sweep 0,0.5,1,1.5   # SR against the realistic preset scaled

Generated houses of 2–3 floors and their episodes come from benchmarks/agent.py
(`make_episodes`, half of them inter-floor), so the settings run on the same episodes. The
settings (`SETTINGS`): the perfect embedded backends; each component's noise alone at its
`realistic` level (agent/perception_noise.py: detector, scorer, rooms, tagger, doorframes);
and the `realistic` preset (all of them). The full agent runs every setting; the baselines
(`--baselines`: nearest_frontier and greedy_value, benchmarks/agent.py's) run
`--baseline-settings` (default perfect, detector, realistic: nearest_frontier reads neither
the value map, nor the reasoner, nor the keypoints, so only the detector's noise can change
its episodes; greedy_value reads the value map too, so the scorer's noise also reaches it).

`--sweep S1,S2,…` runs instead the full agent and the baselines at the realistic preset with
every component's rates scaled by each S (`perception_noise.scaled_preset`; 0 is the perfect
backends), all on the same episodes, and writes SR and inter-floor SR against the scale as a
Markdown table (`sweep_seed<seed>.md`) and a PNG plot (`sweep_seed<seed>.png`) to `--out`.

Printed: SR, SPL and inter-floor SR per run, their ratios to the same agent's perfect run of
this invocation, and as the last line one JSON object. Per-episode rows go to `--out` as JSONL.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import multiprocessing
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from aerrnav.agent.worker_env import single_threaded_worker  # light: no numerical library


def _agent_benchmark() -> Any:
    """benchmarks/agent.py as a module (its episodes, summaries and failure causes are reused)."""
    name = "aerrnav_benchmark_agent"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("agent.py"))
        assert spec is not None and spec.loader is not None
        sys.modules[name] = module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return sys.modules[name]


COMPONENTS = ("detector", "scorer", "rooms", "tagger", "doorframes")
SETTINGS = ("perfect", *COMPONENTS, "realistic")
AGENTS = ("aerr", "nearest_frontier", "greedy_value")
BASELINES = AGENTS[1:]
SWEEP_PREFIX = "realistic@"  # a sweep's setting: the realistic preset scaled, e.g. realistic@0.5


def sweep_setting(scale: float) -> str:
    """The setting name of the realistic preset scaled by `scale`."""
    return f"{SWEEP_PREFIX}{scale:g}"


def noise_block(setting: str) -> dict[str, Any]:
    """The `perception.noise` block of a setting: none, one component at its realistic level, the preset,
    or the preset scaled (`realistic@<scale>`; scale 0: none)."""
    from aerrnav.agent.perception_noise import REALISTIC, scaled_preset

    if setting == "perfect":
        return {}
    if setting == "realistic":
        return {"preset": "realistic"}
    if setting.startswith(SWEEP_PREFIX):
        scale = float(setting.removeprefix(SWEEP_PREFIX))
        return {} if scale == 0 else scaled_preset(REALISTIC, scale).model_dump()
    return {setting: getattr(REALISTIC, setting).model_dump()}


def parse_scales(text: str) -> list[float]:
    """`--sweep`'s comma-separated scales (≥ 0, no repeats), in the order given."""
    scales = [float(t) for t in text.split(",") if t.strip()]
    if not scales or any(s < 0 for s in scales) or len(set(scales)) != len(scales):
        raise ValueError(f"--sweep wants distinct scales >= 0, got {text!r}")
    return scales


def sweep_figures(summaries: dict[str, dict[str, Any]], agents: list[str], scales: list[float]
                  ) -> dict[str, list[dict[str, Any]]]:
    """agent -> one entry per scale: scale, SR, SPL, inter-floor SR, episodes (None where not run)."""
    out: dict[str, list[dict[str, Any]]] = {}
    for agent in agents:
        out[agent] = []
        for scale in scales:
            s = summaries.get(f"{agent}/{sweep_setting(scale)}", {})
            out[agent].append({"scale": scale} | {k: s.get(k) for k in ("sr", "spl", "inter_floor_sr", "episodes")})
    return out


def _cell(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def sweep_table(figures: dict[str, list[dict[str, Any]]]) -> str:
    """The sweep as a Markdown table: one row per scale, SR and inter-floor SR per agent."""
    agents = list(figures)
    header = "| realistic × | " + " | ".join(f"{a} SR | {a} inter-floor SR" for a in agents) + " |"
    rule = "|---|" + "---|---|" * len(agents)
    rows = []
    for k, entry in enumerate(next(iter(figures.values()), [])):
        cells = [f"{_cell(figures[a][k]['sr'])} | {_cell(figures[a][k]['inter_floor_sr'])}" for a in agents]
        rows.append(f"| {entry['scale']:g} | " + " | ".join(cells) + " |")
    return "\n".join([header, rule, *rows]) + "\n"


def write_sweep(figures: dict[str, list[dict[str, Any]]], out_dir: Path, seed: int, title: str) -> dict[str, str]:
    """The sweep's Markdown table and PNG plot (SR against the scale, one line per agent) in `out_dir`."""
    from aerrnav.agent.report_plots import lines

    table = out_dir / f"sweep_seed{seed}.md"
    table.write_text(f"{title}\n\n{sweep_table(figures)}")
    scales = [e["scale"] for e in next(iter(figures.values()), [])]
    plot = lines(out_dir / f"sweep_seed{seed}.png", scales, {a: [e["sr"] for e in f] for a, f in figures.items()},
                 "SR against perception noise", "realistic preset × (rates scaled; 0: perfect)", "SR (percent)")
    return {"table": str(table), "plot": str(plot)}


def run_setting(job: tuple[int, list, str, str, int, int, str, dict | None]) -> list[dict]:
    """One agent preset under one noise setting on one house's episodes, `overrides` (a partial
    AerrConfig or None) laid over the preset; per-episode dicts (also appended to the JSONL file)."""
    from aerrnav.agent.config import PerceptionBackendConfig
    from aerrnav.agent.evaluation import run_episode
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    house_seed, episodes, preset, setting, width, height, out_file, overrides = job
    logging.getLogger("aerrnav").setLevel(logging.ERROR)
    bench = _agent_benchmark()
    scene = generate_house(house_seed, HouseConfig(n_floors=(2, 3)))
    sim = EmbeddedSim(scene, SimConfig(width_px=width, height_px=height))
    perception = PerceptionBackendConfig.model_validate({"noise": noise_block(setting)})
    rows = []
    for episode in episodes:
        agent = make_aerr_agent(scene, preset, False, house_seed, overrides=overrides, perception=perception)
        run = run_episode(sim, agent, episode, 0.1)
        row = run.result.to_dict() | {
            "run": f"{preset}/{setting}", "agent": preset, "setting": setting, "house": house_seed,
            **bench.episode_facts(agent), "image_px": [width, height],
        }
        row["cause"] = bench.failure_cause(row)
        rows.append(row)
        with open(out_file, "a") as f:
            f.write(json.dumps(row) + "\n")
    return rows


def _ratio(value: float | None, base: float | None) -> float | None:
    return None if value is None or not base else value / base


def report(rows: list[dict], runs: list[str], args: argparse.Namespace, t0: float,
           base_setting: str = "perfect") -> dict[str, Any]:
    """Print one line per run (and its ratios to the same agent's `base_setting` run); return the figures."""
    bench = _agent_benchmark()
    summaries = {run: bench.summary_of([r for r in rows if r["run"] == run]) for run in runs
                 if any(r["run"] == run for r in rows)}
    figures: dict[str, Any] = {}
    for run, s in summaries.items():
        base = summaries.get(f"{run.split('/')[0]}/{base_setting}", {})
        ratios = {f"{k}_ratio": _ratio(s[k], base.get(k)) for k in ("sr", "spl", "inter_floor_sr")}
        causes = Counter(r["cause"] for r in rows if r["run"] == run and not r["success"])
        inter = "—" if s["inter_floor_sr"] is None else f"{s['inter_floor_sr']:.3f}"
        shown = ", ".join(f"{k.removesuffix('_ratio')} {v:.2f}" for k, v in ratios.items() if v is not None)
        print(f"{run:32s} SR {s['sr']:.3f} SPL {s['spl']:.3f} inter-floor SR {inter} ({s['episodes']} episodes); "
              f"× {base_setting}: {shown or '—'}; failures: {dict(causes)}")
        figures[run] = {k: s[k] for k in ("sr", "spl", "inter_floor_sr", "episodes")} | ratios
    return {"first_house_seed": args.seed, "houses": args.houses, "episodes_per_house": args.episodes,
            "image_px": [args.width, args.height], "agent_errors": sum(r["errors"] for r in rows), "runs": figures,
            "wall_s": round(time.time() - t0, 1)}


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def _names(text: str, known: tuple[str, ...], parser: argparse.ArgumentParser, flag: str) -> list[str]:
    names = [n for n in text.split(",") if n]
    if unknown := [n for n in names if n not in known]:
        parser.error(f"{flag}: unknown {unknown}; known: {', '.join(known)}")
    return names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=600, help="Seed of the first house.")
    parser.add_argument("--houses", type=int, default=3, help="Houses, 2–3 floors.")
    parser.add_argument("--episodes", type=int, default=4, help="Episodes per house.")
    parser.add_argument("--inter-floor-share", type=float, default=0.5, help="Wanted share of inter-floor episodes.")
    parser.add_argument("--width", type=int, default=320, help="Image width (px) of the agent's camera.")
    parser.add_argument("--height", type=int, default=240, help="Image height (px).")
    parser.add_argument("--settings", default=",".join(SETTINGS), help="The full agent's settings: " + ", ".join(SETTINGS))
    parser.add_argument("--baselines", default=",".join(BASELINES),
                        help="Baseline presets (empty: none): " + ", ".join(BASELINES))
    parser.add_argument("--baseline-settings", default="perfect,detector,realistic",
                        help="The baselines' settings (empty: no baseline run).")
    parser.add_argument("--sweep", default=None,
                        help="Comma-separated scales of the realistic preset (e.g. 0,0.5,1,1.5): run the full agent "
                             "and the baselines at each instead of --settings, and write the SR table and plot.")
    parser.add_argument("--workers", type=int, default=2, help="Processes.")
    parser.add_argument("--out", type=Path, default=Path("out/bench_perception"), help="Folder for the per-episode JSONL.")
    parser.add_argument("--overrides", type=_agent_benchmark().parse_overrides, default=None,
                        help="A partial agent config laid over every agent's preset, as YAML or JSON (as in "
                             "benchmarks/agent.py): a switch tried on dev houses.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    baselines = _names(args.baselines, BASELINES, parser, "--baselines")
    scales: list[float] = []
    if args.sweep is not None:
        try:
            scales = parse_scales(args.sweep)
        except ValueError as e:
            parser.error(str(e))
        runs = [f"{agent}/{sweep_setting(scale)}" for agent in ["aerr", *baselines] for scale in scales]
    else:
        runs = [f"aerr/{s}" for s in _names(args.settings, SETTINGS, parser, "--settings")]
        runs += [f"{b}/{s}" for b in baselines for s in _names(args.baseline_settings, SETTINGS, parser,
                                                                  "--baseline-settings")]
    if args.overrides:
        _agent_benchmark().check_overrides(parser, args.overrides, sorted({run.split("/")[0] for run in runs}))
    t0 = time.time()
    args.out.mkdir(parents=True, exist_ok=True)
    out_file = str(args.out / f"episodes_seed{args.seed}.jsonl")
    Path(out_file).write_text("")
    houses = _agent_benchmark().make_episodes(args.seed, args.houses, args.episodes, args.inter_floor_share,
                                              args.width, args.height)
    jobs = [(seed, episodes, *run.split("/"), args.width, args.height, out_file, args.overrides)
            for seed, episodes in houses for run in runs]
    spawn = multiprocessing.get_context("spawn")  # fresh workers: the thread limits apply before numpy loads
    with ProcessPoolExecutor(args.workers, mp_context=spawn, initializer=single_threaded_worker) as pool:
        rows = [row for result in pool.map(run_setting, jobs) for row in result]
    if not scales:
        print(json.dumps(_rounded(report(rows, runs, args, t0))))
        return
    figures = report(rows, runs, args, t0, sweep_setting(0) if 0 in scales else "perfect")
    sweep = sweep_figures(figures["runs"], ["aerr", *baselines], scales)
    n = max((e["episodes"] or 0 for entries in sweep.values() for e in entries), default=0)
    title = (f"SR against perception noise: houses {args.seed}–{args.seed + args.houses - 1}, {n} episodes, "
             f"{args.width}×{args.height} px")
    figures |= {"sweep": sweep, "sweep_files": write_sweep(sweep, args.out, args.seed, title)}
    print(sweep_table(sweep), end="")
    print(json.dumps(_rounded(figures)))


if __name__ == "__main__":
    main()
