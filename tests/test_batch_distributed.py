"""Batch runs on local workers and on a real local Ray cluster give the serial run's rows and
files exactly (issue 16)."""

from __future__ import annotations

import dataclasses
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from aerrnav.agent import batch, distribute
from aerrnav.agent.batch import run_batch, scene_groups
from aerrnav.agent.config import RunConfig
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

SIM = SimConfig(width_px=80, height_px=60)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Two one-floor houses, two episodes each, and an episode of a scene that does not exist."""
    d = tmp_path_factory.mktemp("scenes")
    episodes = []
    for seed in (3, 4):
        scene = generate_house(seed, HouseConfig(n_floors=(1, 1)))
        path = save_scene(scene, d)
        episodes += generate_episodes(EmbeddedSim(scene, SIM), EpisodeGenConfig(episodes_per_scene=2), seed, path.name)
    episodes.append(dataclasses.replace(episodes[0], episode_id="lost", scene_id="nowhere.ply"))
    return d, episodes


def _rows(out: Path) -> dict[str, dict]:
    lines = (out / batch.RESULTS_FILE).read_text().splitlines()
    rows = {row["episode_id"]: row for row in map(json.loads, lines)}
    assert len(rows) == len(lines)  # none twice
    return rows


def _same_runs(a: Path, b: Path) -> None:
    assert _rows(a) == _rows(b)
    for trajectory in (a / "trajectories").glob("*.npy"):
        np.testing.assert_array_equal(np.load(trajectory), np.load(b / "trajectories" / trajectory.name))
    records_a = sorted(p.name for p in (a / batch.RECORDS_DIR).glob("*.jsonl"))
    assert records_a == sorted(p.name for p in (b / batch.RECORDS_DIR).glob("*.jsonl"))
    for name in records_a:
        assert _untimed(a / batch.RECORDS_DIR / name) == _untimed(b / batch.RECORDS_DIR / name)


def _untimed(records: Path) -> list[dict]:
    """Step records less their compute times (the one thing that differs from run to run)."""
    return [{k: v for k, v in json.loads(line).items() if k != "compute_ms"} for line in records.read_text().splitlines()]


def test_scene_groups_keep_each_scenes_order(world) -> None:
    scenes_dir, episodes = world
    groups = scene_groups(list(reversed(episodes)), scenes_dir, RunConfig(sim=SIM), False)
    assert [g.scene_id for g in groups] == sorted({e.scene_id for e in episodes})
    for group in groups:
        expected = [e.episode_id for e in reversed(episodes) if e.scene_id == group.scene_id]
        assert [e.episode_id for e in group.episodes] == expected


def test_two_local_workers_give_the_serial_rows(world, tmp_path: Path) -> None:
    scenes_dir, episodes = world
    config = RunConfig(sim=SIM)
    serial = run_batch(episodes, scenes_dir, tmp_path / "serial", config, show_progress=False)
    pooled = run_batch(episodes, scenes_dir, tmp_path / "pool", config, show_progress=False, workers=2)
    assert serial == pooled and serial["episodes"] == 5 and serial["errors"] == {"scene_missing": 1}
    _same_runs(tmp_path / "serial", tmp_path / "pool")


def test_a_lost_worker_leaves_error_rows(world) -> None:
    scenes_dir, episodes = world
    group = scene_groups(episodes, scenes_dir, RunConfig(sim=SIM), False)[0]
    _, outputs = distribute._lost(group, RuntimeError("worker killed"))
    assert [o.result.episode_id for o in outputs] == [e.episode_id for e in group.episodes]
    assert {o.result.error for o in outputs} == {"worker_exception"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ray_cluster():
    """A 2-CPU Ray head node started with `ray start` (token authentication on), its address."""
    ray_cli = shutil.which("ray", path=str(Path(sys.executable).parent))
    assert ray_cli is not None, "Ray's CLI is installed with the project's [ray] extra"
    port, token = _free_port(), secrets.token_hex(16)
    previous = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = token
    start = [ray_cli, "start", "--head", "--num-cpus", "2", "--port", str(port), "--node-ip-address", "127.0.0.1",
             "--include-dashboard=false", "--disable-usage-stats"]
    subprocess.run(start, check=True, capture_output=True, timeout=120)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=120)
        if previous is None:
            os.environ.pop("RAY_AUTH_TOKEN", None)
        else:
            os.environ["RAY_AUTH_TOKEN"] = previous


@pytest.mark.slow
def test_a_ray_cluster_gives_the_local_rows(world, ray_cluster, tmp_path: Path) -> None:
    scenes_dir, episodes = world
    config = RunConfig(agent="aerr", sim=SIM.model_copy(update={"max_steps": 120}))
    local = run_batch(episodes, scenes_dir, tmp_path / "local", config, show_progress=False, records=True, workers=2)
    on_ray = run_batch(episodes, scenes_dir, tmp_path / "ray", config, show_progress=False, records=True,
                       ray_address=ray_cluster)
    assert local == on_ray and on_ray["episodes"] == 5
    _same_runs(tmp_path / "local", tmp_path / "ray")
    assert len(list((tmp_path / "ray" / batch.RECORDS_DIR).glob("*.jsonl"))) == 4


def test_the_worker_initializer_loads_no_numerical_library() -> None:
    """Spawned workers unpickle their initializer first: its module must leave numpy unloaded, or the
    one-thread settings come too late."""
    code = "import sys, aerrnav.agent.worker_env; print(sorted({'numpy', 'open3d', 'scipy'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="needs os.sched_getaffinity (Linux)")
def test_a_one_core_worker_runs_on_one_thread_and_one_core() -> None:
    """The benchmark's one-core reference: a spawned worker single-threaded and confined to one core."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from aerrnav.agent import worker_env

    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn, initializer=worker_env.one_core_worker) as pool:
        # module-level functions only: the spawned worker unpickles them by name
        assert pool.submit(os.getenv, "OMP_NUM_THREADS").result() == "1"
        assert len(pool.submit(os.sched_getaffinity, 0).result()) == 1
