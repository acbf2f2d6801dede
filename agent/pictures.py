"""Observation pictures: RGB, colour-mapped depth and semantic instance PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from aerrnav.datasets.env import Observation
from numpy.typing import NDArray


def depth_to_rgb(depth_m: NDArray[np.float32], max_depth_m: float = 5.0) -> NDArray[np.uint8]:
    """Turbo colour map of depth; invalid (0) pixels black."""
    import cv2

    scaled = np.clip(depth_m / max_depth_m * 255.0, 0, 255).astype(np.uint8)
    rgb: NDArray[np.uint8] = np.ascontiguousarray(cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)[:, :, ::-1])
    rgb[depth_m <= 0] = 0
    return rgb


def semantic_to_rgb(ids: NDArray[np.int32]) -> NDArray[np.uint8]:
    """A stable pseudo-random colour per instance id; id 0 black."""
    ids64 = ids.astype(np.uint64)
    hashed = (ids64 * np.uint64(2654435761)) & np.uint64(0xFFFFFF)
    rgb = np.stack([(hashed >> np.uint64(s)) & np.uint64(0xFF) for s in (16, 8, 0)], axis=-1).astype(np.uint8)
    rgb[ids == 0] = 0
    return rgb


def save_observation(observation: Observation, out_dir: Path, stem: str) -> list[Path]:
    """Write <stem>_rgb.png, <stem>_depth.png (and <stem>_semantic.png); returns the paths."""
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    images = {"rgb": observation.rgb, "depth": depth_to_rgb(observation.depth_m)}
    if observation.semantic_ids is not None:
        images["semantic"] = semantic_to_rgb(observation.semantic_ids)
    paths = []
    for name, image in images.items():
        path = out_dir / f"{stem}_{name}.png"
        cv2.imwrite(str(path), image[:, :, ::-1])
        paths.append(path)
    return paths
