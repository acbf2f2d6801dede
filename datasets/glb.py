"""A minimal binary glTF 2.0 (`.glb`) writer: one triangle mesh, vertex colours, optionally one texture.

Open3D 0.20's own glTF writer produces files its reader (assimp) rejects (unaligned index
buffer views), so scenes in HM3D layout are written here. What is written: one node, one
mesh, one primitive (mode 4, triangles), float32 `POSITION`, uint32 indices, and when
given a `COLOR_0` (float32 RGB in [0, 1], linear as glTF says; c / 255 of the uint8
colours, so c round-trips exactly) and a `TEXCOORD_0` with one embedded image as the base
colour texture of the primitive's material. `basisu=True` references the image through the
`KHR_texture_basisu` extension, as HM3D's `.basis.glb` files do (for tests of readers that
cannot decode such textures). Coordinates are written as given: glTF is y up, so callers
convert from our z-up world first (`mapping3d.frames.points_hab_from_world`).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942
_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class _Buffer:
    """The binary chunk being assembled, with its buffer views and accessors."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []
        self.offset = 0

    def view(self, payload: bytes, target: int | None = None) -> int:
        entry: dict[str, Any] = {"buffer": 0, "byteOffset": self.offset, "byteLength": len(payload)}
        if target is not None:
            entry["target"] = target
        self.views.append(entry)
        padded = payload + b"\0" * (-len(payload) % 4)
        self.parts.append(padded)
        self.offset += len(padded)
        return len(self.views) - 1

    def accessor(self, array: NDArray[Any], component: int, kind: str, target: int, bounds: bool = False) -> int:
        entry: dict[str, Any] = {"bufferView": self.view(array.tobytes(), target), "componentType": component,
                                 "count": int(array.shape[0]), "type": kind}
        if bounds:  # glTF requires min/max on POSITION
            entry["min"], entry["max"] = array.min(axis=0).tolist(), array.max(axis=0).tolist()
        self.accessors.append(entry)
        return len(self.accessors) - 1


def write_glb(path: str | Path, vertices: NDArray[np.float64], triangles: NDArray[np.int32],
              vertex_colors: NDArray[np.uint8] | None = None, uvs: NDArray[np.float64] | None = None,
              image: bytes | None = None, image_mime: str = "image/png", basisu: bool = False) -> Path:
    """Write one mesh as `.glb`: (N,3) vertices, (M,3) triangles, (N,3) uint8 colours, (N,2) UVs
    (OpenGL convention, v up) and the encoded bytes of their texture image. Returns the path."""
    positions = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    buf = _Buffer()
    attributes = {"POSITION": buf.accessor(positions, _FLOAT, "VEC3", _ARRAY_BUFFER, bounds=True)}
    if vertex_colors is not None:
        colors = np.ascontiguousarray(np.asarray(vertex_colors).reshape(-1, 3) / 255.0, dtype=np.float32)
        attributes["COLOR_0"] = buf.accessor(colors, _FLOAT, "VEC3", _ARRAY_BUFFER)
    if uvs is not None:
        # glTF's v runs down the image; the OpenGL-style v given here runs up.
        flipped = np.column_stack([uvs[:, 0], 1.0 - uvs[:, 1]])
        attributes["TEXCOORD_0"] = buf.accessor(np.ascontiguousarray(flipped, dtype=np.float32), _FLOAT, "VEC2",
                                                _ARRAY_BUFFER)
    indices = np.ascontiguousarray(triangles, dtype=np.uint32).reshape(-1)
    primitive: dict[str, Any] = {"attributes": attributes, "mode": 4,
                                 "indices": buf.accessor(indices, _UINT32, "SCALAR", _ELEMENT_ARRAY_BUFFER)}
    gltf: dict[str, Any] = {"asset": {"version": "2.0", "generator": "aerrnav.datasets.glb"}, "scene": 0,
                            "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}], "meshes": [{"primitives": [primitive]}]}
    if image is not None:
        gltf["images"] = [{"bufferView": buf.view(image), "mimeType": image_mime}]
        texture: dict[str, Any] = {"extensions": {"KHR_texture_basisu": {"source": 0}}} if basisu else {"source": 0}
        gltf["textures"] = [texture]
        gltf["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
        primitive["material"] = 0
        if basisu:
            gltf["extensionsUsed"] = gltf["extensionsRequired"] = ["KHR_texture_basisu"]
    binary = b"".join(buf.parts)
    gltf |= {"accessors": buf.accessors, "bufferViews": buf.views, "buffers": [{"byteLength": len(binary)}]}
    text = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as f:
        f.write(struct.pack("<III", _GLB_MAGIC, 2, 12 + 8 + len(text) + 8 + len(binary)))
        f.write(struct.pack("<II", len(text), _JSON_CHUNK) + text)
        f.write(struct.pack("<II", len(binary), _BIN_CHUNK) + binary)
    return out
