"""Recorded RGB-D sequences in the TUM layout (datasets/sequences.py)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from aerrnav.datasets.sequences import (
    RgbdSequence,
    SequenceFileError,
    SequenceWriter,
    depth_m_from_png,
    depth_png_from_m,
)
from aerrnav.mapping3d.frames import T_world_cam_from_pose, intrinsics_from_hfov

WIDTH, HEIGHT = 32, 24
K = intrinsics_from_hfov(WIDTH, HEIGHT, 79.0)


def _frames(n: int, seed: int = 0) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        rgb = rng.integers(0, 256, size=(HEIGHT, WIDTH, 3), dtype=np.uint8)
        depth_m = rng.uniform(0.3, 6.0, size=(HEIGHT, WIDTH)).astype(np.float32)
        depth_m[rng.random((HEIGHT, WIDTH)) < 0.1] = 0.0
        T = T_world_cam_from_pose(rng.normal(size=3), rng.uniform(-3, 3), rng.uniform(-0.5, 0.5), 0.88)
        frames.append((1305031102.175304 + 0.0333 * i, rgb, depth_m, T))
    return frames


def _write(path: Path, frames: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]) -> None:
    with SequenceWriter(path, K, WIDTH, HEIGHT) as writer:
        for timestamp_s, rgb, depth_m, T in frames:
            writer.write(timestamp_s, rgb, depth_m, T)


def test_roundtrip_is_exact_up_to_depth_quantisation(tmp_path: Path) -> None:
    frames = _frames(5)
    _write(tmp_path / "seq", frames)
    sequence = RgbdSequence.open(tmp_path / "seq")
    assert len(sequence) == 5
    assert np.array_equal(sequence.K, K)
    for (timestamp_s, rgb, depth_m, T), frame in zip(frames, sequence, strict=True):
        assert frame.timestamp_s == timestamp_s
        assert np.array_equal(frame.rgb, rgb)
        assert frame.depth_m.dtype == np.float32 and frame.depth_m.shape == (HEIGHT, WIDTH)
        assert np.array_equal(frame.depth_m == 0, depth_m == 0)
        assert np.abs(frame.depth_m - depth_m).max() <= 0.5 / 5000 + 1e-6
        assert frame.T_world_cam is not None
        assert np.array_equal(frame.T_world_cam[:3, 3], T[:3, 3])
        assert np.allclose(frame.T_world_cam, T, atol=1e-12)
        assert np.array_equal(frame.K, K)


def test_layout_is_tum(tmp_path: Path) -> None:
    _write(tmp_path / "seq", _frames(2))
    root = tmp_path / "seq"
    assert {p.name for p in root.iterdir()} == {"rgb", "depth", "rgb.txt", "depth.txt", "groundtruth.txt",
                                                "intrinsics.json"}
    lines = [line for line in (root / "depth.txt").read_text().splitlines() if not line.startswith("#")]
    timestamp, name = lines[0].split()
    assert name == f"depth/{float(timestamp):.6f}.png"
    depth_units = cv2.imread(str(root / name), cv2.IMREAD_UNCHANGED)
    assert depth_units is not None
    assert depth_units.dtype == np.uint16 and depth_units.shape == (HEIGHT, WIDTH)
    intrinsics = json.loads((root / "intrinsics.json").read_text())
    assert intrinsics["depth_scale"] == 5000 and intrinsics["width_px"] == WIDTH


@pytest.mark.parametrize(
    ("depth_m", "units"),
    [(0.0, 0), (1.0, 5000), (0.0001, 0), (0.0002, 1), (np.nan, 0), (np.inf, 0), (-1.0, 0), (13.107, 65535), (14.0, 0)],
)
def test_depth_quantisation(depth_m: float, units: int) -> None:
    image, n_too_far = depth_png_from_m(np.full((1, 1), depth_m), 5000.0)
    assert image.dtype == np.uint16 and int(image[0, 0]) == units
    assert n_too_far == (1 if depth_m == 14.0 else 0)
    assert depth_m_from_png(image, 5000.0)[0, 0] == np.float32(units / 5000.0)


def test_frames_without_pose_have_none(tmp_path: Path) -> None:
    frames = _frames(3)
    with SequenceWriter(tmp_path / "seq", K, WIDTH, HEIGHT) as writer:
        for k, (timestamp_s, rgb, depth_m, T) in enumerate(frames):
            writer.write(timestamp_s, rgb, depth_m, T if k != 1 else None)
    sequence = RgbdSequence.open(tmp_path / "seq")
    assert [sequence.frame(i).T_world_cam is None for i in range(3)] == [False, True, False]


def test_no_poses_writes_no_groundtruth(tmp_path: Path) -> None:
    with SequenceWriter(tmp_path / "seq", K, WIDTH, HEIGHT) as writer:
        for timestamp_s, rgb, depth_m, _ in _frames(2):
            writer.write(timestamp_s, rgb, depth_m, None)
    assert not (tmp_path / "seq" / "groundtruth.txt").exists()
    assert all(frame.T_world_cam is None for frame in RgbdSequence.open(tmp_path / "seq"))


def test_writer_refuses_overwrite_and_bad_input(tmp_path: Path) -> None:
    frames = _frames(2)
    _write(tmp_path / "seq", frames)
    with pytest.raises(FileExistsError):
        SequenceWriter(tmp_path / "seq", K, WIDTH, HEIGHT)
    writer = SequenceWriter(tmp_path / "other", K, WIDTH, HEIGHT)
    timestamp_s, rgb, depth_m, T = frames[0]
    with pytest.raises(ValueError, match="rgb"):
        writer.write(timestamp_s, rgb[:-1], depth_m, T)
    with pytest.raises(ValueError, match="depth"):
        writer.write(timestamp_s, rgb, depth_m[:, :-1], T)
    writer.write(timestamp_s, rgb, depth_m, T)
    with pytest.raises(ValueError, match="increase"):
        writer.write(timestamp_s, rgb, depth_m, T)
    writer.close()
    with pytest.raises(RuntimeError):
        writer.write(timestamp_s + 1.0, rgb, depth_m, T)


def test_association_drops_unmatched_depth_and_picks_nearest(tmp_path: Path) -> None:
    root = tmp_path / "seq"
    _write(root, _frames(3))
    rgb_lines = [line.split() for line in (root / "rgb.txt").read_text().splitlines() if not line.startswith("#")]
    # Shift the colour timestamps: the first by 5 ms (still matched), the last by 1 s (unmatched).
    shifted = [(float(t) + dt, name) for (t, name), dt in zip(rgb_lines, [0.005, 0.0, 1.0], strict=True)]
    (root / "rgb.txt").write_text("".join(f"{t!r} {name}\n" for t, name in shifted))
    sequence = RgbdSequence.open(root)
    assert len(sequence) == 2
    assert [p.name for p in sequence.rgb_paths] == [Path(name).name for _, name in rgb_lines[:2]]


def test_default_intrinsics_are_tum_freiburg(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    root = tmp_path / "seq"
    frames = _frames(1)
    with SequenceWriter(root, K, WIDTH, HEIGHT) as writer:
        writer.write(*frames[0])
    (root / "intrinsics.json").unlink()
    with caplog.at_level(logging.INFO):
        sequence = RgbdSequence.open(root)
    assert "TUM Freiburg defaults" in caplog.text
    assert sequence.K.tolist() == [[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]]
    assert sequence.intrinsics.depth_scale == 5000.0
    with pytest.raises(SequenceFileError, match="640x480"):  # our 32x24 images do not fit the default camera
        sequence.frame(0)


def _good_sequence(tmp_path: Path) -> Path:
    root = tmp_path / "seq"
    _write(root, _frames(3))
    return root


def _replace_line(path: Path, line_index: int, new_line: str) -> int:
    """Replace the `line_index`-th non-comment line; returns its 1-based line number."""
    lines = path.read_text().splitlines()
    data = [k for k, line in enumerate(lines) if not line.startswith("#")]
    lines[data[line_index]] = new_line
    path.write_text("\n".join(lines) + "\n")
    return data[line_index] + 1


@pytest.mark.parametrize(
    ("file_name", "new_line", "fragment"),
    [
        ("rgb.txt", "1305031102.2 rgb/a.png extra", "expected 'timestamp filename'"),
        ("rgb.txt", "noon rgb/a.png", "bad timestamp"),
        ("depth.txt", "1305031102.2", "expected 'timestamp filename'"),
        ("depth.txt", "1305031102.2 depth/missing.png", "not found"),
        ("groundtruth.txt", "1305031102.2 0 0 0 0 0 1", "expected 8 numbers"),
        ("groundtruth.txt", "1305031102.2 0 0 0 0 0 0 x", "not a number"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path: Path, file_name: str, new_line: str, fragment: str) -> None:
    root = _good_sequence(tmp_path)
    line_no = _replace_line(root / file_name, 1, new_line)
    with pytest.raises(SequenceFileError, match=fragment) as info:
        RgbdSequence.open(root)
    assert f"{root / file_name}:{line_no}:" in str(info.value)


@pytest.mark.parametrize("file_name", ["rgb.txt", "depth.txt"])
def test_missing_list_file(tmp_path: Path, file_name: str) -> None:
    root = _good_sequence(tmp_path)
    (root / file_name).unlink()
    with pytest.raises(SequenceFileError, match=f"{file_name}: missing"):
        RgbdSequence.open(root)


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(SequenceFileError, match="not a sequence folder"):
        RgbdSequence.open(tmp_path / "nope")


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        ("{not json", "invalid JSON"),
        ('{"width_px": 32, "height_px": 24, "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', "missing keys"),
        ('{"width_px": 32, "height_px": 24, "K": [[1, 0], [0, 1]], "depth_scale": 5000}', "3x3"),
        ('{"width_px": -1, "height_px": 24, "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "depth_scale": 5000}', "positive"),
        ('{"width_px": 32, "height_px": 24, "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "depth_scale": 0}', "depth_scale"),
    ],
)
def test_malformed_intrinsics(tmp_path: Path, content: str, fragment: str) -> None:
    root = _good_sequence(tmp_path)
    (root / "intrinsics.json").write_text(content)
    with pytest.raises(SequenceFileError, match=fragment) as info:
        RgbdSequence.open(root)
    assert "intrinsics.json" in str(info.value)


def test_wrong_depth_image_type(tmp_path: Path) -> None:
    root = _good_sequence(tmp_path)
    name = next(line.split()[1] for line in (root / "depth.txt").read_text().splitlines() if not line.startswith("#"))
    cv2.imwrite(str(root / name), np.zeros((HEIGHT, WIDTH), np.uint8))  # 8-bit, not 16-bit
    sequence = RgbdSequence.open(root)
    with pytest.raises(SequenceFileError, match="16-bit"):
        sequence.frame(0)
    with pytest.raises(IndexError):
        sequence.frame(3)
