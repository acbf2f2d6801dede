"""Malformed input to every command: one `error:` line naming the file or option, exit code 2,
never a traceback (issue 16)."""

from __future__ import annotations

from pathlib import Path

import pytest
from aerrnav.agent.cli import app, error_line
from typer.testing import CliRunner

EPISODES = Path(__file__).parent / "data" / "hm3d_v2_val_mini" / "val_mini" / "val_mini.json.gz"


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    (d / "garbage.json.gz").write_bytes(b"garbage")
    (d / "broken.yaml").write_text("{{{")
    (d / "list.yaml").write_text("- 1\n- 2\n")
    (d / "corrupt.glb").write_bytes(b"not a mesh")
    (d / "empty.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    (d / "empty_dir").mkdir()
    return d


CASES = {
    "run: missing episode file": "run --episodes {d}/missing.json.gz --out {d}/o",
    "run: not gzip": "run --episodes {d}/garbage.json.gz --out {d}/o",
    "run: unknown agent": "run --episodes {ep} --out {d}/o --agent nosuch",
    "run: invalid YAML config": "run --episodes {ep} --out {d}/o --config {d}/broken.yaml",
    "run: config not a mapping": "run --episodes {ep} --out {d}/o --config {d}/list.yaml",
    "run: missing config": "run --episodes {ep} --out {d}/o --config {d}/nope.yaml",
    "ablate: not gzip": "ablate --episodes {d}/garbage.json.gz --scenes {d} --out {d}/a",
    "ablate: unknown preset": "ablate --episodes {ep} --scenes {d} --out {d}/a --presets aerr,nosuch",
    "render: corrupt glb": "render --scene {d}/corrupt.glb --x 0 --y 0 --out {d}/r",
    "render: missing mesh": "render --scene {d}/missing.ply --x 0 --y 0 --out {d}/r",
    "render: empty ply": "render --scene {d}/empty.ply --x 0 --y 0 --out {d}/r",
    "topdown: empty ply": "topdown --scene {d}/empty.ply --out {d}/t.png",
    "record: corrupt glb": "record --out {d}/rec --scene {d}/corrupt.glb --steps 5",
    "record: bad floors": "record --out {d}/rec2 --floors two",
    "scenes generate: bad floors": "scenes generate --out {d}/s --floors 3-1",
    "scenes generate: invalid YAML": "scenes generate --out {d}/s --config {d}/broken.yaml",
    "episodes generate: no scenes": "episodes generate --scenes {d}/empty_dir --out {d}/e/val.json.gz",
    "episodes info: not gzip": "episodes info {d}/garbage.json.gz",
    "map: not a sequence": "map {d}/empty_dir --out {d}/m",
    "view: not a map folder": "view {d}/empty_dir --png {d}/v.png",
}


@pytest.mark.parametrize("args", list(CASES.values()), ids=list(CASES))
def test_malformed_input_gives_one_error_line(bad: Path, args: str) -> None:
    result = CliRunner().invoke(app, args.format(d=bad, ep=EPISODES).split())
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, result.output


def test_error_lines_name_the_file_or_the_type() -> None:
    assert error_line(FileNotFoundError(2, "No such file or directory", "a/b.yaml")) == "a/b.yaml: No such file or directory"
    assert error_line(ValueError("bad\n  value")) == "ValueError: bad; value"
    assert error_line(KeyError()) == "KeyError"
