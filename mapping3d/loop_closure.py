"""Loop closure and pose-graph optimisation for frame-to-frame odometry (issue 19).

Frame-to-frame odometry keeps every frame's error in every later pose. Places seen again
(a room re-entered, a corridor walked back, a turn of 360 deg) tie the trajectory to itself;
an Open3D pose graph over fragments spreads the accumulated error over the path between.

Per frame (`LoopClosure.add_frame`):

    fragment.add(frame_cloud(depth, K), T_odom)             # frames since the fragment's anchor
    if fragment_done(fragment):                             # enough frames, or moved far enough
        node = graph.add(fragment, odometry edge to the last node)  # its tilt trusted (level camera)
        for j in loop_candidates(node positions, node):     # earlier, near the current estimate
            edge = verify_loop(cloud_node, cloud_j, guess)  # ICP (FPFH + RANSAC where that fails),
                                                            # scored on pairs whose normals agree
        if an edge was added: optimise(graph)               # Levenberg-Marquardt + line process
    return corrected pose of the frame

Nodes are fragments, not frames: Open3D's global optimisation solves a dense system over
all nodes (0.3 s for 600 nodes, ~n^2.5), so a node per frame would not scale to long
surveys. A fragment is `fragment_frames` consecutive frames fused into its first (anchor)
camera's frame with the odometry's relative poses, which are good over a few frames; the
fused cloud sees more than one 79 deg view, so its registration is better constrained.
A frame's pose after optimisation is its anchor's optimised pose times its odometry pose
relative to the anchor.

Frames: camera frame of frames.py (OpenCV, metres); `T_world_cam` camera-to-world. Open3D's
pose-graph convention: node pose = T_world_anchor; an edge (source s, target t) holds
T_t_s, the transform taking source-anchor points into the target anchor's frame, and its
information matrix in the target frame, ordered (rotation, translation).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from aerrnav.mapping3d.odometry import points_cam_from_depth
from aerrnav.mapping3d.trajectory import rotation_angle_deg
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:  # open3d is heavy: imported where it is used
    import open3d as o3d

FloatArray = NDArray[np.float64]
InformationKind = Literal["point_to_plane", "point_to_point"]
GlobalInputs = tuple["o3d.pipelines.registration.Feature", "o3d.geometry.PointCloud",
                     "o3d.pipelines.registration.Feature"]  # source FPFH, target sparse cloud, target FPFH

log = logging.getLogger(__name__)


class LoopClosureConfig(BaseModel):
    """Settings of `LoopClosure` (defaults: indoor RGB-D at 160x120 to 640x480, depth up to 5 m)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    fragment_frames: int = Field(default=8, ge=1, description="Frames fused into one pose-graph node (count).")
    fragment_max_translation_m: float = Field(
        default=1.0, gt=0, description="A fragment also ends once the camera moved this far from its anchor (m).")
    depth_stride_px: int = Field(default=2, ge=1, description="Back-project every n-th pixel (px).")
    min_depth_m: float = Field(default=0.3, ge=0, description="Nearer depth is ignored (m).")
    max_depth_m: float = Field(default=4.0, gt=0, description="Farther depth is ignored (noisier, sparser) (m).")
    voxel_size_m: float = Field(
        default=0.06, gt=0, description="Fragment clouds registered onto others are down-sampled to this (m).")
    target_voxel_m: float = Field(
        default=0.035, gt=0,
        description="Fragment clouds registered onto are down-sampled to this, finer: two clouds sampled on "
                    "the same coarse voxel lattice can slide into alignment of their samples instead of "
                    "their surfaces (seen on single frames at 5 cm voxels) (m).")
    min_fragment_points: int = Field(
        default=300, ge=10, description="A fragment with fewer points is not searched for loops (count).")
    candidate_radius_m: float = Field(
        default=3.0, gt=0,
        description="Loop candidates: earlier nodes whose cloud's centroid, at the current estimate, is this "
                    "near the new node's (m).")
    candidate_radius_per_m: float = Field(
        default=0.05, ge=0,
        description="The radius grows by this per metre walked since the candidate (drift allowance) (m per m).")
    min_gap_nodes: int = Field(
        default=3, ge=1, description="Nodes this recent are not loop candidates (odometry links them) (count).")
    max_prechecks: int = Field(default=8, ge=1, description="Nearest candidates whose overlap is checked (count).")
    overlap_voxel_m: float = Field(default=0.2, gt=0, description="Voxel of the clouds the overlap check uses (m).")
    min_overlap: float = Field(
        default=0.25, ge=0, le=1,
        description="A candidate is verified only if this fraction of the new node's coarse cloud, at the "
                    "estimated relative pose, lies within two overlap voxels of the candidate's (fraction).")
    max_candidates: int = Field(default=3, ge=1, description="Best-overlapping candidates verified per node (count).")
    icp_distances_m: tuple[float, ...] = Field(
        default=(0.15, 0.04),
        description="Point-to-plane ICP correspondence distances, coarse to fine, from the estimated relative "
                    "pose (m).")
    icp_iterations: int = Field(default=30, ge=1, description="ICP iterations per distance (count).")
    icp_tukey_ratio: float | None = Field(
        default=None, gt=0,
        description="Tukey robust kernel of width this times each ICP distance (None: plain least squares) "
                    "(factor).")
    global_registration: bool = Field(
        default=False,
        description="Where ICP from the estimate fails, try FPFH + RANSAC global registration, then ICP. Off: "
                    "in generated houses RANSAC finds aliased fits (walls slid 0.15-0.3 m along themselves) "
                    "that score above the true one, and it costs seconds a node.")
    fpfh_radius_m: float = Field(default=0.25, gt=0, description="FPFH feature radius (m).")
    ransac_distance_m: float = Field(default=0.08, gt=0, description="RANSAC inlier distance (m).")
    ransac_iterations: int = Field(default=100_000, ge=1, description="RANSAC iterations at most (count).")
    ransac_confidence: float = Field(default=0.999, gt=0, lt=1, description="RANSAC stopping confidence.")
    min_fitness: float = Field(
        default=0.3, ge=0, le=1,
        description="A loop needs this fraction of the source fragment's points within the finest ICP "
                    "distance of the target's (fraction).")
    max_rmse_m: float = Field(default=0.03, gt=0, description="...and their RMS distance at most this (m).")
    normal_min_dot: float | None = Field(
        default=0.5, ge=-1, le=1,
        description="A matched pair counts (fitness, RMSE, constraint, information) only where the source's "
                    "normal, turned into the target frame, and the target's agree to this cosine; both face their "
                    "anchor cameras. None: every pair counts. Addresses loops slid by a wall's thickness along its "
                    "normal: ICP matches a wall's face seen from one room with its other face seen from the next.")
    min_constraint: float = Field(
        default=0.02, ge=0,
        description="...and point-to-plane geometry that pins every direction: the smallest eigenvalue of the "
                    "normalised translation Hessian (mean of (n.d)^2 over unit directions d, 1/3 for a "
                    "cloud with normals spread evenly), so a corridor or one wall gives no loop (fraction).")
    max_correction_m: float = Field(
        default=0.5, gt=0,
        description="A loop that moves the source this far from its estimate is kept only if it also is "
                    "within the drift allowance (candidate_radius_per_m times the path between) (m).")
    information: InformationKind = Field(
        default="point_to_plane",
        description="Edge information matrices: point_to_plane (a direction no matched surface pins, such as "
                    "a corridor's axis, is left free for loops to correct) or Open3D's point_to_point.")
    information_floor: float = Field(
        default=1.0, ge=0,
        description="Added to every odometry edge's information diagonal: the least weight of a motion the "
                    "clouds do not pin (1 / (rad^2 or m^2)).")
    level_information: float = Field(
        default=1000.0, ge=0,
        description="Added to every odometry edge's rotation information about the world's horizontal axes "
                    "(1 / rad^2; 0: none): a ground robot's odometry keeps the camera's roll and pitch (its level "
                    "prior), so the edge's tilt is trusted beyond what its clouds pin. Addresses floors drifting "
                    "up or down across a survey: the optimiser tilted fragments to absorb corrections elsewhere.")
    odometry_information_scale: float = Field(
        default=1.0, gt=0,
        description="Odometry edges' information: this times their fragments' overlap information (point-to-"
                    "point, Open3D's), so loops and odometry weigh by what the clouds constrain (factor).")
    optimisation_distance_m: float = Field(
        default=0.1, gt=0,
        description="Open3D's max_correspondence_distance of the line process: a loop edge whose residual is "
                    "well beyond this is pruned as an outlier (m).")
    edge_prune_threshold: float = Field(
        default=0.25, ge=0, le=1, description="Loop edges whose line-process weight ends below this are removed.")
    preference_loop_closure: float = Field(
        default=1.0, gt=0, description="Open3D's weight of loop edges against odometry edges (factor).")


@dataclass
class Fragment:
    """Frames fused into their first (anchor) camera's frame; `T_odom_anchor` is the anchor's odometry pose."""

    first_frame: int
    T_odom_anchor: FloatArray
    points_anchor: list[FloatArray] = field(default_factory=list)
    frames: int = 0
    T_anchor_last: FloatArray = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True)
class LoopEdge:
    """A verified loop: `T_target_source` takes source-anchor points into the target anchor's frame."""

    source: int
    target: int
    T_target_source: FloatArray
    information: FloatArray
    fitness: float
    rmse_m: float
    constraint: float


# -- pure steps -----------------------------------------------------------------------------


def depth_points_cam(depth_m: NDArray[np.floating], K: FloatArray, stride_px: int, min_depth_m: float,
                     max_depth_m: float) -> FloatArray:
    """(N, 3) camera-frame points of every `stride_px`-th pixel with planar depth in [min, max] (m)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    in_range = np.isfinite(depth) & (depth >= min_depth_m) & (depth <= max_depth_m)
    return points_cam_from_depth(np.where(in_range, depth, 0.0), K, stride_px)


def transform_points(T: FloatArray, points: FloatArray) -> FloatArray:
    """Points (N, 3) moved by the 4x4 `T`."""
    return np.asarray(points @ T[:3, :3].T + T[:3, 3], dtype=float)


def path_lengths_m(positions: FloatArray) -> FloatArray:
    """(N,) distance walked from the first to each of the positions (N, 3) (m)."""
    steps = np.linalg.norm(np.diff(np.asarray(positions, dtype=float), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def loop_candidates(positions: FloatArray, walked_m: FloatArray, config: LoopClosureConfig) -> list[int]:
    """Indices of earlier nodes near the last of `positions` (N, 3; estimated cloud centroids, m),
    nearest first: at least `min_gap_nodes` back, within `candidate_radius_m` plus
    `candidate_radius_per_m` per metre walked since (`walked_m` (N,), m), at most
    `max_prechecks`."""
    n = len(positions)
    last = n - 1
    if n <= config.min_gap_nodes:
        return []
    earlier = np.arange(0, last - config.min_gap_nodes + 1)
    distance = np.linalg.norm(positions[earlier] - positions[last], axis=1)
    radius = config.candidate_radius_m + config.candidate_radius_per_m * (walked_m[last] - walked_m[earlier])
    near = earlier[distance <= radius]
    order = np.argsort(distance[distance <= radius], kind="stable")
    return [int(i) for i in near[order][: config.max_prechecks]]


def translation_constraint(points: FloatArray, normals: FloatArray) -> float:
    """Smallest eigenvalue of the mean of n n^T over the unit normals `normals` (N, 3) of
    matched points: 0 when some direction moves no point off its plane (one wall, a corridor's
    floor and walls), 1/3 for normals spread evenly. `points` are unused but for the count."""
    if len(points) == 0:
        return 0.0
    n = np.asarray(normals, dtype=float)
    return float(np.linalg.eigvalsh(n.T @ n / len(n))[0])


def relative_pose(T_world_target: FloatArray, T_world_source: FloatArray) -> FloatArray:
    """T_target_source = T_world_target^-1 T_world_source."""
    return np.asarray(np.linalg.inv(T_world_target) @ T_world_source, dtype=float)


# -- Open3D steps ---------------------------------------------------------------------------


def fragment_cloud(points_anchor: FloatArray, voxel_m: float) -> o3d.geometry.PointCloud:
    """An Open3D cloud of `points_anchor` (N, 3) down-sampled to `voxel_m`, with normals facing the
    anchor camera."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points_anchor, dtype=float)))
    cloud = cloud.voxel_down_sample(voxel_m)
    if len(cloud.points) == 0:
        return cloud
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=max(2.5 * voxel_m, 0.08), max_nn=30))
    cloud.orient_normals_towards_camera_location(np.zeros(3))
    return cloud


def fpfh_features(cloud: o3d.geometry.PointCloud, config: LoopClosureConfig) -> o3d.pipelines.registration.Feature:
    """FPFH features of `cloud` (which has normals)."""
    import open3d as o3d

    return o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=config.fpfh_radius_m, max_nn=100),
        list(range(len(cloud.points))))


def refine_icp(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, guess: FloatArray,
               config: LoopClosureConfig) -> FloatArray:
    """T_target_source by point-to-plane ICP of `source` onto `target` from `guess`.

    Each schedule of `icp_distances_m` that ends at the finest distance (the finest alone, then
    from the next coarser on, ...) runs from `guess`; the result with the most source points
    within the finest distance wins, the finer schedule on ties. A coarse stage is needed
    where the guess is off by more than the finest distance, but where it is not, the coarse
    stage's wrong pairings (a wall with the one beside it) can pull the result ~0.1 m away,
    which the fine stages then do not undo."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    distances = config.icp_distances_m
    best_T, best_fitness = np.asarray(guess, dtype=float), -1.0
    for first in range(len(distances) - 1, -1, -1):
        T = np.asarray(guess, dtype=float)
        for distance_m in distances[first:]:
            estimation = (reg.TransformationEstimationPointToPlane() if config.icp_tukey_ratio is None else
                          reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=config.icp_tukey_ratio * distance_m)))
            result = reg.registration_icp(source, target, distance_m, T, estimation,
                                          reg.ICPConvergenceCriteria(max_iteration=config.icp_iterations))
            T = np.asarray(result.transformation, dtype=float)
        if result.fitness > best_fitness + 1e-9:
            best_T, best_fitness = T, float(result.fitness)
    return best_T


def global_guess(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud,
                 source_fpfh: o3d.pipelines.registration.Feature, target_fpfh: o3d.pipelines.registration.Feature,
                 config: LoopClosureConfig, seed: int = 0) -> FloatArray:
    """T_target_source from FPFH matching and RANSAC (Open3D), seeded for reproducibility."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    checkers = [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                reg.CorrespondenceCheckerBasedOnDistance(config.ransac_distance_m)]
    result = reg.registration_ransac_based_on_feature_matching(
        source, target, source_fpfh, target_fpfh, True, config.ransac_distance_m,
        reg.TransformationEstimationPointToPoint(False), 3, checkers,
        reg.RANSACConvergenceCriteria(config.ransac_iterations, config.ransac_confidence))
    return np.asarray(result.transformation, dtype=float)


def matched_pairs(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T_target_source: FloatArray,
                  distance_m: float, normal_min_dot: float | None = None) -> NDArray[np.int64]:
    """(M, 2) (source, target) point indices matched within `distance_m` with `source` moved by
    T_target_source; with `normal_min_dot`, only pairs whose normals (both clouds have them) agree
    to that cosine, the source's turned into the target frame."""
    import open3d as o3d

    evaluation = o3d.pipelines.registration.evaluate_registration(source, target, distance_m, T_target_source)
    pairs = np.asarray(evaluation.correspondence_set, dtype=np.int64).reshape(-1, 2)
    if normal_min_dot is None or len(pairs) == 0:
        return pairs
    normals_source = np.asarray(source.normals)[pairs[:, 0]] @ np.asarray(T_target_source)[:3, :3].T
    agree = (normals_source * np.asarray(target.normals)[pairs[:, 1]]).sum(axis=1) >= normal_min_dot
    return pairs[agree]


def score_alignment(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T_target_source: FloatArray,
                    distance_m: float, normal_min_dot: float | None = None) -> tuple[float, float, float]:
    """(fitness, inlier RMSE m, translation constraint) of `source` moved by T_target_source onto
    `target` (with normals) at correspondence distance `distance_m`, over the pairs `matched_pairs`
    keeps."""
    pairs = matched_pairs(source, target, T_target_source, distance_m, normal_min_dot)
    if len(pairs) == 0:
        return 0.0, float("inf"), 0.0
    moved = transform_points(np.asarray(T_target_source, dtype=float), np.asarray(source.points)[pairs[:, 0]])
    rmse_m = float(np.sqrt(np.mean(np.sum((moved - np.asarray(target.points)[pairs[:, 1]]) ** 2, axis=1))))
    normals = np.asarray(target.normals)[pairs[:, 1]]
    return len(pairs) / len(source.points), rmse_m, translation_constraint(moved, normals)


def overlap_fraction(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T_target_source: FloatArray,
                     distance_m: float) -> float:
    """Fraction of `source` within `distance_m` of `target` when moved by T_target_source."""
    import open3d as o3d

    if len(source.points) == 0 or len(target.points) == 0:
        return 0.0
    return float(o3d.pipelines.registration.evaluate_registration(source, target, distance_m, T_target_source).fitness)


def verify_loop(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, guess: FloatArray,
                config: LoopClosureConfig, features: GlobalInputs | None = None,
                max_correction_m: float | None = None) -> tuple[FloatArray, float, float, float] | None:
    """A verified T_target_source of `source` onto `target` (Open3D clouds with normals) with its
    (fitness, RMSE m, constraint), or None.

    ICP from `guess` (the estimated relative pose) first; where that fails the thresholds and
    `features` (source FPFH, the target's sparse cloud and its FPFH) are given, FPFH + RANSAC
    then ICP. A result moved more
    than `max_correction_m` from `guess` (None: no limit) is refused."""
    if len(source.points) == 0 or len(target.points) == 0:
        return None
    fine_m = config.icp_distances_m[-1]
    tries = [np.asarray(guess, dtype=float)]
    if config.global_registration and features is not None:
        tries.append(np.empty((0, 4, 4)))  # computed only if the first fails
    for attempt, start in enumerate(tries):
        if attempt == 1:
            assert features is not None
            start = global_guess(source, features[1], features[0], features[2], config)
        T = refine_icp(source, target, start, config)
        fitness, rmse_m, constraint = score_alignment(source, target, T, fine_m, config.normal_min_dot)
        correction_m = float(np.linalg.norm(transform_points(np.linalg.inv(guess) @ T,
                                                             np.asarray(source.points)) - np.asarray(source.points),
                                            axis=1).mean())
        ok = fitness >= config.min_fitness and rmse_m <= config.max_rmse_m and constraint >= config.min_constraint
        if ok and (max_correction_m is None or correction_m <= max_correction_m):
            return T, fitness, rmse_m, constraint
        log.debug("loop try %d refused: fitness %.2f, rmse %.3f m, constraint %.3f, correction %.2f m", attempt,
                  fitness, rmse_m, constraint, correction_m)
    return None


def information(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T_target_source: FloatArray,
                distance_m: float, kind: InformationKind = "point_to_plane",
                normal_min_dot: float | None = None) -> FloatArray:
    """6x6 information matrix of the alignment of `source` onto `target` (with normals) at
    T_target_source, in the target frame, ordered (rotation, translation) as Open3D's pose graph.

    point_to_point: Open3D's `get_information_matrix_from_point_clouds` (every matched point pins
    all three translations). point_to_plane: sum of J^T J with J = [q x n, n] over matched
    target points q and normals n: a direction along which no matched surface turns (a
    corridor's axis, a wall's plane) gets no information, so the pose graph moves such an
    edge first."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    if kind == "point_to_point":
        return np.asarray(reg.get_information_matrix_from_point_clouds(source, target, distance_m, T_target_source),
                          dtype=float)
    pairs = matched_pairs(source, target, T_target_source, distance_m, normal_min_dot)
    if len(pairs) == 0:
        return np.zeros((6, 6))
    q = np.asarray(target.points)[pairs[:, 1]]
    n = np.asarray(target.normals)[pairs[:, 1]]
    J = np.concatenate([np.cross(q, n), n], axis=1)
    return np.asarray(J.T @ J, dtype=float)


def odometry_edge_information(clouds_information: FloatArray, T_world_prev: FloatArray,
                              config: LoopClosureConfig) -> FloatArray:
    """An odometry edge's 6x6 information (rotation, translation; in the previous anchor's camera frame,
    whose pose is `T_world_prev`): its clouds' plus `information_floor` on every axis, plus
    `level_information` on the rotations about the world's horizontal axes."""
    info = np.asarray(clouds_information, dtype=float) + config.information_floor * np.eye(6)
    up = np.asarray(T_world_prev, dtype=float)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    info[:3, :3] += config.level_information * (np.eye(3) - np.outer(up, up))
    return info


def optimise_pose_graph(T_world_node: FloatArray, odometry: list[tuple[FloatArray, FloatArray]],
                        loops: list[LoopEdge], config: LoopClosureConfig) -> tuple[FloatArray, list[LoopEdge]]:
    """Optimised node poses (N, 4, 4) and the loop edges the line process kept.

    `odometry[k]` is (T_k_k+1, information) between consecutive nodes; node 0 stays fixed."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    graph = reg.PoseGraph()
    for T in T_world_node:
        graph.nodes.append(reg.PoseGraphNode(np.asarray(T, dtype=float)))
    for k, (T_k_next, info) in enumerate(odometry):
        graph.edges.append(reg.PoseGraphEdge(k + 1, k, T_k_next, info, uncertain=False))
    for edge in loops:
        graph.edges.append(reg.PoseGraphEdge(edge.source, edge.target, edge.T_target_source, edge.information,
                                             uncertain=True))
    option = reg.GlobalOptimizationOption(config.optimisation_distance_m, config.edge_prune_threshold,
                                          config.preference_loop_closure, 0)
    reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(),
                            reg.GlobalOptimizationConvergenceCriteria(), option)
    kept_pairs = {(e.source_node_id, e.target_node_id) for e in graph.edges if e.uncertain}
    kept = [edge for edge in loops if (edge.source, edge.target) in kept_pairs]
    return np.stack([np.asarray(node.pose, dtype=float) for node in graph.nodes]), kept


# -- the stateful loop closer ---------------------------------------------------------------


class LoopClosure:
    """Fragments, loop edges and the optimised pose graph over one odometry trajectory.

    Feed every frame in order with `add_frame(depth_m, K, T_odom)` (T_odom: the odometry's
    camera-to-world pose); it returns the frame's corrected pose. `finish()` closes the last
    fragment and returns every frame's corrected pose (N, 4, 4).

    Counters: `loops_found` (verified), `loops_kept` (kept by the line process at the last
    optimisation), `optimisations`.
    """

    def __init__(self, config: LoopClosureConfig | None = None) -> None:
        self.config = config or LoopClosureConfig()
        self.fragment: Fragment | None = None
        self.anchors_T_odom: list[FloatArray] = []  # per node: the anchor's odometry pose
        self.first_frames: list[int] = []  # per node: its first frame
        self.T_world_node: list[FloatArray] = []  # per node: current estimate
        self.clouds: list[o3d.geometry.PointCloud] = []  # per node: fine cloud (registration target)
        self.sources: list[o3d.geometry.PointCloud] = []  # per node: coarser cloud (registration source)
        self.coarse: list[o3d.geometry.PointCloud] = []  # per node: the overlap check's cloud
        self.centroids_anchor: list[FloatArray] = []  # per node: its cloud's centroid in the anchor frame
        self.features: list[o3d.pipelines.registration.Feature | None] = []
        self.odometry_edges: list[tuple[FloatArray, FloatArray]] = []
        self.loops: list[LoopEdge] = []
        self.T_odom_frames: list[FloatArray] = []
        self.loops_tried = 0
        self.loops_found = 0
        self.loops_kept = 0
        self.optimisations = 0

    def add_frame(self, depth_m: NDArray[np.floating], K: FloatArray, T_odom: FloatArray) -> FloatArray:
        """Add one frame; its corrected camera-to-world pose."""
        c = self.config
        T_odom = np.asarray(T_odom, dtype=float)
        index = len(self.T_odom_frames)
        self.T_odom_frames.append(T_odom)
        fragment = self.fragment
        if fragment is not None:
            T_anchor_cam = relative_pose(fragment.T_odom_anchor, T_odom)
            if fragment.frames >= c.fragment_frames or np.linalg.norm(
                    T_anchor_cam[:3, 3]) >= c.fragment_max_translation_m:
                self._close(fragment)
                fragment = None
        if fragment is None:
            fragment = self.fragment = Fragment(index, T_odom)
        T_anchor_cam = relative_pose(fragment.T_odom_anchor, T_odom)
        points = depth_points_cam(depth_m, np.asarray(K, dtype=float), c.depth_stride_px, c.min_depth_m,
                                  c.max_depth_m)
        fragment.points_anchor.append(transform_points(T_anchor_cam, points))
        fragment.frames += 1
        return self._correction() @ T_odom

    def finish(self) -> FloatArray:
        """Close the open fragment, optimise once more, and return all frames' corrected poses (N, 4, 4)."""
        if self.fragment is not None:
            self._close(self.fragment)
            self.fragment = None
        if self.loops:
            self._optimise()
        return self.corrected_poses()

    def corrected_poses(self) -> FloatArray:
        """(N, 4, 4) every frame's pose: its node's estimate times its odometry pose relative to the anchor."""
        node_of_frame = np.searchsorted(np.array(self.first_frames), np.arange(len(self.T_odom_frames)),
                                        side="right") - 1
        out = np.empty((len(self.T_odom_frames), 4, 4))
        for i, T_odom in enumerate(self.T_odom_frames):
            k = int(node_of_frame[i])
            if k < 0:
                out[i] = T_odom
            else:
                out[i] = self.T_world_node[k] @ relative_pose(self.anchors_T_odom[k], T_odom)
        return out

    def _correction(self) -> FloatArray:
        """T_world_odom of the latest node: maps odometry poses after it into the corrected world."""
        if not self.T_world_node:
            return np.eye(4)
        return np.asarray(self.T_world_node[-1] @ np.linalg.inv(self.anchors_T_odom[-1]), dtype=float)

    def _close(self, fragment: Fragment) -> None:
        """Make `fragment` a node, link it to the last by odometry, look for loops, optimise if any."""
        c = self.config
        points_anchor = np.concatenate(fragment.points_anchor)
        cloud = fragment_cloud(points_anchor, c.target_voxel_m)
        source = fragment_cloud(points_anchor, c.voxel_size_m)
        T_world_new = self._correction() @ fragment.T_odom_anchor
        k = len(self.T_world_node)
        if k > 0:
            T_prev_new = relative_pose(self.anchors_T_odom[-1], fragment.T_odom_anchor)
            info = c.odometry_information_scale * information(source, self.clouds[-1], T_prev_new,
                                                              c.icp_distances_m[-1], c.information, c.normal_min_dot)
            self.odometry_edges.append((T_prev_new, odometry_edge_information(info, self.anchors_T_odom[-1], c)))
        self.anchors_T_odom.append(fragment.T_odom_anchor)
        self.first_frames.append(fragment.first_frame)
        self.T_world_node.append(T_world_new)
        self.clouds.append(cloud)
        self.sources.append(source)
        self.coarse.append(source.voxel_down_sample(c.overlap_voxel_m))
        points = np.asarray(source.points)
        self.centroids_anchor.append(points.mean(axis=0) if len(points) else np.zeros(3))
        self.features.append(None)
        if len(source.points) < c.min_fragment_points:
            return
        centroids = np.array([transform_points(T, x[None])[0]
                              for T, x in zip(self.T_world_node, self.centroids_anchor, strict=True)])
        walked_m = path_lengths_m(np.array([T[:3, 3] for T in self.anchors_T_odom]))
        overlaps = []
        for j in loop_candidates(centroids, walked_m, c):
            if len(self.sources[j].points) < c.min_fragment_points:
                continue
            guess = relative_pose(self.T_world_node[j], T_world_new)
            overlap = overlap_fraction(self.coarse[k], self.coarse[j], guess, 2.0 * c.overlap_voxel_m)
            if overlap >= c.min_overlap:
                overlaps.append((overlap, j, guess))
        found = False
        for _, j, guess in sorted(overlaps, key=lambda o: -o[0])[: c.max_candidates]:
            allowance_m = max(c.max_correction_m, c.candidate_radius_per_m * (walked_m[k] - walked_m[j]))
            features = (self._features(k), self.sources[j], self._features(j)) if c.global_registration else None
            verified = verify_loop(source, self.clouds[j], guess, c, features, allowance_m)
            self.loops_tried += 1
            if verified is None:
                continue
            T_j_k, fitness, rmse_m, constraint = verified
            info = information(source, self.clouds[j], T_j_k, c.icp_distances_m[-1], c.information, c.normal_min_dot)
            self.loops.append(LoopEdge(k, j, T_j_k, info, fitness, rmse_m, constraint))
            self.loops_found += 1
            found = True
            log.debug("loop %d -> %d: fitness %.2f, rmse %.3f m, constraint %.3f", k, j, fitness, rmse_m,
                      constraint)
        if found:
            self._optimise()

    def _features(self, k: int) -> o3d.pipelines.registration.Feature:
        feature = self.features[k]
        if feature is None:
            feature = self.features[k] = fpfh_features(self.sources[k], self.config)
        return feature

    def _optimise(self) -> None:
        optimised, kept = optimise_pose_graph(np.array(self.T_world_node), self.odometry_edges, self.loops, self.config)
        self.T_world_node = list(optimised)
        self.loops_kept = len(kept)
        self.optimisations += 1


def rotation_between_deg(T_a: FloatArray, T_b: FloatArray) -> float:
    """Angle of the rotation between two poses (deg)."""
    return float(rotation_angle_deg((np.linalg.inv(T_a) @ T_b)[:3, :3]))


__all__ = [
    "Fragment",
    "LoopClosure",
    "LoopClosureConfig",
    "LoopEdge",
    "depth_points_cam",
    "fragment_cloud",
    "loop_candidates",
    "matched_pairs",
    "odometry_edge_information",
    "optimise_pose_graph",
    "overlap_fraction",
    "path_lengths_m",
    "relative_pose",
    "rotation_between_deg",
    "score_alignment",
    "translation_constraint",
    "verify_loop",
]
