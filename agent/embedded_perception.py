"""The embedded perception backends over the simulator's semantic image, and its helpers.

They are an offline CPU stand-in for the paper's open-vocabulary models: `SemanticDetector`
takes Grounding-DINO/SAM's role, `SemanticScorer` BLIP-2's image–text similarity,
`SemanticRoomClassifier` Places365's and `SemanticTagger` RAM's. They read the simulator's
semantic instance image together with `instance_categories` (instance id -> category), the
semantic sensor's annotation given at construction (e.g.
`{i: info.category for i, info in scene.instances.items()}`). They never see the room
annotation of an instance, so room types are inferred from the objects in view and can be
wrong, as a Places365 classifier can. Commonsense comes from `agent/priors.py`, read off the
world's own furnishing table, which makes these backends optimistic compared with real
models (see that module). `DetectorNoise` (agent/detector_noise.py) perturbs the detector; the
other components' noise (scorer, room classifier, tagger, doorframes) and the `realistic` preset
are in agent/perception_noise.py, applied by the wrappers of agent/noisy_perception.py.
"""

from __future__ import annotations

import zlib
from collections.abc import Collection, Mapping, Sequence

import numpy as np
from aerrnav.agent.detector_noise import DetectorNoise, seen_miss_probability
from aerrnav.agent.noise_draws import NoiseDraws
from aerrnav.agent.perception import Detection, PerceptionError, canonical_category
from aerrnav.agent.priors import (
    DEFAULT_PRIORS,
    STAIR_CATEGORIES,
    STRUCTURE_CATEGORIES,
    UNKNOWN_ROOM,
    CooccurrencePriors,
)
from aerrnav.datasets.env import Observation
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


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
_SEEN, _PERSISTENT = 2, 3  # salts of the detector's seen-dependent misses and persistent false positives


class SemanticDetector:
    """Detector over the semantic image with `DetectorNoise`.

    Deterministic for a seed: every random draw is keyed by (seed, episode key, frame step,
    instance id or queried category; `NoiseDraws`), so the same frame gives the same detections
    however often and in whatever order it is queried. Call `reset(episode_key)` between
    episodes so that step k of two episodes does not share draws (and the persistent false
    positives change).
    """

    def __init__(
        self, instance_categories: Mapping[int, str], noise: DetectorNoise | None = None, seed: int = 0
    ) -> None:
        self.instance_categories = {int(k): canonical_category(v) for k, v in instance_categories.items()}
        self.noise = noise or DetectorNoise()
        self.draws = NoiseDraws(seed)

    @property
    def seed(self) -> int:
        return self.draws.seed

    @property
    def episode_key(self) -> int:
        return self.draws.episode_key

    def reset(self, episode_key: int) -> None:
        self.draws.reset(episode_key)

    def persistent_categories(self, instance_id: int, wanted: Collection[str]) -> list[str]:
        """The queried object categories this instance is taken for all episode long
        (`persistent_false_share`), never its own, never structure."""
        true_category = self.instance_categories.get(instance_id)
        share = self.noise.persistent_false_share
        if share <= 0 or true_category is None or true_category in STRUCTURE_CATEGORIES:
            return []
        return [c for c in sorted(wanted) if c != true_category and c not in STRUCTURE_CATEGORIES
                and self.draws.episode_rng(zlib.crc32(f"{c}|{instance_id}".encode()), _PERSISTENT).random() < share]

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
            rng = self.draws.rng(observation.step, instance_id, 0)
            missed = rng.random() < noise.miss_probability
            reported = self._reported(true_category, float(rng.random()))
            score = float(rng.uniform(*noise.true_score_range))
            mistaken = self.persistent_categories(instance_id, wanted)
            if missed or (reported not in wanted and not mistaken):
                continue
            mask = semantic == instance_id
            if noise.seen_dependent and (self.draws.rng(observation.step, instance_id, _SEEN).random()
                                         < seen_miss_probability(mask, observation.depth_m, noise)):
                continue
            rows, cols = np.nonzero(mask)
            bbox = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
            if reported in wanted:
                out.append(Detection(reported, score, bbox, n, mask, instance_id))
            for category in mistaken:
                key = zlib.crc32(f"{category}|{instance_id}".encode())
                fake = float(self.draws.rng(observation.step, key, _PERSISTENT).uniform(*noise.persistent_score_range))
                out.append(Detection(category, fake, bbox, n, mask, instance_id))
        h, w = semantic.shape
        for category in sorted(wanted):
            rng = self.draws.rng(observation.step, zlib.crc32(category.encode()), 1)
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


class _SemanticView:
    """What the embedded scorer and room classifier share: the semantic sensor's categories, the priors."""

    def __init__(
        self,
        instance_categories: Mapping[int, str],
        priors: CooccurrencePriors = DEFAULT_PRIORS,
        config: SemanticViewConfig | None = None,
    ) -> None:
        self.instance_categories = dict(instance_categories)
        self.priors = priors
        self.config = config or SemanticViewConfig()


class SemanticScorer(_SemanticView):
    """Image–text relevance from the categories in view (the embedded BLIP-2 stand-in).

    The text is resolved to a category or room type t (`CooccurrencePriors.resolve`, so a
    VLFM-style prompt "Seems like there is a toilet ahead." works). Then

        score = max over visible non-structural categories c of  r(t, c) · min(1, share_c / saturation_share)

    with r(t, c) = P(t | c) (co-occurrence; 1 when c is t) for an object, P(t | c) as a
    room posterior for a room type, and identity for structure (railings count for
    stairs). A sink in full view therefore scores ≈ 0.48 for "toilet", a bathtub 1.0, a bed
    0. Text naming nothing known scores 0.
    """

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


class SemanticRoomClassifier(_SemanticView):
    """Room type from the objects in view (inside `mask`), never from the room annotation.

    Presence-only naive Bayes over the priors (`CooccurrencePriors.room_posterior`) with
    each category weighted by min(1, share / saturation_share); returns the most probable
    room type and its posterior. It is wrong when the objects mislead (a bathtub seen
    through a bedroom door) and returns ("unknown", 0.0) when no furnishing is in view.
    """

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
