"""Open3D raycasting of a scene: RGB (mesh colours, simple shading), planar depth, instance ids."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from aerrnav.datasets.scene import Scene
from aerrnav.mapping3d.frames import pixel_rays_cam
from numpy.typing import NDArray

# Light from above and slightly behind the camera, so walls of different orientation differ.
_LIGHT_DIR_WORLD = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])
_AMBIENT = 0.55


@dataclass
class RenderedFrame:
    rgb: NDArray[np.uint8]  # (H,W,3)
    depth_m: NDArray[np.float32]  # (H,W) planar depth, 0 = invalid
    semantic_ids: NDArray[np.int32]  # (H,W) instance ids, 0 = none


class SceneRaycaster:
    """Holds the Open3D scene and per-triangle lookup tables; renders pinhole views."""

    def __init__(self, scene: Scene) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.scene = scene
        self.raycasting = o3d.t.geometry.RaycastingScene()
        self.raycasting.add_triangles(
            o3d.core.Tensor(scene.vertices_world.astype(np.float32)),  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
            o3d.core.Tensor(scene.triangles.astype(np.uint32)),  # type: ignore[call-overload]  # open3d 0.20 stubs: no ndarray overload
        )
        # Per-triangle shaded colours, indexed by primitive id; the last row is the miss colour.
        v = scene.vertices_world[scene.triangles]
        normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(normals @ _LIGHT_DIR_WORLD)
        colors = scene.colors_per_triangle().astype(np.float32) * shade[:, None]
        self._shaded_rgb = np.vstack([np.clip(colors, 0, 255).astype(np.uint8), np.zeros((1, 3), np.uint8)])
        self._instance_ids = np.concatenate([scene.triangle_instance_ids.astype(np.int32), [0]])
        self._n_triangles = len(scene.triangles)
        self._rays_cam: NDArray[np.float32] | None = None
        self._rays_key: tuple[int, int, bytes] | None = None
        self._rays_buffer: NDArray[np.float32] | None = None

    def rays_world(self, K: NDArray[np.float64], T_world_cam: NDArray[np.float64], width: int, height: int) -> NDArray[np.float32]:
        """(H*W, 6) rays [origin, direction] in the world; direction has cam z = 1."""
        key = (width, height, K.tobytes())
        if self._rays_key != key:
            self._rays_cam = pixel_rays_cam(K, width, height).astype(np.float32)
            self._rays_buffer = np.empty((width * height, 6), np.float32)
            self._rays_key = key
        assert self._rays_cam is not None and self._rays_buffer is not None
        self._rays_buffer[:, :3] = T_world_cam[:3, 3]
        np.matmul(self._rays_cam, T_world_cam[:3, :3].T.astype(np.float32), out=self._rays_buffer[:, 3:])
        return self._rays_buffer

    def cast(self, rays_world: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
        """Bare cast: (t_hit, primitive index with misses mapped to the extra last row).

        The outputs are copied out of Open3D's tensors, which are then released: holding
        views on them makes the next cast markedly slower.
        """
        hits = self.raycasting.cast_rays(self._o3d.core.Tensor.from_numpy(rays_world))
        t_hit = hits["t_hit"].numpy().copy()
        prim = np.minimum(hits["primitive_ids"].numpy(), np.uint32(self._n_triangles))  # INVALID_ID -> miss row
        del hits
        return t_hit, prim

    def render(self, K: NDArray[np.float64], T_world_cam: NDArray[np.float64], width: int, height: int,
               min_depth_m: float, max_depth_m: float) -> RenderedFrame:
        rays = self.rays_world(K, T_world_cam, width, height)
        t_hit, prim = self.cast(rays)
        depth = t_hit.reshape(height, width)
        depth = np.where((depth >= min_depth_m) & (depth <= max_depth_m), depth, 0.0).astype(np.float32)
        rgb = np.take(self._shaded_rgb, prim, axis=0).reshape(height, width, 3)
        semantic = np.take(self._instance_ids, prim).reshape(height, width)
        return RenderedFrame(rgb, depth, semantic)
