"""One scene's episodes, run in order on one simulator: the unit of work of a batch run.

`run_scene_group` yields one `EpisodeOutput` per episode (its result, or an error row), so a
serial run writes each as it finishes and a worker (a local process, a Ray task) returns
them all: the results and files are the same either way, since every episode gets a fresh
agent and the group keeps its episodes' order.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from aerrnav.agent.config import RunConfig
from aerrnav.agent.evaluation import Agent, EpisodeRun, EvaluatedEnv, run_episode
from aerrnav.agent.hf_models import PerceptionModelError
from aerrnav.agent.oracle import OracleAgent
from aerrnav.agent.records import StepRecord
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.habitat_env import HabitatSimMissingError
from aerrnav.datasets.metrics import EpisodeResult
from aerrnav.datasets.simulator import EmbeddedSim, UnreachableStartError
from numpy.typing import NDArray

log = logging.getLogger(__name__)


@runtime_checkable
class RecordingAgent(Protocol):
    """An agent that keeps its episode's step records (the AERR agent; the oracle keeps none)."""

    records: list[StepRecord]


@dataclass
class EpisodeOutput:
    """What a batch keeps of one episode: the result row, and for episodes that ran the true
    trajectory (N, 3) world m and, when asked for and the agent keeps them, its step records."""

    result: EpisodeResult
    trajectory_xyz: NDArray[np.float64] | None = None
    records: list[StepRecord] | None = None
    video_mp4: bytes | None = None  # the episode's MP4, when one was asked for


@dataclass(frozen=True)
class SceneGroup:
    """Episodes of one scene, in the order they run, with what running them needs."""

    scene_id: str
    episodes: list[Episode]
    scenes_dir: Path | None
    config: RunConfig
    keep_records: bool = False
    video_ids: frozenset[str] = frozenset()  # episodes to film (VideoRecorder)


def resolve_scene_path(scene_id: str, scenes_dir: Path | None) -> Path:
    """An episode's scene file, looked up as Habitat does, with fallbacks for how data roots are laid out.

    Folders searched, in order: the working directory (`scene_id` as a path); then, under
    `scenes_dir`, `scene_id` relative to it (Habitat's `scenes_dir`, e.g. `data/scene_datasets`),
    to its `scene_datasets/` and `data/scene_datasets/` (`scenes_dir` a data root), and the scene's
    own folder (`00800-TEEsavR23oF/`) one or two levels down, then its bare file name. In each
    place a `X.basis.glb` is taken as the plain `X.glb` beside it when there is one (Open3D cannot
    decode basis textures; the plain files carry the same geometry with readable textures).
    """
    relative = Path(scene_id)
    folders = [Path(".")]
    if scenes_dir is not None:
        folders += [scenes_dir, scenes_dir / "scene_datasets", scenes_dir / "data" / "scene_datasets"]
    candidates = [folder / relative for folder in folders]
    if scenes_dir is not None and relative.parent.name:
        own = relative.parent.name
        candidates += [d / relative.name for d in sorted(scenes_dir.glob(f"*/{own}")) + sorted(scenes_dir.glob(f"*/*/{own}"))]
    if scenes_dir is not None:
        candidates.append(scenes_dir / relative.name)
    for candidate in candidates:
        for path in _plain_first(candidate):
            if path.is_file():
                return path
    searched = ", ".join(str(f) for f in folders)
    raise FileNotFoundError(f"scene {scene_id!r} not found (looked in {searched}"
                            f"{' and the scene folders under ' + str(scenes_dir) if scenes_dir else ''})")


def _plain_first(path: Path) -> list[Path]:
    """`X.glb` then `X.basis.glb` for a basis scene file; otherwise the path itself."""
    if path.name.endswith(".basis.glb"):
        return [path.with_name(path.name.removesuffix(".basis.glb") + ".glb"), path]
    return [path]


def make_agent(config: RunConfig, sim: EvaluatedEnv) -> Agent:
    if config.agent == "oracle":
        return OracleAgent(sim.navgraph, config.sim.body, config.success_distance_m)
    from aerrnav.agent.factory import make_aerr_agent

    return make_aerr_agent(sim.scene, config.agent, config.noisy_detector, config.seed, overrides=config.aerr,
                           reasoner=config.reasoner, perception=config.perception)


def error_row(episode: Episode, reason: str, config: RunConfig) -> EpisodeResult:
    """The row of an episode that could not be run (a failure with `error` = `reason`)."""
    return EpisodeResult.error_row(episode.episode_id, episode.scene_id, episode.object_category, reason,
                                   episode.geodesic_distance_m, config.success_distance_m, episode.inter_floor)


def open_scene(scene_id: str, scenes_dir: Path | None, config: RunConfig) -> EvaluatedEnv | str:
    """The simulator of a scene (`config.env.backend`), or why it cannot be had (logged): scene_missing,
    scene_unreadable. A missing habitat-sim raises: every scene would fail alike."""
    from aerrnav.datasets.mesh_scene import load_scene

    try:
        path = resolve_scene_path(scene_id, scenes_dir)
    except FileNotFoundError as err:
        log.error("%s", err)
        return "scene_missing"
    try:
        scene = load_scene(path)
        if config.env.backend == "habitat":
            from aerrnav.datasets.habitat_env import HabitatEnv, habitat_scene_path

            return HabitatEnv(habitat_scene_path(scene_id, scenes_dir, path), scene, config.sim, config.env.habitat,
                              seed=config.seed)
        return EmbeddedSim(scene, config.sim, seed=config.seed)
    except HabitatSimMissingError:
        raise
    except (ValueError, OSError) as err:  # SceneFileError and unreadable meshes are ValueErrors
        log.error("%s: %s", path, err)
        return "scene_unreadable"
    except Exception:  # whatever else a broken file makes a loader raise: the batch goes on
        log.exception("%s: the scene could not be loaded", path)
        return "scene_unreadable"


def run_one(episode: Episode, sim: EvaluatedEnv, config: RunConfig, keep_records: bool,
            video: bool = False) -> EpisodeOutput:
    """One episode on the scene's simulator (filmed with `video`); an error row when it cannot run
    (logged)."""
    try:
        agent = make_agent(config, sim)
        if not video:
            run = run_episode(sim, agent, episode, config.success_distance_m)
            mp4 = None
        else:
            run, mp4 = _filmed(sim, agent, episode, config)
    except UnreachableStartError as err:
        log.error("%s", err)
        return EpisodeOutput(error_row(episode, "unreachable_start", config))
    except PerceptionModelError:  # a configured model is missing: every episode would fail alike
        raise
    except Exception:  # a batch never stops on one episode
        log.exception("episode %s could not be run", episode.episode_id)
        return EpisodeOutput(error_row(episode, "evaluation_exception", config))
    records = list(agent.records) if keep_records and isinstance(agent, RecordingAgent) else None
    counts = getattr(agent, "reasoner_counts", None)  # the AERR agent's reasoner calls, fallbacks, tokens
    result = dataclasses.replace(run.result, reasoner=counts()) if callable(counts) else run.result
    return EpisodeOutput(result, run.trajectory_xyz, records, mp4)


def _filmed(sim: EvaluatedEnv, agent: Agent, episode: Episode, config: RunConfig) -> tuple[EpisodeRun, bytes]:
    """The episode run through a `VideoRecorder`, and its MP4's bytes (the batch writes the file,
    so a worker on another machine needs no shared disk)."""
    from aerrnav.agent.video import VideoRecorder

    with tempfile.TemporaryDirectory(prefix="aerr_video_") as tmp:
        recorder = VideoRecorder(agent, Path(tmp) / "episode.mp4")
        try:
            run = run_episode(sim, recorder, episode, config.success_distance_m)
        finally:
            recorder.close()
        return run, recorder.path.read_bytes()


def run_scene_group(group: SceneGroup) -> Iterator[EpisodeOutput]:
    """The group's episodes one by one, each as it finishes."""
    sim = open_scene(group.scene_id, group.scenes_dir, group.config)
    for episode in group.episodes:
        if isinstance(sim, str):
            yield EpisodeOutput(error_row(episode, sim, group.config))
        else:
            yield run_one(episode, sim, group.config, group.keep_records, episode.episode_id in group.video_ids)


def run_scene_group_list(group: SceneGroup) -> list[EpisodeOutput]:
    """`run_scene_group` as one list (what a worker process or Ray task returns). A worker told to
    run on one thread (`worker_env`) keeps OpenCV's own thread pool to one thread too."""
    if os.environ.get("OMP_NUM_THREADS") == "1":
        import cv2

        cv2.setNumThreads(1)
    return list(run_scene_group(group))
