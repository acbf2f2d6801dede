"""TSDF fusion of depth (+ colour) frames into an Open3D `VoxelBlockGrid`.

Each `integrate` touches only the voxel blocks inside the frame's truncation band
(`compute_unique_block_coordinates`), so its cost depends on the frame, not on the size of
the map already built. The legacy `ScalableTSDFVolume` is not used (it produced empty
output in the 0.20 wheel).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

log = logging.getLogger(__name__)


class TsdfConfig(BaseModel):
    """Voxel grid and integration parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    voxel_size_m: float = Field(default=0.05, gt=0, description="TSDF voxel edge (m).")
    block_resolution: int = Field(
        default=8, ge=4, le=32, description="Voxels per block edge; 8 keeps memory low for thin indoor surfaces."
    )
    initial_block_count: int = Field(default=20_000, ge=100, description="Blocks reserved up front (the hash map grows).")
    trunc_voxel_multiplier: float = Field(
        default=3.0, gt=1, description="Truncation distance in voxels (3 × 5 cm = 15 cm, thinner than a wall pair)."
    )
    depth_max_m: float = Field(default=5.0, gt=0, description="Depth beyond this is not fused (m).")
    device: str = Field(default="CPU:0", description="Open3D device, e.g. 'CPU:0' or 'CUDA:0'.")
    with_color: bool = Field(default=True, description="Fuse RGB as well as depth.")


class TsdfFusion:
    """A growing TSDF map in world coordinates (z up, metres)."""

    def __init__(self, config: TsdfConfig | None = None) -> None:
        import open3d as o3d
        import open3d.core as o3c

        self.config = config or TsdfConfig()
        self._o3d, self._o3c = o3d, o3c
        self.device = o3c.Device(self.config.device)
        names: tuple[str, ...] = ("tsdf", "weight", "color") if self.config.with_color else ("tsdf", "weight")
        dtypes = (o3c.float32,) * len(names)
        channels = (1, 1, 3)[: len(names)]
        self.grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=names, attr_dtypes=dtypes, attr_channels=channels,  # type: ignore[arg-type]  # open3d 0.20 stubs: SizeVector only
            voxel_size=self.config.voxel_size_m, block_resolution=self.config.block_resolution,
            block_count=self.config.initial_block_count, device=self.device,
        )
        self.frames_integrated = 0

    def integrate(self, depth_m: NDArray[np.float32], K: NDArray[np.float64], T_world_cam: NDArray[np.float64],
                  rgb: NDArray[np.uint8] | None = None) -> bool:
        """Fuse one frame: depth (H, W) metres, 0 = invalid; OpenCV K. False when nothing was fused.

        Open3D raises on a frame that touches no block, so frames without a valid pixel within
        `depth_max_m` are skipped here.
        """
        o3d, o3c = self._o3d, self._o3c
        c = self.config
        depth_mm = np.round(np.clip(depth_m, 0.0, c.depth_max_m) * 1000.0).astype(np.uint16)
        depth_mm[depth_m > c.depth_max_m] = 0
        if not depth_mm.any():
            return False
        # Open3D integrates (float32 m, float32 colour) or (uint16 depth, uint8 colour); the
        # second needs no colour conversion. Depth is kept to the millimetre.
        depth_image = o3d.t.geometry.Image(o3c.Tensor(depth_mm, device=self.device))
        intrinsic = o3c.Tensor(np.asarray(K, np.float64))
        extrinsic = o3c.Tensor(np.linalg.inv(np.asarray(T_world_cam, np.float64)))  # T_cam_world
        blocks = self.grid.compute_unique_block_coordinates(depth_image, intrinsic, extrinsic, 1000.0, c.depth_max_m,
                                                            c.trunc_voxel_multiplier)
        if c.with_color and rgb is not None:
            color = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(rgb, np.uint8), device=self.device))
            self.grid.integrate(blocks, depth_image, color, intrinsic, intrinsic, extrinsic,
                                1000.0, c.depth_max_m, c.trunc_voxel_multiplier)
        else:
            self.grid.integrate(blocks, depth_image, intrinsic, extrinsic, 1000.0, c.depth_max_m,
                                c.trunc_voxel_multiplier)
        self.frames_integrated += 1
        return True

    @property
    def n_blocks(self) -> int:
        return int(self.grid.hashmap().size())

    def point_cloud(self, weight_threshold: float = 1.0) -> tuple[NDArray[np.float64], NDArray[np.uint8] | None]:
        """Surface points (N, 3) world metres and their colours (N, 3) uint8 (None without colour)."""
        if self.frames_integrated == 0:
            return np.zeros((0, 3)), None
        pcd = self.grid.extract_point_cloud(weight_threshold=weight_threshold)
        return _points_and_colors(pcd)

    def mesh(self, weight_threshold: float = 1.0) -> Any:
        """The fused surface as a legacy `open3d.geometry.TriangleMesh` (world frame)."""
        if self.frames_integrated == 0:
            return self._o3d.geometry.TriangleMesh()
        return self.grid.extract_triangle_mesh(weight_threshold=weight_threshold).to_legacy()


def _points_and_colors(pcd: Any) -> tuple[NDArray[np.float64], NDArray[np.uint8] | None]:
    if "positions" not in pcd.point or pcd.point.positions.shape[0] == 0:
        return np.zeros((0, 3)), None
    points = pcd.point.positions.cpu().numpy().astype(np.float64)
    colors = None
    if "colors" in pcd.point:
        colors = (np.clip(pcd.point.colors.cpu().numpy(), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return points, colors
