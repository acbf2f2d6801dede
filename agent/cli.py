"""`aerr-nav`: the command line. Heavy imports (open3d, torch, ompl) stay inside commands.

Any error a command raises is printed as one line, `error: <message>` (the project's errors
name the file and field), with exit code 2; `--verbose` adds the traceback."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path
from typing import Annotated, Any, NoReturn, Optional

import typer
from typer.core import TyperGroup
from typer.exceptions import TyperException


def error_line(error: BaseException) -> str:
    """One line for an error: the project's errors as they are (file: field: problem; the lines
    of a multi-line message joined), a file system error with its path, anything else with its
    type."""
    if isinstance(error, OSError) and error.filename is not None:
        return f"{error.filename}: {error.strerror or error}"
    text = "; ".join(line.strip() for line in str(error).splitlines() if line.strip())
    if type(error).__module__.startswith("aerrnav."):
        return text or type(error).__name__
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


class _OneLineErrors(TyperGroup):
    """The top-level group: an exception escaping a command becomes `error: …` and exit code 2."""

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, TyperException, KeyboardInterrupt):  # exits, usage errors, ^C
            raise
        except Exception as error:
            if ctx.params.get("verbose"):
                logging.getLogger("aerrnav").exception("command failed")
            typer.echo(f"error: {error_line(error)}", err=True)
            raise typer.Exit(2) from error


app = typer.Typer(help="AERR-Nav: multi-floor zero-shot object navigation on an Open3D mapping pipeline.",
                  no_args_is_help=True, pretty_exceptions_enable=False, cls=_OneLineErrors)
scenes_app = typer.Typer(help="Procedural multi-floor houses.", no_args_is_help=True)
episodes_app = typer.Typer(help="ObjectNav episodes (Habitat v1 json.gz).", no_args_is_help=True)
app.add_typer(scenes_app, name="scenes")
app.add_typer(episodes_app, name="episodes")

log = logging.getLogger("aerrnav")

ConfigOpt = Annotated[Optional[Path], typer.Option("--config", help="YAML file overriding config defaults.")]  # noqa: UP045
RecordsOpt = Annotated[bool, typer.Option("--records", help="Write each episode's step records to records/<id>.jsonl.")]
NoiseOpt = Annotated[Optional[str], typer.Option(  # noqa: UP045
    help="Perception noise preset of the embedded backends: none or realistic (perception.noise.preset, "
         "agent/perception_noise.py).")]


@app.callback()
def _main(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Debug logging; tracebacks of errors.")] = False) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def _floor_range(text: str) -> tuple[int, int]:
    """`--floors` as N or MIN-MAX."""
    lo, dash, hi = text.partition("-")
    if not (lo.isdigit() and (hi.isdigit() or not dash)) or int(hi or lo) < int(lo) or int(lo) < 1:
        _fail(f"--floors: expected N or MIN-MAX (1 or more floors), got {text!r}")
    return int(lo), int(hi or lo)


def _finite(**options: float) -> None:
    """Fail on a NaN or infinite option value (click's float ranges let NaN through)."""
    for name, value in options.items():
        if not math.isfinite(value):
            _fail(f"--{name.replace('_', '-')}: expected a finite number, got {value}")


def _scenes_folder(scenes: Path) -> None:
    if not scenes.is_dir():
        _fail(f"{scenes}: no such scenes folder")


@scenes_app.command("generate")
def scenes_generate(
    out: Annotated[Path, typer.Option(help="Output folder for scene bundles (.ply + .json).")],
    count: Annotated[int, typer.Option(min=1, help="Number of houses.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the first house; house i uses seed + i.")] = 0,
    floors: Annotated[Optional[str], typer.Option(help="Floors as N or MIN-MAX (default 1-3).")] = None,  # noqa: UP045
    config: ConfigOpt = None,
) -> None:
    """Generate furnished multi-floor houses."""
    from aerrnav.agent.config import WorldConfig, load_config, save_config
    from aerrnav.datasets.houses import generate_house
    from aerrnav.datasets.scene import save_scene

    overrides = {"house": {"n_floors": _floor_range(floors)}} if floors is not None else {}
    world = load_config(WorldConfig, config, **overrides)
    save_config(world, out / "world_config.yaml")
    for i in range(count):
        scene = generate_house(seed + i, world.house)
        path = save_scene(scene, out)
        log.info("%s: %d floors, %d stairs, %d objects", path, len(scene.floors), len(scene.stairs), len(scene.instances))


@episodes_app.command("generate")
def episodes_generate(
    scenes: Annotated[Path, typer.Option(help="Folder of scene bundles (every *.ply with a sidecar).")],
    out: Annotated[Path, typer.Option(help="Split file to write, e.g. out/episodes/val.json.gz.")],
    per_scene: Annotated[Optional[int], typer.Option(help="Episodes per scene.")] = None,  # noqa: UP045
    inter_floor_share: Annotated[Optional[float], typer.Option(help="Wanted share of inter-floor episodes.")] = None,  # noqa: UP045
    seed: Annotated[int, typer.Option(help="Episode sampling seed.")] = 0,
    config: ConfigOpt = None,
) -> None:
    """Draw ObjectNav episodes on scene bundles and write them in the Habitat schema."""
    from aerrnav.agent.config import WorldConfig, load_config
    from aerrnav.datasets.episode import EpisodeSet
    from aerrnav.datasets.episode_gen import generate_episodes
    from aerrnav.datasets.furniture import HM3D_CATEGORIES
    from aerrnav.datasets.habitat_io import save_episode_set
    from aerrnav.datasets.mesh_scene import load_scene
    from aerrnav.datasets.simulator import EmbeddedSim

    gen = {k: v for k, v in {"episodes_per_scene": per_scene, "inter_floor_share": inter_floor_share}.items() if v is not None}
    world = load_config(WorldConfig, config, episodes=gen)
    paths = sorted(p for p in scenes.glob("*.ply") if p.with_suffix(".json").exists())
    if not paths:
        _fail(f"{scenes}: no scene bundles (*.ply with a .json sidecar)")
    episodes = []
    for k, path in enumerate(paths):
        sim = EmbeddedSim(load_scene(path), world.sim)
        episodes += generate_episodes(sim, world.episodes, seed + k, path.name)
    categories = {c: i for i, c in enumerate(dict.fromkeys([*HM3D_CATEGORIES, *world.episodes.categories]))}
    written = save_episode_set(EpisodeSet(episodes, categories, categories), out)
    log.info("%d episodes in %d files under %s", len(episodes), len(written), out.parent)


@episodes_app.command("info")
def episodes_info(file: Annotated[Path, typer.Argument(help="Split file (…/val.json.gz) or shard.")]) -> None:
    """Counts per category and floor relation, distance statistics."""
    from aerrnav.datasets.episode_stats import episode_statistics, format_statistics
    from aerrnav.datasets.habitat_io import load_episode_set

    stats = episode_statistics(load_episode_set(file))
    typer.echo(format_statistics(stats))


def _noise_override(preset: str | None) -> dict[str, dict[str, str]] | None:
    """The run config override of `--noise` (validated with the config)."""
    return None if preset is None else {"noise": {"preset": preset}}


@app.command("run")
def run(
    episodes: Annotated[Path, typer.Option(help="Split file of episodes.")],
    out: Annotated[Path, typer.Option(help="Results folder (episodes.jsonl, summary.json, config.yaml).")],
    scenes: Annotated[Optional[Path], typer.Option(help="Folder the episodes' scene ids are relative to.")] = None,  # noqa: UP045
    agent: Annotated[Optional[str], typer.Option(help="Agent to run (default: the config's, else oracle).")] = None,  # noqa: UP045
    limit: Annotated[Optional[int], typer.Option(min=0, help="Run at most this many episodes.")] = None,  # noqa: UP045
    success_distance: Annotated[Optional[float], typer.Option(help="Success distance (m).")] = None,  # noqa: UP045
    records: RecordsOpt = False,
    skip_errors: Annotated[bool, typer.Option(help="Leave error rows (episodes that could not run) out of the summary.")] = False,
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes (one scene at a time each).")] = 1,
    ray: Annotated[Optional[str], typer.Option(help="Run scenes as Ray tasks: auto (the running cluster), HOST:PORT, or local (start one here).")] = None,  # noqa: UP045
    video: Annotated[int, typer.Option(min=0, help="Film the first N episodes run to videos/<id>.mp4.")] = 0,
    noise: NoiseOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Evaluate an agent on episodes; resumable (finished episodes are skipped); every episode ends as a row."""
    from aerrnav.agent.batch import format_summary, run_batch
    from aerrnav.agent.config import RunConfig, load_config
    from aerrnav.datasets.habitat_io import load_episode_set

    run_config = load_config(RunConfig, config, agent=agent, success_distance_m=success_distance,
                             perception=_noise_override(noise))
    split = load_episode_set(episodes)
    if scenes is not None and ray is None:  # a Ray cluster's nodes may see folders this machine does not
        _scenes_folder(scenes)
    summary = run_batch(split.episodes, scenes, out, run_config, limit=limit,
                        show_progress=sys.stderr.isatty(), records=records, skip_errors=skip_errors,
                        workers=workers, ray_address=ray, videos=video)
    typer.echo(format_summary(summary))


@app.command("ablate")
def ablate(
    episodes: Annotated[Path, typer.Option(help="Split file of episodes.")],
    scenes: Annotated[Path, typer.Option(help="Folder the episodes' scene ids are relative to.")],
    out: Annotated[Path, typer.Option(help="Results folder: one run folder per preset, ablation.md, ablation.json.")],
    presets: Annotated[str, typer.Option(help="Comma-separated AERR presets (agent/aerr_config.py).")] = "aerr,exp,exp_rec,exp_rem",
    limit: Annotated[Optional[int], typer.Option(min=0, help="Run at most this many episodes per preset.")] = None,  # noqa: UP045
    success_distance: Annotated[Optional[float], typer.Option(help="Success distance (m).")] = None,  # noqa: UP045
    noisy_detector: Annotated[bool, typer.Option(help="The embedded detector with its noise model.")] = False,
    noise: NoiseOpt = None,
    records: RecordsOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Run AERR presets on the same episodes (each resumable) and tabulate them beside the paper's figures."""
    from aerrnav.agent.ablate import ablation_rows, parse_presets, run_ablation, write_ablation
    from aerrnav.agent.aerr_config import PRESETS
    from aerrnav.agent.config import RunConfig, load_config
    from aerrnav.datasets.habitat_io import load_episode_set

    names = parse_presets(presets, PRESETS)
    base = load_config(RunConfig, config, success_distance_m=success_distance, noisy_detector=noisy_detector or None,
                       perception=_noise_override(noise))
    split = load_episode_set(episodes)
    _scenes_folder(scenes)
    summaries = run_ablation(split.episodes, scenes, out, names, base, limit=limit, records=records,
                             show_progress=sys.stderr.isatty())
    typer.echo(write_ablation(ablation_rows(summaries), base.success_distance_m, out), nl=False)


@app.command("render")
def render(
    scene: Annotated[Path, typer.Option(help="Scene mesh (.ply/.obj/.glb).")],
    x: Annotated[float, typer.Option(help="World x (m).")],
    y: Annotated[float, typer.Option(help="World y (m).")],
    z: Annotated[float, typer.Option(help="World z of the floor under the agent (m).")] = 0.0,
    yaw_deg: Annotated[float, typer.Option(help="Heading, counter-clockwise from +x (deg).")] = 0.0,
    pitch_deg: Annotated[float, typer.Option(help="Camera tilt, up positive (deg).")] = 0.0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/render"),
    config: ConfigOpt = None,
) -> None:
    """Render RGB, depth and semantic PNGs at a pose."""
    import math

    from aerrnav.agent.config import RunConfig, load_config
    from aerrnav.agent.pictures import save_observation
    from aerrnav.datasets.env import Pose
    from aerrnav.datasets.mesh_scene import load_scene
    from aerrnav.datasets.simulator import EmbeddedSim

    _finite(x=x, y=y, z=z, yaw_deg=yaw_deg, pitch_deg=pitch_deg)
    sim = EmbeddedSim(load_scene(scene), load_config(RunConfig, config).sim)
    observation = sim.render_pose(Pose((x, y, z), math.radians(yaw_deg), math.radians(pitch_deg)))
    for path in save_observation(observation, out, "view"):
        typer.echo(str(path))


@app.command("topdown")
def topdown(
    scene: Annotated[Path, typer.Option(help="Scene mesh with its sidecar.")],
    out: Annotated[Path, typer.Option(help="PNG to write.")],
    results: Annotated[Optional[Path], typer.Option(help="A run's results folder, for a trajectory.")] = None,  # noqa: UP045
    episode: Annotated[Optional[str], typer.Option(help="Episode id whose trajectory to draw.")] = None,  # noqa: UP045
) -> None:
    """A top-down picture of a scene: floors, stairs, objects, optionally a trajectory."""
    import numpy as np
    from aerrnav.datasets.mesh_scene import load_scene
    from aerrnav.datasets.navgraph import build_navgraph
    from aerrnav.datasets.topdown import render_topdown, save_png

    loaded = load_scene(scene)
    trajectory = None
    if results is not None and episode is not None:
        path = results / "trajectories" / f"{episode}.npy"
        if not path.is_file():
            _fail(f"{path}: no trajectory saved for episode {episode}")
        try:
            trajectory = np.load(path)
        except (OSError, ValueError, EOFError) as error:  # not an .npy file, or a pickled one
            _fail(f"{path}: unreadable trajectory: {error}")
        if trajectory.ndim != 2 or trajectory.shape[1] != 3 or not np.isfinite(trajectory).all():
            _fail(f"{path}: expected N x 3 finite world positions (m), got shape {trajectory.shape}")
    save_png(out, render_topdown(loaded, build_navgraph(loaded), trajectory_xyz=trajectory))
    typer.echo(str(out))


@app.command("record")
def record(
    out: Annotated[Path, typer.Option(help="Sequence folder to write (TUM RGB-D layout).")],
    scene: Annotated[Optional[Path], typer.Option(help="Scene mesh; default: a generated house.")] = None,  # noqa: UP045
    seed: Annotated[int, typer.Option(help="House seed (generated houses) and survey seed.")] = 0,
    floors: Annotated[str, typer.Option(help="Floors of a generated house, N or MIN-MAX.")] = "2",
    steps: Annotated[int, typer.Option(min=1, help="Step budget of the survey.")] = 1500,
    laps: Annotated[int, typer.Option(min=1, help="Route laps, every second one backwards, until the budget.")] = 1,
    width: Annotated[int, typer.Option(min=1, help="Image width (px).")] = 640,
    height: Annotated[int, typer.Option(min=1, help="Image height (px).")] = 480,
    depth_noise: Annotated[bool, typer.Option(
        help="Kinect-like depth errors (noise growing with depth, holes at edges, quantisation; "
             "datasets/depth_noise.py defaults).")] = False,
) -> None:
    """Record a whole-house survey (every room, or coverage viewpoints on a mesh without rooms; up and down
    every staircase) from the simulator."""
    from aerrnav.agent.record import record_sequence
    from aerrnav.datasets.depth_noise import DepthNoise
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.mesh_scene import load_scene
    from aerrnav.datasets.simulator import SimConfig
    from aerrnav.datasets.survey import SurveyConfig

    loaded = load_scene(scene) if scene else generate_house(seed, HouseConfig(n_floors=_floor_range(floors)))
    try:
        sim = SimConfig(width_px=width, height_px=height, depth_noise=DepthNoise(enabled=depth_noise))
        recorded = record_sequence(loaded, out, sim,
                                   SurveyConfig(max_steps=steps, seed=seed, laps=laps), seed)
    except FileExistsError as error:
        _fail(str(error))
    typer.echo(f"{recorded.frames} frames in {out}")


@app.command("map")
def map_command(
    sequence: Annotated[Path, typer.Argument(help="Sequence folder (rgb.txt, depth.txt, optional groundtruth.txt).")],
    out: Annotated[Path, typer.Option(help="Output folder for the map products.")] = Path("out/map"),
    odometry: Annotated[Optional[str], typer.Option(  # noqa: UP045
        metavar="METHOD", help="Estimate poses even where ground truth exists: rgbd (the default for frames "
                               "without poses), model (frame-to-model against a TSDF) or kiss_icp.")] = None,
    limit: Annotated[Optional[int], typer.Option(min=1, help="Map only the first N frames.")] = None,  # noqa: UP045
    config: ConfigOpt = None,
    loop_closure: Annotated[bool, typer.Option(
        help="With odometry: detect revisits and optimise a pose graph (mapping3d/loop_closure.py), then "
             "fuse the frames at the optimised poses.")] = False,
) -> None:
    """Map an RGB-D sequence: TSDF mesh and cloud, floors, stairs, doors, per-floor layers, trajectory."""
    from aerrnav.agent.config import load_config, save_config
    from aerrnav.mapping3d.batch_map import map_sequence
    from aerrnav.mapping3d.mapper import MapperConfig
    from aerrnav.mapping3d.pose_tracking import ODOMETRY_METHODS

    if odometry is not None and odometry not in ODOMETRY_METHODS:
        _fail(f"--odometry {odometry!r}: choose one of {', '.join(ODOMETRY_METHODS)}")
    mapper_config = load_config(MapperConfig, config)
    if odometry is not None:  # a handheld or pose-free sequence: no agent height to place the camera on a floor
        mapper_config = mapper_config.model_copy(update={"camera_height_m": None})
    out.mkdir(parents=True, exist_ok=True)
    save_config(mapper_config, out / "mapper_config.yaml")
    loop_config = None
    if loop_closure:
        from aerrnav.mapping3d.loop_closure import LoopClosureConfig

        loop_config = LoopClosureConfig()
        save_config(loop_config, out / "loop_closure_config.yaml")
    run = map_sequence(sequence, out, mapper_config, odometry=odometry,  # checked above
                       show_progress=sys.stderr.isatty(), limit=limit, loop_closure=loop_config)
    ate = f", {run.odometry} odometry ATE {run.ate_rmse_m:.3f} m" if run.ate_rmse_m is not None else ""
    if run.loops_found is not None:
        ate += f", {run.loops_kept} of {run.loops_found} loops kept"
    typer.echo(f"{run.frames_used}/{run.frames} frames: {run.floors} floors, {run.stairs} stairs, {run.doors} doors{ate}")
    typer.echo(f"map in {out.resolve()}")


@app.command("view")
def view_command(
    map_dir: Annotated[Path, typer.Argument(help="A folder written by `aerr-nav map`.")],
    png: Annotated[Optional[Path], typer.Option(help="Write a PNG instead of opening a window.")] = None,  # noqa: UP045
) -> None:
    """Look at a map: an Open3D window where a display exists, else (or with --png) a picture."""
    from aerrnav.mapping3d.export import load_map_for_view
    from aerrnav.mapping3d.view import BUILDING_CUTAWAY, has_display, view

    data = load_map_for_view(map_dir)
    target = png if png is not None or has_display() else map_dir / "view.png"
    written = view(**data, config=BUILDING_CUTAWAY, out_png=target)
    typer.echo(str(written) if written else "closed")


@app.command("report")
def report(
    run_dirs: Annotated[list[Path], typer.Argument(help="Run folders written by `aerr-nav run` (one method each).")],
    out: Annotated[Optional[Path], typer.Option(help="Report folder; default: <first run folder>/report.")] = None,  # noqa: UP045
    distance_bins: Annotated[str, typer.Option(help="Lower edges of the start-distance bins (m), comma-separated.")] = "0,3,6,10,15",
) -> None:
    """Compare runs: SR/SPL/SoftSPL/DTS per method, per category, intra/inter-floor, by distance, failures; Markdown, CSV, JSON, PNGs."""
    from aerrnav.agent.report import REPORT_DIR, build_report, load_runs, parse_distance_edges, write_report
    from aerrnav.agent.report_markdown import method_table

    edges_m = parse_distance_edges(distance_bins)
    figures = build_report(load_runs(run_dirs), edges_m)
    markdown_path = write_report(figures, out if out is not None else run_dirs[0] / REPORT_DIR)
    typer.echo(method_table(figures))
    typer.echo(str(markdown_path))


@app.command("demo")
def demo(
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/demo"),
    seed: Annotated[int, typer.Option(help="House and episode seed.")] = 0,
    episodes_count: Annotated[int, typer.Option("--episodes", min=1, help="Episodes to run.")] = 6,
    video: Annotated[int, typer.Option(min=0, help="Episodes of the AERR agent to film.")] = 1,
) -> None:
    """A 2-floor house and its episodes; the AERR agent and the nearest-frontier baseline; results, video, report."""
    from aerrnav.agent.demo import run_demo

    typer.echo(run_demo(out, seed, episodes_count, video))
    typer.echo(f"results, video, report and pictures in {out.resolve()}")
