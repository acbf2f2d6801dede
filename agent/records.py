"""The agent's per-step record: what each step decided and why, for logs, pictures and `--records` files."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any


@dataclass
class StepRecord:
    """One step: the mode after it, the events and transitions it went through (each with its
    reason), the action, the floor, the chosen frontier (world xy, m) and its J terms (V, I, α,
    β, ER, J, U_share = |U(k)|/|E|), the reasoner's note, compute time, an error's traceback, and
    the pose the step was decided at (world xy m, yaw rad), and REMINISCE's visit."""

    step: int
    mode: str
    events: list[str]
    action: str
    floor_id: int | None
    frontier_xy_m: tuple[float, float] | None = None
    J_terms: dict[str, float] = field(default_factory=dict)
    reasoner: str = ""
    compute_ms: float = 0.0
    error: str = ""
    transitions: list[str] = field(default_factory=list)  # "explore -> recover (stuck)"
    xy_m: tuple[float, float] | None = None
    yaw_rad: float | None = None
    visit: str = ""  # REMINISCE's visit kind ("stair_frontier"); its place is frontier_xy_m

    def to_json_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["J_terms"] = {k: (v if math.isfinite(v) else None) for k, v in self.J_terms.items()}
        return data


def write_records(records: list[StepRecord], path: Path | IO[str]) -> None:
    """One JSON object per step (JSONL) to a path or an open text file."""
    lines = "".join(json.dumps(r.to_json_dict()) + "\n" for r in records)
    if isinstance(path, Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(lines)
    else:
        path.write(lines)


def read_records(path: Path) -> list[StepRecord]:
    """The step records of a `write_records` file."""
    out = []
    for line in path.read_text().splitlines():
        if line.strip():
            data = json.loads(line)
            data["J_terms"] = {k: (math.nan if v is None else v) for k, v in data["J_terms"].items()}
            for key in ("frontier_xy_m", "xy_m"):
                data[key] = tuple(data[key]) if data.get(key) is not None else None
            out.append(StepRecord(**data))
    return out
