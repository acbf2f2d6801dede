"""Batch evaluation: episodes in, one JSONL line per episode out, resumable, with a summary."""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Protocol, TypeAlias, runtime_checkable

import numpy as np
from aerrnav.agent.config import RunConfig, save_config
from aerrnav.agent.evaluation import Agent, EpisodeRun, run_episode
from aerrnav.agent.oracle import OracleAgent
from aerrnav.agent.records import StepRecord, write_records
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.metrics import EpisodeResult, summarize
from aerrnav.datasets.simulator import EmbeddedSim, UnreachableStartError

SceneOrError: TypeAlias = EmbeddedSim | str  # a scene's simulator, or the reason its episodes cannot run

log = logging.getLogger(__name__)

RESULTS_FILE = "episodes.jsonl"
RECORDS_DIR = "records"


@runtime_checkable
class RecordingAgent(Protocol):
    """An agent that keeps its episode's step records (the AERR agent; the oracle keeps none)."""

    records: list[StepRecord]


def resolve_scene_path(scene_id: str, scenes_dir: Path | None) -> Path:
    """An episode's scene file: `scene_id` itself if it exists, else under `scenes_dir`."""
    direct = Path(scene_id)
    if direct.exists():
        return direct
    if scenes_dir is not None:
        for candidate in (scenes_dir / scene_id, scenes_dir / direct.name):
            if candidate.exists():
                return candidate
    raise FileNotFoundError(f"scene {scene_id!r} not found (looked in {scenes_dir or 'the working directory'})")


def make_agent(config: RunConfig, sim: EmbeddedSim) -> Agent:
    if config.agent == "oracle":
        return OracleAgent(sim.navgraph, config.sim.body, config.success_distance_m)
    from aerrnav.agent.factory import make_aerr_agent

    return make_aerr_agent(sim.scene, config.agent, config.noisy_detector, config.seed, overrides=config.aerr)


def read_results(path: Path) -> list[EpisodeResult]:
    """Finished results of a run; a torn last line (a killed run) is skipped with a warning."""
    results: list[EpisodeResult] = []
    if not path.exists():
        return results
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            results.append(EpisodeResult.from_dict(json.loads(line)))
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            log.warning("%s:%d: unreadable result line skipped (%s)", path, number, err)
    return results


def drop_torn_tail(path: Path) -> None:
    """Cut a last line without its newline (a run killed mid-write) so that appends start on a line
    of their own; the cut line is logged."""
    if not path.exists() or path.stat().st_size == 0:
        return
    data = path.read_bytes()
    if data.endswith(b"\n"):
        return
    keep = data.rfind(b"\n") + 1
    log.warning("%s: torn last line dropped (%d bytes)", path, len(data) - keep)
    with path.open("r+b") as handle:
        handle.truncate(keep)


def write_atomically(path: Path, text: str) -> None:
    """Write `text` to a temporary file beside `path`, then rename it over `path`."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _json_line(result: EpisodeResult) -> str:
    data = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in result.to_dict().items()}
    return json.dumps(data)


def _save_episode(out_dir: Path, run: EpisodeRun, agent: Agent, records: bool) -> None:
    """An episode's step records (`records/<id>.jsonl`, for agents that keep them) and true trajectory."""
    episode_id = run.result.episode_id
    if records and isinstance(agent, RecordingAgent):
        write_records(agent.records, out_dir / RECORDS_DIR / f"{episode_id}.jsonl")
    (out_dir / "trajectories").mkdir(exist_ok=True)
    np.save(out_dir / "trajectories" / f"{episode_id}.npy", run.trajectory_xyz)


def _error_row(episode: Episode, reason: str, config: RunConfig) -> EpisodeResult:
    return EpisodeResult.error_row(episode.episode_id, episode.scene_id, episode.object_category, reason,
                                   episode.geodesic_distance_m, config.success_distance_m, episode.inter_floor)


def _open_scene(episode: Episode, scenes_dir: Path | None, config: RunConfig) -> SceneOrError:
    """The simulator of the episode's scene, or why it cannot be had (logged)."""
    from aerrnav.datasets.mesh_scene import load_scene

    try:
        path = resolve_scene_path(episode.scene_id, scenes_dir)
    except FileNotFoundError as err:
        log.error("%s", err)
        return "scene_missing"
    try:
        return EmbeddedSim(load_scene(path), config.sim, seed=config.seed)
    except (ValueError, OSError) as err:  # SceneFileError and unreadable meshes are ValueErrors
        log.error("%s: %s", path, err)
        return "scene_unreadable"


def _run_one(episode: Episode, sim: SceneOrError, config: RunConfig) -> tuple[EpisodeRun | None, Agent | None,
                                                                            EpisodeResult]:
    """One episode's run, agent and result; an error row when it cannot run (logged)."""
    if isinstance(sim, str):
        return None, None, _error_row(episode, sim, config)
    try:
        agent = make_agent(config, sim)
        run = run_episode(sim, agent, episode, config.success_distance_m)
    except UnreachableStartError as err:
        log.error("%s", err)
        return None, None, _error_row(episode, "unreachable_start", config)
    except Exception:  # a batch never stops on one episode
        log.exception("episode %s could not be run", episode.episode_id)
        return None, None, _error_row(episode, "evaluation_exception", config)
    return run, agent, run.result


def run_batch(episodes: Iterable[Episode], scenes_dir: Path | None, out_dir: Path, config: RunConfig,
              limit: int | None = None, show_progress: bool = True, records: bool = False,
              skip_errors: bool = False) -> dict[str, object]:
    """Run every episode not yet in `out_dir/episodes.jsonl`; returns the summary of all results.

    Every episode ends as a row: its result, or an error row (`EpisodeResult.error`) when its
    scene is missing or unreadable, its start unreachable or its run raised; error rows count
    as failures unless `skip_errors` leaves them out of the summary (which then says how many).
    records: write each episode's step records to `out_dir/records/<episode_id>.jsonl` as it
    finishes (agents without records, the oracle, write none).
    """
    from tqdm import tqdm

    out_dir.mkdir(parents=True, exist_ok=True)
    save_config(config, out_dir / "config.yaml")
    results_path = out_dir / RESULTS_FILE
    drop_torn_tail(results_path)
    done = {r.episode_id: r for r in read_results(results_path)}
    todo = [e for e in episodes if e.episode_id not in done]
    if limit is not None:
        todo = todo[: max(0, limit - len(done))]
    todo.sort(key=lambda e: e.scene_id)
    results = list(done.values())
    sims: dict[str, SceneOrError] = {}
    bar = tqdm(todo, desc="episodes", unit="ep", disable=not show_progress)
    with results_path.open("a") as sink:
        for episode in bar:
            if episode.scene_id not in sims:
                sims.clear()  # one scene in memory at a time
                sims[episode.scene_id] = _open_scene(episode, scenes_dir, config)
            run, agent, result = _run_one(episode, sims[episode.scene_id], config)
            results.append(result)
            if run is not None and agent is not None:
                _save_episode(out_dir, run, agent, records)
            sink.write(_json_line(result) + "\n")
            sink.flush()
            os.fsync(sink.fileno())
            summary = summarize(results)
            bar.set_postfix(SR=f"{summary['sr']:.3f}", SPL=f"{summary['spl']:.3f}")
    summary = summarize([r for r in results if r.error is None] if skip_errors else results)
    if skip_errors:
        summary["errors_skipped"] = sum(r.error is not None for r in results)
    write_atomically(out_dir / "summary.json", json.dumps(summary, indent=1, default=str))
    return summary


def format_summary(summary: dict[str, object]) -> str:
    """A plain-text table of the headline figures."""
    rows = [("all", "episodes", "sr", "spl", "soft_spl", "dts_m"), ("inter-floor", "inter_floor_episodes",
            "inter_floor_sr", "inter_floor_spl", "inter_floor_soft_spl", "inter_floor_dts_m"),
            ("intra-floor", "intra_floor_episodes", "intra_floor_sr", "intra_floor_spl", "intra_floor_soft_spl",
             "intra_floor_dts_m")]  # fmt: skip

    def cell(key: str) -> str:
        value = summary.get(key)
        return "-" if value is None else (f"{value:.3f}" if isinstance(value, float) else str(value))

    lines = [f"{'split':<12} {'episodes':>8} {'SR':>7} {'SPL':>7} {'SoftSPL':>8} {'DTS (m)':>8}"]
    for name, *keys in rows:
        lines.append(f"{name:<12} {cell(keys[0]):>8} {cell(keys[1]):>7} {cell(keys[2]):>7} {cell(keys[3]):>8} {cell(keys[4]):>8}")
    lines.append(f"success distance: {summary.get('success_distance_m')} m")
    errors = summary.get("errors") or {}
    if errors:
        lines.append(f"error rows (counted as failures): {errors}")
    if summary.get("errors_skipped"):
        lines.append(f"error rows left out of the summary (--skip-errors): {summary['errors_skipped']}")
    return "\n".join(lines)
