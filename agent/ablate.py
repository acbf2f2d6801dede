"""Ablation runs: several AERR presets on the same episodes, one table beside the paper's figures.

`run_ablation` runs each preset through the batch runner (one resumable sub-folder per
preset); `ablation_rows` turns the summaries into rows, each with the paper's row for that
preset (`PAPER_ROWS`); `render_markdown` and `ablation_json` present them. Our figures and
the paper's are on one scale: percent.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aerrnav.agent.config import RunConfig
from aerrnav.datasets.episode import Episode

log = logging.getLogger(__name__)

MARKDOWN_FILE = "ablation.md"
JSON_FILE = "ablation.json"
MISSING = "—"


class UnknownPresetError(ValueError):
    """A preset name that `aerr_config.PRESETS` does not hold (the message lists the valid ones)."""


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's ablation tables: SR and SPL (percent) on HM3D and MP3D val."""

    table: str  # "3", "4", or "3, 4" for a row both tables hold
    label: str  # the row as the paper names it
    hm3d_sr: float
    hm3d_spl: float
    mp3d_sr: float
    mp3d_spl: float


# Paper Tables 3 and 4, via ../shared/REFERENCE.md ("Paper ablations, SR / SPL").
# Table 3: strategy combinations; Table 4: exploration objective (α, β) and the MLLM.
# The full method is both Table 3's EXP+REC+REM and Table 4's (f).
PAPER_ROWS: dict[str, PaperRow] = {
    "exp": PaperRow("3", "EXP", 68.9, 34.5, 45.1, 17.2),
    "exp_rec": PaperRow("3", "EXP+REC", 70.1, 35.2, 46.3, 17.4),
    "exp_rem": PaperRow("3", "EXP+REM", 70.5, 34.9, 45.9, 16.8),
    "aerr": PaperRow("3, 4", "EXP+REC+REM = (f) dynamic α, β with MLLM", 72.3, 35.6, 47.9, 18.7),
    "semantic_only": PaperRow("4", "(a) α=1, β=0", 67.2, 29.3, 41.1, 14.8),
    "uncertainty_only": PaperRow("4", "(b) α=0, β=1", 66.8, 31.1, 41.8, 15.5),
    "fixed_no_mllm": PaperRow("4", "(c) α=β=0.5, no MLLM", 68.5, 33.4, 43.3, 16.3),
    "fixed_mllm": PaperRow("4", "(d) α=β=0.5 with MLLM", 69.8, 34.2, 45.4, 17.1),
    "dynamic_no_mllm": PaperRow("4", "(e) dynamic α, β, no MLLM", 69.3, 33.8, 45.9, 17.3),
}


@dataclass(frozen=True)
class AblationRow:
    """One preset's figures (SR/SPL in percent; None where the split has no episodes) and its paper row."""

    preset: str
    episodes: int
    inter_floor_episodes: int
    intra_floor_episodes: int
    sr: float | None
    spl: float | None
    inter_floor_sr: float | None
    intra_floor_sr: float | None
    paper: PaperRow | None

    def to_json_dict(self) -> dict[str, Any]:
        paper = self.paper
        return {
            "preset": self.preset, "episodes": self.episodes, "inter_floor_episodes": self.inter_floor_episodes,
            "intra_floor_episodes": self.intra_floor_episodes, "sr": self.sr, "spl": self.spl,
            "inter_floor_sr": self.inter_floor_sr, "intra_floor_sr": self.intra_floor_sr,
            "paper_table": paper.table if paper else None, "paper_row": paper.label if paper else None,
            "paper_hm3d_sr": paper.hm3d_sr if paper else None, "paper_hm3d_spl": paper.hm3d_spl if paper else None,
            "paper_mp3d_sr": paper.mp3d_sr if paper else None, "paper_mp3d_spl": paper.mp3d_spl if paper else None,
        }  # fmt: skip


def parse_presets(text: str, known: Collection[str]) -> list[str]:
    """Comma-separated preset names, in order, duplicates dropped; an unknown or empty list raises."""
    names = list(dict.fromkeys(name.strip() for name in text.split(",") if name.strip()))
    unknown = [name for name in names if name not in known]
    if unknown or not names:
        what = f"unknown preset(s) {', '.join(unknown)}" if unknown else "no presets named"
        raise UnknownPresetError(f"{what}; valid presets: {', '.join(known)}")
    return names


def _percent(fraction: float | None) -> float | None:
    """A summary's fraction (0–1) as percent; None (an empty split) stays None."""
    return None if fraction is None else 100.0 * float(fraction)


def ablation_row(preset: str, summary: Mapping[str, Any]) -> AblationRow:
    """A preset's row from its batch summary (`datasets.metrics.summarize`)."""
    return AblationRow(
        preset=preset, episodes=int(summary.get("episodes", 0)),
        inter_floor_episodes=int(summary.get("inter_floor_episodes", 0)),
        intra_floor_episodes=int(summary.get("intra_floor_episodes", 0)),
        sr=_percent(summary.get("sr")), spl=_percent(summary.get("spl")),
        inter_floor_sr=_percent(summary.get("inter_floor_sr")), intra_floor_sr=_percent(summary.get("intra_floor_sr")),
        paper=PAPER_ROWS.get(preset),
    )  # fmt: skip


def ablation_rows(summaries: Mapping[str, Mapping[str, Any]]) -> list[AblationRow]:
    """One row per preset, in the summaries' order."""
    return [ablation_row(preset, summary) for preset, summary in summaries.items()]


def _cell(value: float | None) -> str:
    return MISSING if value is None else f"{value:.1f}"


_HEADER = ("preset", "paper row", "episodes", "SR", "SPL", "inter-floor SR", "intra-floor SR",
           "paper HM3D SR", "paper HM3D SPL", "paper MP3D SR", "paper MP3D SPL")


def _markdown_cells(row: AblationRow) -> list[str]:
    paper = row.paper
    paper_cells = [_cell(v) for v in (paper.hm3d_sr, paper.hm3d_spl, paper.mp3d_sr, paper.mp3d_spl)] if paper \
        else [MISSING] * 4
    label = f"Table {paper.table}: {paper.label}" if paper else MISSING
    return [f"`{row.preset}`", label, str(row.episodes), _cell(row.sr), _cell(row.spl), _cell(row.inter_floor_sr),
            _cell(row.intra_floor_sr), *paper_cells]


def render_markdown(rows: Sequence[AblationRow], success_distance_m: float) -> str:
    """A Markdown table: our SR, SPL, inter-/intra-floor SR per preset beside the paper's SR/SPL (percent)."""
    lines = ["| " + " | ".join(_HEADER) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(_HEADER) - 2)) + "|"]
    lines += ["| " + " | ".join(_markdown_cells(row)) + " |" for row in rows]
    lines += ["", f"Percent. Ours: these episodes, success distance {success_distance_m} m; {MISSING}: no "
              "episodes in the split, or no paper row. Paper: HM3D and MP3D val (paper Tables 3 and 4)."]
    return "\n".join(lines) + "\n"


def ablation_json(rows: Sequence[AblationRow], success_distance_m: float) -> dict[str, Any]:
    """The table as data: the rows (percent) and the success distance they were measured at."""
    return {"units": "percent", "success_distance_m": success_distance_m, "rows": [r.to_json_dict() for r in rows]}


def write_ablation(rows: Sequence[AblationRow], success_distance_m: float, out_dir: Path) -> str:
    """Write `ablation.md` and `ablation.json` into `out_dir`; returns the Markdown."""
    markdown = render_markdown(rows, success_distance_m)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MARKDOWN_FILE).write_text(markdown, encoding="utf-8")
    data = ablation_json(rows, success_distance_m)
    (out_dir / JSON_FILE).write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return markdown


def preset_config(base: RunConfig, preset: str) -> RunConfig:
    """`base` with its agent set to `preset`, validated (the agent is a Literal of names)."""
    return RunConfig.model_validate(base.model_dump() | {"agent": preset})


def run_ablation(episodes: Sequence[Episode], scenes_dir: Path | None, out_dir: Path, presets: Sequence[str],
                 base: RunConfig, limit: int | None = None, records: bool = False,
                 show_progress: bool = True) -> dict[str, dict[str, object]]:
    """Run each preset on the same episodes into `out_dir/<preset>` (resumable); summaries by preset."""
    from aerrnav.agent.batch import run_batch

    summaries: dict[str, dict[str, object]] = {}
    for preset in presets:
        log.info("ablation: preset %s", preset)
        summaries[preset] = run_batch(episodes, scenes_dir, out_dir / preset, preset_config(base, preset),
                                      limit=limit, show_progress=show_progress, records=records)
    return summaries
