"""Where a batch's scene groups run: in this process, in local worker processes, or on Ray.

The serial backend yields each episode's output as it finishes; the parallel ones yield
`(group, outputs)` as groups finish, in any order; the batch writes the rows. A group whose worker died or raised comes back as error rows (`worker_exception`), so
every requested episode still ends as a row. Local workers are spawned fresh and run their
numerical libraries on one thread each (one worker a core); Ray tasks ask for one CPU each.
"""

from __future__ import annotations

import logging
import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed

from aerrnav.agent.scene_group import (
    EpisodeOutput,
    SceneGroup,
    error_row,
    run_scene_group,
    run_scene_group_list,
)
from aerrnav.agent.worker_env import THREAD_VARIABLES, single_threaded_worker

log = logging.getLogger(__name__)

GroupOutputs = tuple[SceneGroup, list[EpisodeOutput]]


def _lost(group: SceneGroup, error: BaseException) -> GroupOutputs:
    log.error("scene %s: its worker failed (%s: %s); its %d episodes become error rows", group.scene_id,
              type(error).__name__, error, len(group.episodes))
    return group, [EpisodeOutput(error_row(e, "worker_exception", group.config)) for e in group.episodes]


def serial_outputs(groups: list[SceneGroup]) -> Iterator[EpisodeOutput]:
    """Episodes one by one in this process, each as it finishes (a kill loses no finished one)."""
    for group in groups:
        yield from run_scene_group(group)


def local_pool_outputs(groups: list[SceneGroup], workers: int,
                       initializer: Callable[[], None] = single_threaded_worker) -> Iterator[GroupOutputs]:
    """Groups on `workers` spawned local processes, as each finishes; `initializer` (a function of
    agent/worker_env.py) sets each worker's threads before its libraries load."""
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=spawn, initializer=initializer) as pool:
        futures = {pool.submit(run_scene_group_list, g): g for g in groups}
        for future in as_completed(futures):
            group = futures[future]
            try:
                yield group, future.result()
            except Exception as error:  # a worker killed or a group that raised
                yield _lost(group, error)


def ray_outputs(groups: list[SceneGroup], address: str) -> Iterator[GroupOutputs]:
    """Groups as Ray tasks (one CPU each) on the cluster at `address` ("auto": the running one;
    "local": a Ray instance started here on this machine's cores), as each finishes. The scene
    folder must be readable at the same path on every node."""
    try:
        import ray
    except ImportError as error:
        raise RuntimeError("--ray needs Ray: pip install 'aerr-nav[ray]'") from error
    started = not ray.is_initialized()
    if started:
        env = {"env_vars": dict.fromkeys(THREAD_VARIABLES, "1")}
        ray.init(address=None if address == "local" else address, runtime_env=env, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.WARNING)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_scene_group_list)
        pending = {task.remote(g): g for g in groups}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            group = pending.pop(ref)
            try:
                yield group, ray.get(ref)
            except ray.exceptions.RayError as error:
                yield _lost(group, error)
    finally:
        if started:
            ray.shutdown()
