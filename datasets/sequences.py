"""Recorded RGB-D sequences in the TUM RGB-D layout: reader and writer.

A sequence is a folder:

    rgb.txt            lines `timestamp filename` ('#' comments), e.g. `1305031102.175304 rgb/1305031102.175304.png`
    depth.txt          the same for depth images
    rgb/*.png          8-bit colour images
    depth/*.png        16-bit depth images, `depth_scale` units per metre (TUM: 5000), 0 = invalid
    groundtruth.txt    optional TUM trajectory of the camera (mapping3d.trajectory): T_world_cam
    intrinsics.json    optional, ours: {"width_px", "height_px", "K" (3x3 list), "depth_scale"}

Without intrinsics.json the TUM Freiburg defaults apply (640x480, fx = fy = 525,
cx = 319.5, cy = 239.5, depth scale 5000). Each frame is one depth image with the
closest colour image and ground-truth pose (`mapping3d.trajectory.associate`, TUM's
0.02 s window); depth frames without a colour image are dropped, frames without a pose
have `T_world_cam = None`. `SequenceWriter` writes exactly this layout, so a recording from
the simulator reads back through `RgbdSequence` (depth exact up to 1/depth_scale m).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np
from aerrnav.mapping3d.trajectory import (
    TUM_HEADER,
    TrajectoryFileError,
    associate,
    format_tum_line,
    read_tum_trajectory,
)
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)

TUM_DEPTH_SCALE = 5000.0
TUM_FREIBURG_DEFAULT_K = np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]])
TUM_DEFAULT_SIZE_PX = (640, 480)  # width, height
ASSOCIATION_MAX_DIFFERENCE_S = 0.02


class SequenceFileError(ValueError):
    """A sequence folder that cannot be read; the message names the file (and line, 1-based)."""


@dataclass
class RgbdFrame:
    """One frame: timestamp (s, the depth image's), rgb (H,W,3) uint8, depth_m (H,W) float32
    (m, 0 = invalid), K (3x3), T_world_cam (4x4 camera-to-world) or None without ground truth."""

    timestamp_s: float
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    K: FloatArray
    T_world_cam: FloatArray | None


@dataclass(frozen=True)
class Intrinsics:
    """Camera of a sequence: image size (px), K (3x3, px) and depth units per metre."""

    width_px: int
    height_px: int
    K: FloatArray
    depth_scale: float


# -- pure parsing ---------------------------------------------------------------------------


def parse_image_list(text: str, source: str) -> tuple[FloatArray, list[str], list[int]]:
    """`timestamp filename` lines ('#' comments) as (timestamps_s, filenames, 1-based line numbers).

    SequenceFileError names `source` and the 1-based line of a malformed line.
    """
    timestamps_s: list[float] = []
    names: list[str] = []
    line_nos: list[int] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split()
        if len(fields) != 2:
            raise SequenceFileError(f"{source}:{line_no}: expected 'timestamp filename', got {stripped!r}")
        try:
            timestamp_s = float(fields[0])
        except ValueError as err:
            raise SequenceFileError(f"{source}:{line_no}: bad timestamp {fields[0]!r}") from err
        if not np.isfinite(timestamp_s):
            raise SequenceFileError(f"{source}:{line_no}: non-finite timestamp {fields[0]!r}")
        timestamps_s.append(timestamp_s)
        names.append(fields[1])
        line_nos.append(line_no)
    return np.array(timestamps_s, dtype=float), names, line_nos


def parse_intrinsics(data: object, source: str) -> Intrinsics:
    """intrinsics.json content as Intrinsics; SequenceFileError naming `source` if malformed."""
    if not isinstance(data, dict):
        raise SequenceFileError(f"{source}: expected a JSON object")
    missing = {"width_px", "height_px", "K", "depth_scale"} - set(data)
    if missing:
        raise SequenceFileError(f"{source}: missing keys {sorted(missing)}")
    try:
        width_px, height_px = data["width_px"], data["height_px"]
        K = np.array(data["K"], dtype=float)
        depth_scale = float(data["depth_scale"])
    except (TypeError, ValueError) as err:
        raise SequenceFileError(f"{source}: {err}") from err
    if not (isinstance(width_px, int) and isinstance(height_px, int) and width_px > 0 and height_px > 0):
        raise SequenceFileError(f"{source}: width_px and height_px must be positive integers")
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise SequenceFileError(f"{source}: K must be a 3x3 list with positive focal lengths")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise SequenceFileError(f"{source}: depth_scale must be positive")
    return Intrinsics(width_px, height_px, K, depth_scale)


def depth_png_from_m(depth_m: NDArray[np.floating], depth_scale: float) -> tuple[NDArray[np.uint16], int]:
    """Metres to 16-bit depth units (rounded); invalid (0, NaN, inf, negative) and
    unrepresentable (> 65535 units) depths become 0. Returns the image and how many valid
    depths did not fit."""
    depth = np.asarray(depth_m, dtype=np.float64)
    units = np.where(np.isfinite(depth) & (depth > 0), np.round(depth * depth_scale), 0.0)
    too_far = units > np.iinfo(np.uint16).max
    units[too_far] = 0.0
    return units.astype(np.uint16), int(too_far.sum())


def depth_m_from_png(depth_units: NDArray[np.generic], depth_scale: float) -> NDArray[np.float32]:
    """16-bit depth units to float32 metres (0 stays 0 = invalid)."""
    return (np.asarray(depth_units, dtype=np.float64) / depth_scale).astype(np.float32)


# -- reader ---------------------------------------------------------------------------------


class RgbdSequence:
    """A TUM-layout RGB-D sequence (module docstring). Frames load lazily with OpenCV."""

    def __init__(self, path: Path, intrinsics: Intrinsics, timestamps_s: FloatArray, rgb_paths: list[Path],
                 depth_paths: list[Path], T_world_cam: list[FloatArray | None]) -> None:
        self.path = path
        self.intrinsics = intrinsics
        self.timestamps_s = timestamps_s
        self.rgb_paths = rgb_paths
        self.depth_paths = depth_paths
        self.T_world_cam = T_world_cam

    @property
    def K(self) -> FloatArray:
        return self.intrinsics.K

    @classmethod
    def open(cls, path: str | Path) -> RgbdSequence:
        """Validate a sequence folder and associate its lists; SequenceFileError on any problem."""
        root = Path(path)
        if not root.is_dir():
            raise SequenceFileError(f"{root}: not a sequence folder")
        intrinsics = _read_intrinsics(root)
        rgb_ts, rgb_paths = _read_image_list(root, "rgb.txt")
        depth_ts, depth_paths = _read_image_list(root, "depth.txt")
        pairs = associate(depth_ts, rgb_ts, ASSOCIATION_MAX_DIFFERENCE_S)
        if len(pairs) == 0:
            raise SequenceFileError(f"{root}: no depth image of depth.txt has a colour image of rgb.txt within "
                                    f"{ASSOCIATION_MAX_DIFFERENCE_S} s")
        if len(pairs) < len(depth_ts):
            log.warning("%s: %d of %d depth images have no colour image within %.3f s; dropped",
                        root, len(depth_ts) - len(pairs), len(depth_ts), ASSOCIATION_MAX_DIFFERENCE_S)
        timestamps_s = depth_ts[pairs[:, 0]]
        poses: list[FloatArray | None] = [None] * len(pairs)
        gt_path = root / "groundtruth.txt"
        if gt_path.is_file():
            try:
                gt_ts, gt_T_world_cam = read_tum_trajectory(gt_path)
            except TrajectoryFileError as err:
                raise SequenceFileError(str(err)) from err
            for i, j in associate(timestamps_s, gt_ts, ASSOCIATION_MAX_DIFFERENCE_S):
                poses[i] = gt_T_world_cam[j]
            n_missing = sum(p is None for p in poses)
            if n_missing:
                log.warning("%s: %d of %d frames have no ground-truth pose", root, n_missing, len(poses))
        return cls(root, intrinsics, timestamps_s, [rgb_paths[j] for j in pairs[:, 1]],
                   [depth_paths[i] for i in pairs[:, 0]], poses)

    def __len__(self) -> int:
        return len(self.timestamps_s)

    def __iter__(self) -> Iterator[RgbdFrame]:
        for i in range(len(self)):
            yield self.frame(i)

    def frame(self, i: int) -> RgbdFrame:
        """Load frame i (SequenceFileError if an image is unreadable or has the wrong size)."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame {i} of a {len(self)}-frame sequence")
        size = (self.intrinsics.height_px, self.intrinsics.width_px)
        bgr = cv2.imread(str(self.rgb_paths[i]), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape[:2] != size:
            raise SequenceFileError(f"{self.rgb_paths[i]}: unreadable or not {size[1]}x{size[0]} px")
        depth_units = cv2.imread(str(self.depth_paths[i]), cv2.IMREAD_UNCHANGED)
        if depth_units is None or depth_units.dtype != np.uint16 or depth_units.shape != size:
            raise SequenceFileError(f"{self.depth_paths[i]}: unreadable or not a {size[1]}x{size[0]} 16-bit image")
        T = self.T_world_cam[i]
        return RgbdFrame(
            float(self.timestamps_s[i]),
            np.ascontiguousarray(bgr[..., ::-1]),
            depth_m_from_png(depth_units, self.intrinsics.depth_scale),
            self.intrinsics.K.copy(),
            None if T is None else T.copy(),
        )


def _read_intrinsics(root: Path) -> Intrinsics:
    path = root / "intrinsics.json"
    if not path.is_file():
        log.info("%s: no intrinsics.json; using the TUM Freiburg defaults (fx = fy = 525, cx = 319.5, "
                 "cy = 239.5, 640x480, depth scale 5000)", root)
        return Intrinsics(*TUM_DEFAULT_SIZE_PX, TUM_FREIBURG_DEFAULT_K.copy(), TUM_DEPTH_SCALE)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise SequenceFileError(f"{path}:{err.lineno}: invalid JSON: {err.msg}") from err
    except UnicodeDecodeError as err:
        raise SequenceFileError(f"{path}: not UTF-8 text: {err}") from err
    return parse_intrinsics(data, str(path))


def _read_image_list(root: Path, name: str) -> tuple[FloatArray, list[Path]]:
    """Timestamps and image paths of rgb.txt / depth.txt; every listed image must exist."""
    path = root / name
    if not path.is_file():
        raise SequenceFileError(f"{path}: missing")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise SequenceFileError(f"{path}: not UTF-8 text: {err}") from err
    timestamps_s, names, line_nos = parse_image_list(text, str(path))
    if len(names) == 0:
        raise SequenceFileError(f"{path}: lists no images")
    image_paths = [root / n for n in names]
    for line_no, image_path in zip(line_nos, image_paths, strict=True):
        if not image_path.is_file():
            raise SequenceFileError(f"{path}:{line_no}: image {image_path.name!r} not found at {image_path}")
    return timestamps_s, image_paths


# -- writer ---------------------------------------------------------------------------------


def check_sequence_folder(path: Path) -> None:
    """FileExistsError where `path` cannot take a new sequence: it or a parent is a file, or it
    already holds a sequence (checked before a long recording starts, and by the writer)."""
    for folder in (path, *path.parents):
        if folder.exists():
            if not folder.is_dir():
                raise FileExistsError(f"{folder}: a file, not a folder")
            break
    if (path / "rgb.txt").exists() or (path / "depth.txt").exists():
        raise FileExistsError(f"{path} already holds a sequence")


class SequenceWriter:
    """Write frames as a TUM-layout sequence (module docstring) readable by `RgbdSequence`.

    Images are named by their timestamp (µs precision) as TUM does; the list files keep the
    full-precision timestamps. Timestamps must increase. Use as a context manager or call
    `close()`; a folder that already holds a sequence is not overwritten (FileExistsError).
    """

    def __init__(self, path: str | Path, K: FloatArray, width: int, height: int,
                 depth_scale: float = TUM_DEPTH_SCALE) -> None:
        self.path = Path(path)
        self.intrinsics = parse_intrinsics(
            {"width_px": width, "height_px": height, "K": np.asarray(K, dtype=float).tolist(),
             "depth_scale": depth_scale}, "SequenceWriter")
        check_sequence_folder(self.path)
        (self.path / "rgb").mkdir(parents=True, exist_ok=True)
        (self.path / "depth").mkdir(exist_ok=True)
        intrinsics_json = {"width_px": width, "height_px": height, "K": self.intrinsics.K.tolist(),
                           "depth_scale": depth_scale}
        (self.path / "intrinsics.json").write_text(json.dumps(intrinsics_json, indent=2) + "\n", encoding="utf-8")
        self._rgb_list = (self.path / "rgb.txt").open("w", encoding="utf-8")
        self._depth_list = (self.path / "depth.txt").open("w", encoding="utf-8")
        self._rgb_list.write("# color images\n# timestamp filename\n")
        self._depth_list.write(f"# depth images ({depth_scale:g} units per metre, 0 = invalid)\n# timestamp filename\n")
        self._groundtruth: list[str] = []
        self._last_timestamp_s = -np.inf
        self._last_name = ""
        self.frames = 0
        self.closed = False

    def write(self, timestamp_s: float, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating],
              T_world_cam: FloatArray | None = None) -> None:
        """Add one frame: rgb (H,W,3) uint8, depth_m (H,W) metres (0/NaN/inf invalid),
        T_world_cam (4x4 camera-to-world) or None (no ground-truth line)."""
        if self.closed:
            raise RuntimeError("write() after close()")
        timestamp_s = float(timestamp_s)
        size = (self.intrinsics.height_px, self.intrinsics.width_px)
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.shape != (*size, 3):
            raise ValueError(f"rgb must be {size[0]}x{size[1]}x3 uint8, got {rgb.shape} {rgb.dtype}")
        if np.shape(depth_m) != size:
            raise ValueError(f"depth_m must be {size[0]}x{size[1]}, got {np.shape(depth_m)}")
        name = f"{timestamp_s:.6f}.png"
        if not (np.isfinite(timestamp_s) and timestamp_s > self._last_timestamp_s) or name == self._last_name:
            raise ValueError(f"timestamps must be finite and increase by at least 1 µs: {timestamp_s!r} "
                             f"after {self._last_timestamp_s!r}")
        depth_units, n_too_far = depth_png_from_m(depth_m, self.intrinsics.depth_scale)
        if n_too_far:
            log.warning("frame %.6f: %d depths beyond %.2f m do not fit 16 bits; written as invalid",
                        timestamp_s, n_too_far, np.iinfo(np.uint16).max / self.intrinsics.depth_scale)
        line = format_tum_line(timestamp_s, np.asarray(T_world_cam, dtype=float)) if T_world_cam is not None else None
        if not cv2.imwrite(str(self.path / "rgb" / name), np.ascontiguousarray(rgb[..., ::-1])):
            raise OSError(f"could not write {self.path / 'rgb' / name}")
        if not cv2.imwrite(str(self.path / "depth" / name), depth_units):
            raise OSError(f"could not write {self.path / 'depth' / name}")
        self._rgb_list.write(f"{timestamp_s!r} rgb/{name}\n")
        self._depth_list.write(f"{timestamp_s!r} depth/{name}\n")
        if line is not None:
            self._groundtruth.append(line)
        self._last_timestamp_s, self._last_name = timestamp_s, name
        self.frames += 1

    def close(self) -> None:
        """Finish the list files and write groundtruth.txt (when any frame had a pose)."""
        if self.closed:
            return
        self._rgb_list.close()
        self._depth_list.close()
        if self._groundtruth:
            text = "\n".join([TUM_HEADER, *self._groundtruth]) + "\n"
            (self.path / "groundtruth.txt").write_text(text, encoding="utf-8")
        self.closed = True
        log.info("%s: wrote %d frames", self.path, self.frames)

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


__all__ = [
    "Intrinsics",
    "RgbdFrame",
    "RgbdSequence",
    "SequenceFileError",
    "SequenceWriter",
    "check_sequence_folder",
    "depth_m_from_png",
    "depth_png_from_m",
    "parse_image_list",
    "parse_intrinsics",
]
