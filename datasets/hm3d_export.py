"""Write a scene and its episodes in HM3D's on-disk layout, as Habitat's data folders hold them.

    <root>/scene_datasets/hm3d/<split>/<NNNNN>-<name>/<name>.glb           y up, vertex colours
    <root>/scene_datasets/hm3d/<split>/<NNNNN>-<name>/<name>.semantic.glb  instance colours
    <root>/scene_datasets/hm3d/<split>/<NNNNN>-<name>/<name>.semantic.txt  id,RRGGBB,"name",region
    <root>/datasets/objectnav/hm3d/v1/<split>/<split>.json.gz              category maps
    <root>/datasets/objectnav/hm3d/v1/<split>/content/<name>.json.gz       episodes, goals

Episodes are written as the official files are: `scene_id` is
`hm3d/<split>/<NNNNN>-<name>/<name>.basis.glb` (the basis file is not written; scene lookup
falls back to the plain `.glb` beside it) and `info` holds only Habitat's keys (no floors).
`aerr-nav run --episodes <root>/datasets/objectnav/hm3d/v1/val/val.json.gz --scenes <root>`
runs them. Used by tests/test_hm3d_layout.py on a generated 2-floor house; nothing here
needs real HM3D data. Raw names follow HM3D's spelling where it differs from ours ("tv" for
tv_monitor), so that loading goes through the category aliases.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from aerrnav.datasets.episode import Episode, EpisodeSet
from aerrnav.datasets.furniture import HM3D_CATEGORIES
from aerrnav.datasets.glb import write_glb
from aerrnav.datasets.habitat_io import save_episode_set
from aerrnav.datasets.hm3d_semantics import SEMANTIC_TXT_HEADER
from aerrnav.datasets.scene import Scene
from aerrnav.mapping3d.frames import points_hab_from_world
from numpy.typing import NDArray

RAW_NAMES = {"tv_monitor": "tv", "plant": "potted plant"}  # our category -> an HM3D raw name
SCENE_DATASET_CONFIG = "./data/scene_datasets/hm3d/hm3d_annotated_basis.scene_dataset_config.json"


@dataclass(frozen=True)
class Hm3dLayout:
    """Where an export went: the data root (`--scenes`), the scene files and the episode split file."""

    root: Path
    scene_id: str
    glb: Path
    semantic_glb: Path
    semantic_txt: Path
    episodes: Path | None


def instance_color(instance_id: int) -> tuple[int, int, int]:
    """A distinct colour per id (a bijection of 1..2^24-1 onto colours other than black)."""
    packed = (int(instance_id) * 0x9E3779) % (1 << 24)  # odd multiplier: one colour per id
    return (packed >> 16) & 255, (packed >> 8) & 255, packed & 255


def raw_name(category: str) -> str:
    """An HM3D-style raw name of one of our categories ("tv_monitor" -> "tv", "door_frame" -> "door frame")."""
    return RAW_NAMES.get(category, category.replace("_", " "))


def split_by_key(triangles: NDArray[np.int32], key: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """Unshare vertices so that each carries one per-triangle `key` (M,): (source vertex per new
    vertex, new triangles). Corners of triangles with the same key keep sharing vertices."""
    corner_keys = np.stack([triangles.reshape(-1).astype(np.int64), np.repeat(key, 3)], axis=1)
    pairs, inverse = np.unique(corner_keys, axis=0, return_inverse=True)
    return pairs[:, 0], inverse.reshape(-1, 3).astype(np.int32)


def _packed(rgb: NDArray[np.uint8]) -> NDArray[np.int64]:
    rgb = rgb.astype(np.int64)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


def write_scene_files(scene: Scene, scene_dir: Path, name: str) -> tuple[Path, Path, Path]:
    """`<name>.glb` (per-triangle colours as vertex colours), `<name>.semantic.glb` and `.semantic.txt`."""
    vertices_hab = points_hab_from_world(scene.vertices_world)
    colors = scene.colors_per_triangle()
    source, tris = split_by_key(scene.triangles, _packed(colors))
    vertex_colors = np.zeros((len(source), 3), np.uint8)
    vertex_colors[tris.reshape(-1)] = np.repeat(colors, 3, axis=0)
    glb = write_glb(scene_dir / f"{name}.glb", vertices_hab[source], tris, vertex_colors)
    ids = scene.triangle_instance_ids.astype(np.int64)
    source, tris = split_by_key(scene.triangles, ids)
    id_colors = np.array([instance_color(i) if i > 0 else (0, 0, 0) for i in range(int(ids.max(initial=0)) + 1)],
                         np.uint8)
    sem_colors = np.zeros((len(source), 3), np.uint8)
    sem_colors[tris.reshape(-1)] = id_colors[np.repeat(ids, 3)]
    semantic_glb = write_glb(scene_dir / f"{name}.semantic.glb", vertices_hab[source], tris, sem_colors)
    lines = [SEMANTIC_TXT_HEADER]
    for instance_id, info in sorted(scene.instances.items()):
        r, g, b = instance_color(instance_id)
        region = -1 if info.room_id is None else info.room_id
        lines.append(f'{instance_id},{r:02X}{g:02X}{b:02X},"{raw_name(info.category)}",{region}')
    semantic_txt = scene_dir / f"{name}.semantic.txt"
    semantic_txt.write_text("\n".join(lines) + "\n")
    return glb, semantic_glb, semantic_txt


def official_episode(episode: Episode, scene_id: str) -> Episode:
    """An episode as the official files hold it: this scene id, no floor fields."""
    goals = tuple(dataclasses.replace(g, floor=None) for g in episode.goals)
    return dataclasses.replace(episode, scene_id=scene_id, scene_dataset_config=SCENE_DATASET_CONFIG, goals=goals,
                               start_floor=None, goal_floor=None, inter_floor=None)


def export_hm3d_scene(scene: Scene, root: str | Path, split: str = "val", index: int = 0,
                      name: str | None = None) -> Hm3dLayout:
    """Write `scene`'s three files under `root` in HM3D layout; the layout's `scene_id` is what
    episodes on it name (module docstring)."""
    name = (name or scene.name).replace(".", "_")
    folder = f"{index:05d}-{name}"
    scene_dir = Path(root) / "scene_datasets" / "hm3d" / split / folder
    scene_dir.mkdir(parents=True, exist_ok=True)
    glb, semantic_glb, semantic_txt = write_scene_files(scene, scene_dir, name)
    return Hm3dLayout(Path(root), f"hm3d/{split}/{folder}/{name}.basis.glb", glb, semantic_glb, semantic_txt, None)


def export_hm3d_episodes(episodes: list[Episode], root: str | Path, split: str = "val") -> Path:
    """Write episodes (their `scene_id`s already the layout's, see `official_episode`) as the split file
    and one shard per scene; the category maps are HM3D's six, then any other category. Returns the
    split file."""
    categories = list(HM3D_CATEGORIES) + sorted({e.object_category for e in episodes} - set(HM3D_CATEGORIES))
    category_map = {c: i for i, c in enumerate(categories)}
    split_path = Path(root) / "datasets" / "objectnav" / "hm3d" / "v1" / split / f"{split}.json.gz"
    save_episode_set(EpisodeSet(list(episodes), category_map, dict(category_map)), split_path,
                     remove_stale_shards=True)
    return split_path


def export_hm3d_layout(scene: Scene, episodes: list[Episode], root: str | Path, split: str = "val",
                       index: int = 0, name: str | None = None) -> Hm3dLayout:
    """One scene and its episodes (in our frame, any scene id) under `root` in HM3D layout."""
    layout = export_hm3d_scene(scene, root, split, index, name)
    if not episodes:
        return layout
    split_path = export_hm3d_episodes([official_episode(e, layout.scene_id) for e in episodes], root, split)
    return dataclasses.replace(layout, episodes=split_path)
