"""Perception and reasoning behind protocols, with embedded offline defaults.

The paper's models — an open-vocabulary detector, BLIP-2 image–text similarity, Places365
room types, RAM object tags and an MLLM — are reached through five protocols:
`Detector`, `ImageTextScorer`, `RoomClassifier`, `ObjectTagger` and `Reasoner`.

The embedded backends here run offline on a CPU. They are a stand-in for the
open-vocabulary models: they read the simulator's semantic instance image together with
`instance_categories` (instance id -> category), the semantic sensor's annotation given at
construction (e.g. `{i: info.category for i, info in scene.instances.items()}`). They never
see the room annotation of an instance, so room types are inferred from the objects in
view and can be wrong, as a Places365 classifier can. Commonsense comes from
`agent/priors.py`, read off the world's own furnishing table, which makes these backends
optimistic compared with real models (see that module).

`split_by_doorframes` implements "the current RGB image is divided based on the regions
of doorframes" (Sec. 3.5) from the door-frame (lintel) pixels of the semantic image.

The reasoner answers three questions (choose a waypoint among image regions, choose
keypoints to revisit, give fine-grained actions). Every answer, from whatever backend,
passes through `GuardedReasoner`: it is parsed and validated, and a malformed or
out-of-range answer is replaced by a documented fallback, logged and counted in
`ReasonerStats`. `CommonsenseReasoner` is the embedded backend (priors + text matching,
deterministic); a real MLLM backend implements `RawReasoner.answer(question, prompt) -> str`
and is wrapped the same way.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import re
import zlib
from collections import Counter, deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
from aerrnav.agent.priors import (
    DEFAULT_PRIORS,
    STAIR_CATEGORIES,
    STRUCTURE_CATEGORIES,
    UNKNOWN_ROOM,
    CooccurrencePriors,
    normalize_text,
    text_similarity,
)
from aerrnav.datasets.env import Action, Observation
from aerrnav.planning.keypoints import KeypointGraph
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

log = logging.getLogger(__name__)

KeypointPurpose = Literal["verify_target", "find_stairs"]
RegionKind = Literal["door", "side", "view"]
# Directions of `Situation.free_directions`, as bearings relative to the heading (rad, left positive).
DIRECTION_BEARINGS: dict[str, float] = {
    "forward": 0.0,
    "left": math.pi / 2,
    "right": -math.pi / 2,
    "back": math.pi,
}


class PerceptionError(ValueError):
    """An observation lacks what a backend needs (e.g. no semantic image for the embedded ones)."""


class ReasonerAnswerError(ValueError):
    """A reasoner answer could not be parsed or is out of range."""


class ReasonerBackendError(RuntimeError):
    """A reasoner backend failed to answer (server down, timeout); raised by backends."""


def canonical_category(label: str) -> str:
    """ "TV monitor" / "tv_monitor" -> "tv_monitor": the form categories are compared in."""
    return normalize_text(label).replace(" ", "_")


# ==== protocols ==========================================================================
@dataclass(frozen=True, eq=False)  # identity equality: the mask is an array
class Detection:
    """One detected object.

    category: the label the detector claims (canonical form); score: confidence in [0, 1];
    bbox_xyxy: pixel box (x0, y0, x1, y1), x1/y1 exclusive; pixel_count: mask pixels;
    mask: (H, W) bool or None; instance_id: the semantic instance under the mask when the
    backend knows it (embedded backend; None for a hallucination or a real detector).
    With confusion noise the claimed category may differ from the instance's category.
    """

    category: str
    score: float
    bbox_xyxy: tuple[int, int, int, int]
    pixel_count: int
    mask: NDArray[np.bool_] | None = None
    instance_id: int | None = None


class Detector(Protocol):
    def detect(self, observation: Observation, categories: Sequence[str]) -> list[Detection]: ...


class ImageTextScorer(Protocol):
    def score(self, observation: Observation, text: str) -> float: ...


class RoomClassifier(Protocol):
    def classify(
        self, observation: Observation, mask: NDArray[np.bool_] | None = None
    ) -> tuple[str, float]: ...


class ObjectTagger(Protocol):
    def tags(self, observation: Observation, mask: NDArray[np.bool_] | None = None) -> list[str]: ...


# ==== semantic-image helpers =============================================================
def _semantic(observation: Observation) -> NDArray[np.int32]:
    if observation.semantic_ids is None:
        raise PerceptionError("the embedded perception backends need observation.semantic_ids")
    return observation.semantic_ids


def _instance_counts(semantic: NDArray[np.int32], mask: NDArray[np.bool_] | None) -> dict[int, int]:
    """Pixel count of every instance id > 0 (inside `mask` when given)."""
    values = semantic if mask is None else semantic[mask]
    values = values[values > 0]
    if values.size == 0:
        return {}
    counts = np.bincount(values.ravel())
    ids = np.flatnonzero(counts)
    return {int(i): int(counts[i]) for i in ids}


def category_pixels(
    observation: Observation, instance_categories: Mapping[int, str], mask: NDArray[np.bool_] | None = None
) -> dict[str, int]:
    """Pixels per canonical category in view (inside `mask`); ids without a category are skipped."""
    out: dict[str, int] = {}
    for instance_id, n in _instance_counts(_semantic(observation), mask).items():
        category = instance_categories.get(instance_id)
        if category is not None:
            key = canonical_category(category)
            out[key] = out.get(key, 0) + n
    return out


def _area(observation: Observation, mask: NDArray[np.bool_] | None) -> int:
    return int(mask.sum()) if mask is not None else int(_semantic(observation).size)


# ==== detector ===========================================================================
class DetectorNoise(BaseModel):
    """Seeded noise of `SemanticDetector`; draws are independent per frame (real misses are correlated)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    miss_probability: float = Field(
        default=0.1, ge=0, le=1, description="P(a visible instance is not reported) per frame."
    )
    false_positive_rate: float = Field(
        default=0.02, ge=0, le=1, description="P(one hallucinated box) per frame and per queried category."
    )
    confusion: dict[str, dict[str, float]] = Field(
        default_factory=lambda: {
            "chair": {"sofa": 0.03, "seating": 0.05},
            "sofa": {"chair": 0.03, "seating": 0.05},
            "seating": {"chair": 0.08, "sofa": 0.08},
        },
        description="true category -> {reported category: probability} per detection; rows sum to <= 1.",
    )
    min_pixels: int = Field(
        default=50, ge=1, description="Instances with fewer visible pixels are never detected (px)."
    )
    true_score_range: tuple[float, float] = Field(
        default=(0.6, 0.95), description="Score of a real detection, uniform."
    )
    false_score_range: tuple[float, float] = Field(
        default=(0.3, 0.6), description="Score of a hallucination, uniform."
    )
    false_box_frac: tuple[float, float] = Field(
        default=(0.05, 0.2),
        description="Side of a hallucinated box as a fraction of the image side, uniform.",
    )

    @field_validator("confusion")
    @classmethod
    def _rows_are_distributions(cls, value: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
        out: dict[str, dict[str, float]] = {}
        for true, row in value.items():
            if any(p < 0 for p in row.values()) or sum(row.values()) > 1 + 1e-9:
                raise ValueError(f"confusion row {true!r} must hold probabilities summing to <= 1")
            out[canonical_category(true)] = {canonical_category(k): float(v) for k, v in sorted(row.items())}
        return out

    @classmethod
    def perfect(cls) -> DetectorNoise:
        """No misses, no hallucinations, no confusion."""
        return cls(miss_probability=0.0, false_positive_rate=0.0, confusion={})


class SemanticDetector:
    """Detector over the semantic image with `DetectorNoise`.

    Deterministic for a seed: every random draw is keyed by (seed, episode key, frame step,
    instance id or queried category), so the same frame gives the same detections however
    often and in whatever order it is queried. Call `reset(episode_key)` between episodes
    so that step k of two episodes does not share draws.
    """

    def __init__(
        self, instance_categories: Mapping[int, str], noise: DetectorNoise | None = None, seed: int = 0
    ) -> None:
        self.instance_categories = {int(k): canonical_category(v) for k, v in instance_categories.items()}
        self.noise = noise or DetectorNoise()
        self.seed = int(seed) & 0xFFFFFFFF
        self.episode_key = 0

    def reset(self, episode_key: int) -> None:
        self.episode_key = int(episode_key) & 0xFFFFFFFF

    def _rng(self, step: int, key: int, salt: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.episode_key, max(int(step), 0), key & 0xFFFFFFFF, salt])

    def _reported(self, true_category: str, u: float) -> str:
        acc = 0.0
        for other, p in self.noise.confusion.get(true_category, {}).items():
            acc += p
            if u < acc:
                return other
        return true_category

    def detect(self, observation: Observation, categories: Sequence[str]) -> list[Detection]:
        """Detections of the queried categories, highest score first."""
        semantic = _semantic(observation)
        wanted = {canonical_category(c) for c in categories}
        noise = self.noise
        out: list[Detection] = []
        for instance_id, n in sorted(_instance_counts(semantic, None).items()):
            true_category = self.instance_categories.get(instance_id)
            if true_category is None or n < noise.min_pixels:
                continue
            rng = self._rng(observation.step, instance_id, 0)
            missed = rng.random() < noise.miss_probability
            reported = self._reported(true_category, float(rng.random()))
            score = float(rng.uniform(*noise.true_score_range))
            if missed or reported not in wanted:
                continue
            mask = semantic == instance_id
            rows, cols = np.nonzero(mask)
            bbox = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
            out.append(Detection(reported, score, bbox, n, mask, instance_id))
        h, w = semantic.shape
        for category in sorted(wanted):
            rng = self._rng(observation.step, zlib.crc32(category.encode()), 1)
            if rng.random() >= noise.false_positive_rate:
                continue
            bw = max(1, round(w * rng.uniform(*noise.false_box_frac)))
            bh = max(1, round(h * rng.uniform(*noise.false_box_frac)))
            while bw * bh < noise.min_pixels and (bw < w or bh < h):
                bw, bh = min(w, bw + 1), min(h, bh + 1)
            x0, y0 = int(rng.integers(0, w - bw + 1)), int(rng.integers(0, h - bh + 1))
            mask = np.zeros((h, w), bool)
            mask[y0 : y0 + bh, x0 : x0 + bw] = True
            score = float(rng.uniform(*noise.false_score_range))
            out.append(Detection(category, score, (x0, y0, x0 + bw, y0 + bh), bw * bh, mask, None))
        return sorted(out, key=lambda d: (-d.score, d.category, d.instance_id or 0))


# ==== scorer, room classifier, tagger ====================================================
class SemanticViewConfig(BaseModel):
    """How the embedded scorer, room classifier and tagger weigh what is in view."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    saturation_share: float = Field(
        default=0.02,
        gt=0,
        le=1,
        description="Pixel share (of the image or mask) at which a category counts fully.",
    )
    min_pixel_share: float = Field(
        default=2e-4, ge=0, le=1, description="Categories below this share are not in view."
    )
    room_evidence_floor: float = Field(
        default=0.05, gt=0, le=1, description="Least P(category | room) in the room classifier's likelihood."
    )
    tag_ignore: tuple[str, ...] = Field(
        default=("wall", "floor", "ceiling"), description="Categories never given as tags."
    )


def _shares(
    observation: Observation,
    instance_categories: Mapping[int, str],
    mask: NDArray[np.bool_] | None,
    config: SemanticViewConfig,
) -> dict[str, float]:
    area = _area(observation, mask)
    if area == 0:
        return {}
    shares = {c: n / area for c, n in category_pixels(observation, instance_categories, mask).items()}
    return {c: s for c, s in shares.items() if s >= config.min_pixel_share}


class SemanticScorer:
    """Image–text relevance from the categories in view (the embedded BLIP-2 stand-in).

    The text is resolved to a category or room type t (`CooccurrencePriors.resolve`, so a
    VLFM-style prompt "Seems like there is a toilet ahead." works). Then

        score = max over visible non-structural categories c of  r(t, c) · min(1, share_c / saturation_share)

    with r(t, c) = P(t | c) (co-occurrence; 1 when c is t) for an object, P(t | c) as a
    room posterior for a room type, and identity for structure (railings count for
    stairs). A sink in full view therefore scores ≈ 0.48 for "toilet", a bathtub 1.0, a bed
    0. Text naming nothing known scores 0.
    """

    def __init__(
        self,
        instance_categories: Mapping[int, str],
        priors: CooccurrencePriors = DEFAULT_PRIORS,
        config: SemanticViewConfig | None = None,
    ) -> None:
        self.instance_categories = dict(instance_categories)
        self.priors = priors
        self.config = config or SemanticViewConfig()

    def relevance(self, target: str, category: str) -> float:
        if target in STAIR_CATEGORIES:
            return 1.0 if category in STAIR_CATEGORIES else 0.0
        if target in STRUCTURE_CATEGORIES or category in STRUCTURE_CATEGORIES:
            return 1.0 if target == category else 0.0
        if target in self.priors.room_types:
            return self.priors.p_room_given_object(target, category)
        return self.priors.p_object_given_object(target, category)

    def score(self, observation: Observation, text: str) -> float:
        target = self.priors.resolve(text)
        if target is None:
            return 0.0
        best = 0.0
        for category, share in _shares(observation, self.instance_categories, None, self.config).items():
            weight = min(1.0, share / self.config.saturation_share)
            best = max(best, self.relevance(target, category) * weight)
        return float(min(1.0, max(0.0, best)))


class SemanticRoomClassifier:
    """Room type from the objects in view (inside `mask`), never from the room annotation.

    Presence-only naive Bayes over the priors (`CooccurrencePriors.room_posterior`) with
    each category weighted by min(1, share / saturation_share); returns the most probable
    room type and its posterior. It is wrong when the objects mislead (a bathtub seen
    through a bedroom door) and returns ("unknown", 0.0) when no furnishing is in view.
    """

    def __init__(
        self,
        instance_categories: Mapping[int, str],
        priors: CooccurrencePriors = DEFAULT_PRIORS,
        config: SemanticViewConfig | None = None,
    ) -> None:
        self.instance_categories = dict(instance_categories)
        self.priors = priors
        self.config = config or SemanticViewConfig()

    def classify(self, observation: Observation, mask: NDArray[np.bool_] | None = None) -> tuple[str, float]:
        shares = _shares(observation, self.instance_categories, mask, self.config)
        weights = {
            c: min(1.0, s / self.config.saturation_share)
            for c, s in shares.items()
            if c not in STRUCTURE_CATEGORIES and c in self.priors.categories
        }
        if not weights:
            return UNKNOWN_ROOM, 0.0
        posterior = self.priors.room_posterior(weights, self.config.room_evidence_floor)
        best = max(self.priors.room_types, key=lambda r: posterior.get(r, 0.0))  # ties: table order
        return best, float(posterior.get(best, 0.0))


class SemanticTagger:
    """Categories in view (inside `mask`), most pixels first (the embedded RAM stand-in).

    Wall, floor and ceiling are left out (`tag_ignore`); door frames, stairs and railings
    are kept because they matter to the reasoner.
    """

    def __init__(
        self, instance_categories: Mapping[int, str], config: SemanticViewConfig | None = None
    ) -> None:
        self.instance_categories = dict(instance_categories)
        self.config = config or SemanticViewConfig()

    def tags(self, observation: Observation, mask: NDArray[np.bool_] | None = None) -> list[str]:
        shares = _shares(observation, self.instance_categories, mask, self.config)
        ignore = {canonical_category(c) for c in self.config.tag_ignore}
        return [c for c, _ in sorted(shares.items(), key=lambda item: (-item[1], item[0])) if c not in ignore]


# ==== image regions split by door frames =================================================
@dataclass(frozen=True)
class ImageRegion:
    """A vertical band of the image, columns [col_start, col_end).

    kind: "door" (the columns under a door frame: what is seen through that door), "side"
    (between or beside door frames: this side of the doors), "view" (no door in view: the
    whole image). bearing_rad: direction of the band's centre column relative to the
    camera heading (left positive, like yaw); span_rad: its angular width.
    """

    col_start: int
    col_end: int
    kind: RegionKind
    bearing_rad: float
    span_rad: float
    door_instance_id: int | None = None

    def mask(self, shape: tuple[int, int]) -> NDArray[np.bool_]:
        """(H, W) bool mask of the band."""
        out = np.zeros(shape, bool)
        out[:, self.col_start : self.col_end] = True
        return out


def _bearing(col: float, K: NDArray[np.float64]) -> float:
    return -math.atan2(col - float(K[0, 2]), float(K[0, 0]))


def split_by_doorframes(
    observation: Observation,
    instance_categories: Mapping[int, str],
    door_frame_categories: Sequence[str] = ("door_frame",),
    min_door_pixels: int = 4,
    min_region_frac: float = 0.05,
) -> list[ImageRegion]:
    """Cut the image into column bands at the door frames in view, left to right.

    Each door-frame instance with at least `min_door_pixels` pixels gives a "door" band from
    its leftmost to its rightmost column (the lintel spans the opening, so the band is what
    is seen through the door); overlapping bands merge. A door band narrower than
    `min_region_frac` of the image width (a frame seen edge-on in a side wall, or far away:
    too little shows through it) only cuts the image at its centre column. The columns
    left between and beside the doors, split at those cuts, are "side" bands; a side band
    narrower than `min_region_frac` is absorbed by its left neighbour (the right one at the
    image's left edge), so the bands always tile the image. With no door frame in view,
    one "view" band covers everything.
    """
    semantic = _semantic(observation)
    w = semantic.shape[1]
    door_labels = {canonical_category(c) for c in door_frame_categories}
    door_ids = {i for i, c in instance_categories.items() if canonical_category(c) in door_labels}
    spans: list[list[int]] = []  # [start, end, instance id, pixels]
    for instance_id, n in _instance_counts(semantic, None).items():
        if instance_id not in door_ids or n < min_door_pixels:
            continue
        cols = np.flatnonzero((semantic == instance_id).any(axis=0))
        spans.append([int(cols.min()), int(cols.max()) + 1, instance_id, n])
    spans.sort()
    merged: list[list[int]] = []
    for span in spans:
        if merged and span[0] < merged[-1][1]:
            last = merged[-1]
            last[1] = max(last[1], span[1])
            if span[3] > last[3]:
                last[2], last[3] = span[2], span[3]
        else:
            merged.append(list(span))
    if not merged:
        return [ImageRegion(0, w, "view", _bearing((w - 1) / 2, observation.K), _span(0, w, observation.K))]
    min_cols = max(1, math.ceil(min_region_frac * w))
    doors: list[tuple[int, int, int | None]] = [(s, e, i) for s, e, i, _ in merged if e - s >= min_cols]
    cuts = sorted({(s + e) // 2 for s, e, _, _ in merged if e - s < min_cols})
    bands: list[list[Any]] = []  # [start, end, kind, door id], left to right
    cursor = 0
    for start, end, door_id in [*doors, (w, w, None)]:
        edges = [cursor, *(c for c in cuts if cursor < c < start), start]
        bands.extend([a, b, "side", None] for a, b in itertools.pairwise(edges) if b > a)
        if end > start:
            bands.append([start, end, "door", door_id])
        cursor = end
    tiled: list[list[Any]] = []
    for k, band in enumerate(bands):
        if band[2] == "side" and band[1] - band[0] < min_cols and (tiled or k + 1 < len(bands)):
            if tiled:  # the band on the left takes it
                tiled[-1][1] = band[1]
            else:  # the first band: the band on the right takes it
                bands[k + 1][0] = band[0]
            continue
        tiled.append(band)
    return [
        ImageRegion(s, e, kind, _bearing((s + e - 1) / 2, observation.K), _span(s, e, observation.K), door)
        for s, e, kind, door in tiled
    ]


def _span(col_start: int, col_end: int, K: NDArray[np.float64]) -> float:
    return _bearing(col_start - 0.5, K) - _bearing(col_end - 0.5, K)


# ==== reasoner: questions, answers, validation ===========================================
def describe_view(room_type: str, objects: Sequence[str], max_objects: int = 6) -> str:
    """Short text of a region or keypoint: "bathroom with sink, towel"."""
    room = (
        room_type.replace("_", " ") if room_type and room_type != UNKNOWN_ROOM else "a region of unknown type"
    )
    shown = [o.replace("_", " ") for o in list(objects)[:max_objects]]
    return f"{room} with {', '.join(shown)}" if shown else f"{room} with no objects recognised"


@dataclass(frozen=True)
class RegionDescription:
    """One candidate of slow thinking: a region's room type and objects, and where it lies.

    direction: free text for the prompt ("left door", "ahead"); frontier_id: the frontier
    the region leads to, if the caller matched one.
    """

    room_type: str
    objects: tuple[str, ...] = ()
    direction: str = ""
    frontier_id: int | None = None

    def text(self) -> str:
        where = f" ({self.direction})" if self.direction else ""
        return describe_view(self.room_type, self.objects) + where


@dataclass(frozen=True)
class KeypointSummary:
    """What the reasoner sees of a keypoint: its room type, objects, floor and description."""

    id: int
    room_type: str
    objects: tuple[str, ...]
    floor: int
    description: str = ""

    def text(self) -> str:
        extra = f"; {self.description}" if self.description else ""
        return f"floor {self.floor}: {describe_view(self.room_type, self.objects)}{extra}"


def keypoint_summaries(graph: KeypointGraph, floor_id: int | None = None) -> list[KeypointSummary]:
    """Summaries of the graph's keypoints (of one floor when given), by id."""
    keypoints = graph.keypoints() if floor_id is None else graph.keypoints_on(floor_id)
    return [
        KeypointSummary(k.id, graph.room_type(k.room_id), tuple(k.objects), k.floor_id, k.description)
        for k in keypoints
    ]


@dataclass(frozen=True)
class Situation:
    """What fine-grained action generation knows about the robot's surroundings.

    free_directions: the subset of "forward", "left", "right", "back" with free space next
    to the robot; goal_bearing_rad: direction of the goal relative to the heading (left
    positive), None if unknown; goal_distance_m: distance to it (m), None if unknown;
    max_actions: most actions in one answer; turn_angle_rad, forward_step_m: action sizes.
    """

    free_directions: tuple[str, ...]
    goal_bearing_rad: float | None = None
    goal_distance_m: float | None = None
    max_actions: int = 4
    turn_angle_rad: float = math.radians(30.0)
    forward_step_m: float = 0.25
    description: str = ""


@dataclass(frozen=True)
class WaypointQuestion:
    target: str
    candidates: tuple[RegionDescription, ...]


@dataclass(frozen=True)
class KeypointQuestion:
    target: str
    keypoints: tuple[KeypointSummary, ...]
    purpose: KeypointPurpose


@dataclass(frozen=True)
class ActionQuestion:
    situation: Situation


Question = WaypointQuestion | KeypointQuestion | ActionQuestion


def render_prompt(question: Question) -> str:
    """The text a language-model backend is sent; it asks for a JSON answer."""
    if isinstance(question, WaypointQuestion):
        lines = [f"{i}: {c.text()}" for i, c in enumerate(question.candidates)]
        return (
            f"A robot is searching a building for a {question.target}. Its view is divided at the doorframes "
            "into regions:\n" + "\n".join(lines) + f"\nWhich region is the most promising to explore to find "
            f'the {question.target}? Answer only with JSON: {{"index": <region number>, "rationale": '
            '"<one sentence>"}.'
        )
    if isinstance(question, KeypointQuestion):
        lines = [f"keypoint {k.id}: {k.text()}" for k in question.keypoints]
        ask = (
            f"Which keypoints may show a {question.target} that was overlooked? List only plausible ones, "
            "best first; an empty list if none."
            if question.purpose == "verify_target"
            else "Which keypoints most likely lead to a staircase entrance? List them, best first."
        )
        return (
            f"A robot has finished exploring a floor while searching for a {question.target}. "
            "Keypoints it remembers:\n" + "\n".join(lines) + f"\n{ask} Answer only with JSON: "
            '{"ids": [<keypoint ids>], "rationale": "<one sentence>"}.'
        )
    s = question.situation
    goal = (
        "unknown"
        if s.goal_bearing_rad is None
        else f"{math.degrees(s.goal_bearing_rad):.0f} deg to the left"
        + ("" if s.goal_distance_m is None else f", {s.goal_distance_m:.2f} m away")
    )
    return (
        f"A robot is close to its goal but stuck. Free space: {', '.join(s.free_directions) or 'none'}. "
        f"Goal direction: {goal}. {s.description} Give at most {s.max_actions} actions from MOVE_FORWARD "
        f"({s.forward_step_m} m), TURN_LEFT, TURN_RIGHT ({math.degrees(s.turn_angle_rad):.0f} deg), LOOK_UP, "
        'LOOK_DOWN. Answer only with JSON: {"actions": [<names>], "rationale": "<one sentence>"}.'
    )


def _json_object(raw: object) -> dict[str, Any]:
    if isinstance(raw, dict):
        return raw
    if not isinstance(raw, str):
        raise ReasonerAnswerError(f"answer is a {type(raw).__name__}, not text")
    start, end = raw.find("{"), raw.rfind("}")
    if start < 0 or end <= start:
        raise ReasonerAnswerError(f"no JSON object in answer {raw[:80]!r}")
    try:
        value = json.loads(raw[start : end + 1])
    except json.JSONDecodeError as err:
        raise ReasonerAnswerError(f"answer is not valid JSON: {err}") from err
    if not isinstance(value, dict):
        raise ReasonerAnswerError("answer JSON is not an object")
    return value


def _rationale(obj: Mapping[str, Any]) -> str:
    value = obj.get("rationale", "")
    return value if isinstance(value, str) else str(value)


def _strict_int(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ReasonerAnswerError(f"{value!r} is not an integer")
    if isinstance(value, str):
        if not re.fullmatch(r"\s*-?\d+\s*", value):
            raise ReasonerAnswerError(f"{value!r} is not an integer")
        return int(value)
    return value


def parse_waypoint_answer(raw: object, n_candidates: int) -> tuple[int, str]:
    """{"index": i, "rationale": ...} (or a bare integer) with 0 <= i < n_candidates."""
    if isinstance(raw, str) and re.fullmatch(r"\s*\d+\s*", raw):
        index, rationale = int(raw), ""
    else:
        obj = _json_object(raw)
        if "index" not in obj:
            raise ReasonerAnswerError("answer has no 'index'")
        index, rationale = _strict_int(obj["index"]), _rationale(obj)
    if not 0 <= index < n_candidates:
        raise ReasonerAnswerError(f"index {index} out of range 0..{n_candidates - 1}")
    return index, rationale


def parse_keypoint_answer(raw: object, valid_ids: Sequence[int]) -> tuple[list[int], str]:
    """{"ids": [...], "rationale": ...}; every id must be offered; repeats are dropped."""
    obj = _json_object(raw)
    ids = obj.get("ids")
    if not isinstance(ids, list):
        raise ReasonerAnswerError("answer has no 'ids' list")
    valid = set(valid_ids)
    out: list[int] = []
    for value in ids:
        kp_id = _strict_int(value)
        if kp_id not in valid:
            raise ReasonerAnswerError(f"keypoint {kp_id} was not offered")
        if kp_id not in out:
            out.append(kp_id)
    return out, _rationale(obj)


def parse_actions_answer(raw: object, max_actions: int) -> tuple[list[Action], str]:
    """{"actions": [names or values], "rationale": ...}: 1..max_actions actions, STOP not allowed."""
    obj = _json_object(raw)
    values = obj.get("actions")
    if not isinstance(values, list) or not values:
        raise ReasonerAnswerError("answer has no non-empty 'actions' list")
    if len(values) > max_actions:
        raise ReasonerAnswerError(f"{len(values)} actions, at most {max_actions} allowed")
    actions: list[Action] = []
    for value in values:
        try:
            action = Action[value.strip().upper()] if isinstance(value, str) else Action(_strict_int(value))
        except (KeyError, ValueError) as err:
            raise ReasonerAnswerError(f"{value!r} is not an action") from err
        if action is Action.STOP:
            raise ReasonerAnswerError("STOP is not a fine-grained action")
        actions.append(action)
    return actions, _rationale(obj)


@dataclass
class ReasonerStats:
    """Counters of reasoner calls and fallbacks per question kind, plus the latest errors."""

    calls: Counter[str] = field(default_factory=Counter)
    fallbacks: Counter[str] = field(default_factory=Counter)
    recent_errors: deque[str] = field(default_factory=lambda: deque(maxlen=20))

    @property
    def total_calls(self) -> int:
        return sum(self.calls.values())

    @property
    def total_fallbacks(self) -> int:
        return sum(self.fallbacks.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "calls": dict(self.calls),
            "fallbacks": dict(self.fallbacks),
            "recent_errors": list(self.recent_errors),
        }


@dataclass(frozen=True)
class ReasonerExchange:
    """The last question asked: kind, prompt, raw answer, parsed answer, whether it fell back and why."""

    kind: str
    prompt: str
    raw: str
    answer: object
    fallback: bool
    error: str = ""


class Reasoner(Protocol):
    """The MLLM's three questions (Sec. 3.5 slow thinking, 3.6 recovery, 3.7 reminiscing)."""

    def choose_waypoint(self, target: str, candidates: Sequence[RegionDescription]) -> tuple[int, str]: ...

    def choose_keypoints(
        self, target: str, keypoints: Sequence[KeypointSummary], purpose: KeypointPurpose
    ) -> tuple[list[int], str]: ...

    def fine_grained_actions(self, situation: Situation) -> list[Action]: ...


class RawReasoner(Protocol):
    """A backend that answers a question in text (JSON expected; raise ReasonerBackendError on failure)."""

    def answer(self, question: Question, prompt: str) -> str: ...


def fallback_actions(situation: Situation) -> list[Action]:
    """The guarded fallback: one step forward if free, else a turn toward the goal side (left by default)."""
    if "forward" in situation.free_directions:
        return [Action.MOVE_FORWARD]
    right = situation.goal_bearing_rad is not None and situation.goal_bearing_rad < 0
    return [Action.TURN_RIGHT if right else Action.TURN_LEFT]


class GuardedReasoner:
    """Asks a `RawReasoner`, validates the answer, and falls back on garbage.

    Fallbacks (each logged at WARNING and counted in `stats.fallbacks[kind]`):
    waypoint -> candidate 0 (the caller orders candidates by its own preference, e.g. J(f));
    verify_target -> no keypoint (go on to look for stairs); find_stairs -> all keypoints in
    the given order; actions -> `fallback_actions`. `last_exchange` keeps the latest
    question and answer for the per-step record.
    """

    def __init__(self, answerer: RawReasoner, stats: ReasonerStats | None = None) -> None:
        self.answerer = answerer
        self.stats = stats if stats is not None else ReasonerStats()
        self.last_exchange: ReasonerExchange | None = None

    def _ask(self, kind: str, question: Question, parse: Any, fallback: Any) -> Any:
        prompt = render_prompt(question)
        self.stats.calls[kind] += 1
        raw = ""
        try:
            raw = self.answerer.answer(question, prompt)
            answer = parse(raw)
        except (ReasonerAnswerError, ReasonerBackendError, TimeoutError, OSError) as err:
            error = f"{kind}: {type(err).__name__}: {err}"
            log.warning("reasoner answer rejected, using the fallback (%s)", error)
            self.stats.fallbacks[kind] += 1
            self.stats.recent_errors.append(error)
            answer = fallback
            self.last_exchange = ReasonerExchange(kind, prompt, str(raw), answer, True, error)
            return answer
        self.last_exchange = ReasonerExchange(kind, prompt, str(raw), answer, False)
        return answer

    def choose_waypoint(self, target: str, candidates: Sequence[RegionDescription]) -> tuple[int, str]:
        """Index of the candidate to explore, and the rationale."""
        if not candidates:
            raise ValueError("choose_waypoint needs at least one candidate")
        question = WaypointQuestion(target, tuple(candidates))
        return self._ask(
            "waypoint",
            question,
            lambda raw: parse_waypoint_answer(raw, len(candidates)),
            (0, "fallback: first candidate"),
        )

    def choose_keypoints(
        self, target: str, keypoints: Sequence[KeypointSummary], purpose: KeypointPurpose
    ) -> tuple[list[int], str]:
        """Keypoint ids to revisit, best first, and the rationale."""
        if purpose not in ("verify_target", "find_stairs"):
            raise ValueError(f"unknown keypoint purpose {purpose!r}")
        question = KeypointQuestion(target, tuple(keypoints), purpose)
        ids = [k.id for k in keypoints]
        fallback = (
            ([], "fallback: nothing to verify")
            if purpose == "verify_target"
            else (ids, "fallback: keypoints in the given order")
        )
        return self._ask(purpose, question, lambda raw: parse_keypoint_answer(raw, ids), fallback)

    def fine_grained_actions(self, situation: Situation) -> list[Action]:
        """A short action sequence toward the goal (never STOP)."""
        if situation.max_actions < 1:
            raise ValueError("max_actions must be at least 1")
        actions, _ = self._ask(
            "actions",
            ActionQuestion(situation),
            lambda raw: parse_actions_answer(raw, situation.max_actions),
            (fallback_actions(situation), "fallback"),
        )
        return list(actions)


# ==== the embedded commonsense backend ===================================================
class ReasonerConfig(BaseModel):
    """Scores of the embedded commonsense reasoner."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    passage_value_factor: float = Field(
        default=1.0,
        ge=0,
        description="A hallway or unknown region is worth this times P(target) of an unseen room (it leads on).",
    )
    verify_min_score: float = Field(
        default=0.5, ge=0, le=1, description="Least target likelihood of a keypoint to verify."
    )
    stairs_hallway_score: float = Field(
        default=0.3, ge=0, le=1, description="Stair likelihood of a hallway keypoint."
    )
    stairs_unknown_score: float = Field(
        default=0.1, ge=0, le=1, description="Stair likelihood of an unknown-room keypoint."
    )
    stairs_room_score: float = Field(
        default=0.05, ge=0, le=1, description="Stair likelihood of any other keypoint."
    )


class PriorAnswerer:
    """Answers the reasoner's questions from co-occurrence priors and text similarity, as JSON text.

    Region/keypoint likelihood of target t: 1 if t is among its objects; else the noisy-or
    of a room term and an object term. Room term: P(t | room type) for a known room; for a
    hallway or unknown room, max(P(t | room), passage_value_factor · P(t)) because it leads
    to rooms not yet seen. Object term: max over its objects o of P(t | o). Ties go to the
    earlier candidate. Stair likelihood: 1 with stairs/railing in the objects or a
    description mentioning stairs, else a per-room-type constant (hallways highest).
    """

    def __init__(
        self, priors: CooccurrencePriors = DEFAULT_PRIORS, config: ReasonerConfig | None = None
    ) -> None:
        self.priors = priors
        self.config = config or ReasonerConfig()

    def _target(self, target: str) -> str:
        return self.priors.resolve(target) or canonical_category(target)

    def _room(self, room_type: str) -> str:
        resolved = self.priors.resolve(room_type) if room_type else None
        return resolved if resolved is not None and resolved in self.priors.room_types else UNKNOWN_ROOM

    def _objects(self, objects: Sequence[str]) -> list[str]:
        return [self.priors.resolve(o) or canonical_category(o) for o in objects]

    def target_likelihood(self, target: str, room_type: str, objects: Sequence[str]) -> float:
        t, room, objs = self._target(target), self._room(room_type), self._objects(objects)
        if t in objs:
            return 1.0
        p_room = self.priors.p_object_given_room(t, room) if room != UNKNOWN_ROOM else 0.0
        if room in (UNKNOWN_ROOM, "hallway"):
            p_room = max(p_room, self.config.passage_value_factor * self.priors.marginal(t))
        p_obj = max(
            (self.priors.p_object_given_object(t, o) for o in objs if o not in STRUCTURE_CATEGORIES),
            default=0.0,
        )
        return 1.0 - (1.0 - min(1.0, p_room)) * (1.0 - p_obj)

    def stair_likelihood(self, summary: KeypointSummary) -> float:
        objs = set(self._objects(summary.objects))
        words = normalize_text(summary.description).split()
        if objs & STAIR_CATEGORIES or any(text_similarity(w, "stairs") >= 0.6 for w in words):
            return 1.0
        room = self._room(summary.room_type)
        if room == "hallway":
            return self.config.stairs_hallway_score
        return self.config.stairs_unknown_score if room == UNKNOWN_ROOM else self.config.stairs_room_score

    def answer(self, question: Question, prompt: str) -> str:
        del prompt  # the embedded backend reads the typed question
        if isinstance(question, WaypointQuestion):
            scores = [
                self.target_likelihood(question.target, c.room_type, c.objects) for c in question.candidates
            ]
            best = int(np.argmax(scores))
            return json.dumps(
                {
                    "index": best,
                    "rationale": f"{question.candidates[best].text()} scores "
                    f"{scores[best]:.2f} for a {question.target} (others "
                    f"{', '.join(f'{s:.2f}' for s in scores)})",
                }
            )
        if isinstance(question, KeypointQuestion):
            if question.purpose == "verify_target":
                scored = [
                    (self.target_likelihood(question.target, k.room_type, k.objects), k)
                    for k in question.keypoints
                ]
                scored = [(s, k) for s, k in scored if s >= self.config.verify_min_score]
                why = f"plausible places for a {question.target}"
            else:
                scored = [(self.stair_likelihood(k), k) for k in question.keypoints]
                why = "likely staircase entrances"
            order = sorted(range(len(scored)), key=lambda i: (-scored[i][0], i))
            ids = [scored[i][1].id for i in order]
            detail = ", ".join(f"{scored[i][1].id}:{scored[i][0]:.2f}" for i in order)
            return json.dumps({"ids": ids, "rationale": f"{why}: {detail or 'none'}"})
        return json.dumps(self._actions(question.situation))

    def _actions(self, s: Situation) -> dict[str, Any]:
        free = [d for d in DIRECTION_BEARINGS if d in s.free_directions]
        goal = s.goal_bearing_rad if s.goal_bearing_rad is not None else 0.0
        goal = (goal + math.pi) % (2 * math.pi) - math.pi
        if not free:
            n = min(s.max_actions, max(1, round(math.pi / s.turn_angle_rad)))
            return {"actions": ["TURN_LEFT"] * n, "rationale": "no free direction: turn around to look"}

        def gap(d: str) -> float:
            return abs((DIRECTION_BEARINGS[d] - goal + math.pi) % (2 * math.pi) - math.pi)

        sector = min(DIRECTION_BEARINGS, key=gap)
        heading = goal if sector in free else DIRECTION_BEARINGS[min(free, key=gap)]
        turns = round(heading / s.turn_angle_rad)
        actions = ["TURN_LEFT" if turns > 0 else "TURN_RIGHT"] * min(abs(turns), s.max_actions)
        steps = 1 if s.goal_distance_m is None else max(1, math.ceil(s.goal_distance_m / s.forward_step_m))
        actions += ["MOVE_FORWARD"] * min(steps, s.max_actions - len(actions))
        return {
            "actions": actions,
            "rationale": f"head {math.degrees(heading):.0f} deg "
            f"({'toward the goal' if sector in free else 'the free side nearest the goal'}) and advance",
        }


class CommonsenseReasoner(GuardedReasoner):
    """The embedded `Reasoner`: `PriorAnswerer` behind the same validation as a real MLLM."""

    def __init__(
        self,
        priors: CooccurrencePriors = DEFAULT_PRIORS,
        config: ReasonerConfig | None = None,
        stats: ReasonerStats | None = None,
    ) -> None:
        super().__init__(PriorAnswerer(priors, config), stats)
