"""Batch evaluation: episodes in, one JSONL line per episode out, resumable, with a summary."""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable, Iterator
from itertools import groupby
from pathlib import Path

import numpy as np
from aerrnav.agent.config import RunConfig, save_config
from aerrnav.agent.records import write_records
from aerrnav.agent.scene_group import EpisodeOutput, SceneGroup
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.metrics import EpisodeResult, summarize

log = logging.getLogger(__name__)

RESULTS_FILE = "episodes.jsonl"
RECORDS_DIR = "records"
VIDEOS_DIR = "videos"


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
        except (ValueError, KeyError, TypeError) as err:  # JSONDecodeError is a ValueError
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


def _save_episode(out_dir: Path, output: EpisodeOutput) -> None:
    """An episode's true trajectory (`trajectories/<id>.npy`) and step records (`records/<id>.jsonl`)."""
    episode_id = output.result.episode_id
    if output.records is not None:
        write_records(output.records, out_dir / RECORDS_DIR / f"{episode_id}.jsonl")
    if output.video_mp4 is not None:
        (out_dir / VIDEOS_DIR).mkdir(exist_ok=True)
        (out_dir / VIDEOS_DIR / f"{episode_id}.mp4").write_bytes(output.video_mp4)
    if output.trajectory_xyz is not None:
        (out_dir / "trajectories").mkdir(exist_ok=True)
        np.save(out_dir / "trajectories" / f"{episode_id}.npy", output.trajectory_xyz)


def scene_groups(episodes: list[Episode], scenes_dir: Path | None, config: RunConfig,
                 records: bool, video_ids: frozenset[str] = frozenset()) -> list[SceneGroup]:
    """Episodes grouped by scene (scenes in id order, each scene's episodes in their given order)."""
    ordered = sorted(episodes, key=lambda e: e.scene_id)
    return [SceneGroup(scene_id, list(group), scenes_dir, config, records, video_ids)
            for scene_id, group in groupby(ordered, key=lambda e: e.scene_id)]


def _expected_cost(group: SceneGroup) -> float:
    """A scene group's expected run time, in metres of start distance plus a few per episode."""
    return sum((e.geodesic_distance_m if math.isfinite(e.geodesic_distance_m) else 10.0) + 3.0 for e in group.episodes)


def _outputs(groups: list[SceneGroup], workers: int, ray_address: str | None) -> Iterator[EpisodeOutput]:
    """Every group's episode outputs, from the backend asked for (distribute.py), as they finish."""
    from aerrnav.agent import distribute

    if ray_address is not None or workers > 1:
        groups = sorted(groups, key=_expected_cost, reverse=True)  # longest first: the workers finish together
    if ray_address is not None:
        finished = distribute.ray_outputs(groups, ray_address)
    elif workers > 1 and len(groups) > 1:
        finished = distribute.local_pool_outputs(groups, workers)
    else:
        yield from distribute.serial_outputs(groups)
        return
    for _, outputs in finished:
        yield from outputs


def run_batch(episodes: Iterable[Episode], scenes_dir: Path | None, out_dir: Path, config: RunConfig,
              limit: int | None = None, show_progress: bool = True, records: bool = False,
              skip_errors: bool = False, workers: int = 1, ray_address: str | None = None,
              videos: int = 0) -> dict[str, object]:
    """Run every episode not yet in `out_dir/episodes.jsonl`; returns the summary of all results.

    Every episode ends as a row: its result, or an error row (`EpisodeResult.error`) when its
    scene is missing or unreadable, its start unreachable, its run raised or its worker died;
    error rows count as failures unless `skip_errors` leaves them out of the summary (which
    then says how many). Scenes run one after another here, on `workers` local processes, or
    as Ray tasks on the cluster at `ray_address` ("auto": the running one); the rows are the
    same, in the order episodes finish. records: each episode's step records go to
    `out_dir/records/<episode_id>.jsonl` (agents without records, the oracle, write none).
    videos: the first this many episodes to run are filmed to `out_dir/videos/<episode_id>.mp4`.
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
    results = list(done.values())
    video_ids = frozenset(e.episode_id for e in todo[:videos])
    groups = scene_groups(todo, scenes_dir, config, records, video_ids)
    bar = tqdm(total=len(todo), desc="episodes", unit="ep", disable=not show_progress)
    with results_path.open("a") as sink:
        for output in _outputs(groups, workers, ray_address):
            results.append(output.result)
            _save_episode(out_dir, output)
            sink.write(_json_line(output.result) + "\n")
            sink.flush()
            os.fsync(sink.fileno())
            summary = summarize(results)
            bar.update()
            bar.set_postfix(SR=f"{summary['sr']:.3f}", SPL=f"{summary['spl']:.3f}")
    bar.close()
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
