"""ObjectNav episodes in our world frame (z up). Habitat's y-up files convert in habitat_io."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ViewPoint:
    """A navigable point near a goal object from which it is visible (world frame, m)."""

    xyz_world: tuple[float, float, float]
    yaw_rad: float = 0.0
    iou: float = 0.0


@dataclass(frozen=True)
class ObjectGoal:
    """One goal object instance and its view points."""

    object_id: int
    object_category: str
    position_world: tuple[float, float, float]
    view_points: tuple[ViewPoint, ...]
    object_name: str = ""
    floor: int | None = None


@dataclass(frozen=True)
class Episode:
    """One ObjectNav episode.

    `geodesic_distance_m` is start -> nearest view point at generation time (inf if
    unreachable); `start_floor`/`goal_floor` are floor indices (None when unknown, e.g.
    real HM3D files, until a run fills them in from the scene's floors); `inter_floor` is True
    when the start and the nearest goal view point are on different floors.
    `euclidean_distance_m` is NaN when the file gives none.
    """

    episode_id: str
    scene_id: str
    start_xyz_world: tuple[float, float, float]
    start_yaw_rad: float
    object_category: str
    goals: tuple[ObjectGoal, ...]
    geodesic_distance_m: float
    euclidean_distance_m: float
    closest_goal_object_id: int | None = None
    scene_dataset_config: str = ""
    start_floor: int | None = None
    goal_floor: int | None = None
    inter_floor: bool | None = None
    info_extra: dict[str, object] = field(default_factory=dict)


@dataclass
class EpisodeSet:
    """A split: its episodes plus the category maps of the split file."""

    episodes: list[Episode]
    category_to_task_category_id: dict[str, int]
    category_to_scene_annotation_category_id: dict[str, int]
