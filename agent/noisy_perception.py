"""Noisy embedded perception: the scorer, room classifier, tagger and doorframe split with their noise.

Each wrapper holds an embedded backend (agent/embedded_perception.py), its noise model
(agent/perception_noise.py) and the agent's shared `NoiseDraws`; a wrapper without noise
answers as the backend does. `embedded_perception_set` builds all five from a
`PerceptionNoise` block; `EpisodeKeyedDetector` passes the agent's per-episode reset on to
the draws, so that every component's draws change with the episode.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from aerrnav.agent.detector_noise import DetectorNoise
from aerrnav.agent.doorframes import ImageRegion, perturb_regions
from aerrnav.agent.embedded_perception import (
    SemanticDetector,
    SemanticRoomClassifier,
    SemanticScorer,
    SemanticTagger,
    _shares,
)
from aerrnav.agent.perception import Detection, Detector, ImageTextScorer, ObjectTagger, RoomClassifier
from aerrnav.agent.perception_noise import (
    DoorframeNoise,
    NoiseDraws,
    PerceptionNoise,
    RoomNoise,
    ScorerNoise,
    TaggerNoise,
)
from aerrnav.agent.priors import DEFAULT_PRIORS, STRUCTURE_CATEGORIES, UNKNOWN_ROOM, CooccurrencePriors
from aerrnav.datasets.env import Observation
from numpy.typing import NDArray

_SCORE, _DISTRACTOR, _ROOM, _TAG, _DOOR = 11, 12, 13, 14, 15  # salts: one stream per kind of draw


def _crc(text: str) -> int:
    return zlib.crc32(text.encode())


def mask_key(mask: NDArray[np.bool_] | None) -> int:
    """A key of a mask for the draws (0: the whole image): the same region draws the same."""
    return 0 if mask is None else zlib.crc32(np.packbits(mask).tobytes()) | 1


class EpisodeKeyedDetector:
    """A detector whose `reset(episode_key)` also starts the episode of the shared draws."""

    def __init__(self, inner: Detector, draws: NoiseDraws) -> None:
        self.inner, self.draws = inner, draws

    def reset(self, episode_key: int) -> None:
        self.draws.reset(episode_key)
        reset = getattr(self.inner, "reset", None)
        if callable(reset):
            reset(episode_key)

    def detect(self, observation: Observation, categories: Sequence[str]) -> list[Detection]:
        return self.inner.detect(observation, categories)


class NoisyScorer:
    """`SemanticScorer` with `ScorerNoise`: distractors in view score like relevant categories, plus noise."""

    def __init__(self, inner: SemanticScorer, noise: ScorerNoise | None, draws: NoiseDraws) -> None:
        self.inner, self.noise, self.draws = inner, noise, draws

    def is_distractor(self, target: str, category: str) -> bool:
        """Whether `category` misleads the scorer about `target` in this episode (never the target itself)."""
        if self.noise is None or category == target or category in STRUCTURE_CATEGORIES:
            return False
        rng = self.draws.episode_rng(_crc(f"{target}|{category}"), _DISTRACTOR)
        return bool(rng.random() < self.noise.distractor_share)

    def score(self, observation: Observation, text: str) -> float:
        base = self.inner.score(observation, text)
        noise, target = self.noise, self.inner.priors.resolve(text)
        if noise is None:
            return base
        if target is not None:
            shares = _shares(observation, self.inner.instance_categories, None, self.inner.config)
            for category, share in shares.items():
                if self.is_distractor(target, category):
                    weight = min(1.0, share / self.inner.config.saturation_share)
                    base = max(base, noise.distractor_relevance * weight)
        jitter = float(self.draws.rng(observation.step, _crc(text), _SCORE).normal(0.0, noise.sigma))
        return float(min(1.0, max(0.0, base + jitter)))


class NoisyRoomClassifier:
    """`SemanticRoomClassifier` with `RoomNoise`: another room type now and then, lower confidence."""

    def __init__(self, inner: SemanticRoomClassifier, noise: RoomNoise | None, draws: NoiseDraws) -> None:
        self.inner, self.noise, self.draws = inner, noise, draws

    def classify(self, observation: Observation, mask: NDArray[np.bool_] | None = None) -> tuple[str, float]:
        room, p = self.inner.classify(observation, mask)
        noise = self.noise
        if noise is None or room == UNKNOWN_ROOM:
            return room, p
        rng = self.draws.rng(observation.step, mask_key(mask), _ROOM)
        others = [r for r in self.inner.priors.room_types if r != room]
        if others and rng.random() < noise.confusion_probability:
            return others[int(rng.integers(len(others)))], float(rng.uniform(*noise.confused_score_range))
        return room, float(p * noise.confidence_scale)


class NoisyTagger:
    """`SemanticTagger` with `TaggerNoise`: tags in view dropped, categories not in view added (last)."""

    def __init__(self, inner: SemanticTagger, noise: TaggerNoise | None, draws: NoiseDraws,
                 priors: CooccurrencePriors = DEFAULT_PRIORS) -> None:
        self.inner, self.noise, self.draws = inner, noise, draws
        self.vocabulary = tuple(c for c in priors.categories if c not in STRUCTURE_CATEGORIES)

    def tags(self, observation: Observation, mask: NDArray[np.bool_] | None = None) -> list[str]:
        true = self.inner.tags(observation, mask)
        noise = self.noise
        if noise is None:
            return true
        rng = self.draws.rng(observation.step, mask_key(mask), _TAG)
        kept = [t for t, u in zip(true, rng.random(len(true)), strict=True) if u >= noise.miss_probability]
        pool = [c for c in self.vocabulary if c not in true]
        n = min(len(pool), int(rng.poisson(noise.spurious_rate)))
        spurious = [pool[int(i)] for i in rng.choice(len(pool), n, replace=False)] if n else []
        return kept + spurious


class DoorframeNoiser:
    """The doorframe split's noise (`DoorframeNoise`): drops door bands, adds a false one; None: unchanged."""

    def __init__(self, noise: DoorframeNoise | None = None, draws: NoiseDraws | None = None) -> None:
        self.noise, self.draws = noise, draws or NoiseDraws()

    def perturb(self, observation: Observation, regions: list[ImageRegion]) -> list[ImageRegion]:
        noise = self.noise
        if noise is None or not regions:
            return regions
        rng = self.draws.rng(observation.step, 0, _DOOR)
        u = rng.random(len(regions))
        missed = {k for k, r in enumerate(regions) if r.kind == "door" and u[k] < noise.miss_probability}
        false_door = None
        if rng.random() < noise.false_rate:
            w = regions[-1].col_end
            width = max(1, round(w * rng.uniform(*noise.false_width_frac)))
            start = int(rng.integers(0, max(1, w - width + 1)))
            false_door = (start, start + width)
        if not missed and false_door is None:
            return regions
        return perturb_regions(regions, observation.K, missed, false_door)


@dataclass
class EmbeddedPerception:
    """The embedded detector, scorer, room classifier, tagger and doorframe noise of one agent."""

    detector: Detector
    scorer: ImageTextScorer
    rooms: RoomClassifier
    tagger: ObjectTagger
    doorframes: DoorframeNoiser


def embedded_perception_set(instance_categories: Mapping[int, str], noise: PerceptionNoise, seed: int = 0,
                            noisy_detector: bool = False) -> EmbeddedPerception:
    """The embedded backends with `noise` (resolved: the preset, then each component's block); a
    component without noise is the plain backend. The detector's noise: the block's, else
    `DetectorNoise()` when `noisy_detector`, else none."""
    levels = noise.resolved()
    draws = NoiseDraws(seed)
    detector_noise = levels.detector or (DetectorNoise() if noisy_detector else DetectorNoise.perfect())
    detector: Detector = SemanticDetector(instance_categories, detector_noise, seed)
    scorer: ImageTextScorer = SemanticScorer(instance_categories)
    rooms: RoomClassifier = SemanticRoomClassifier(instance_categories)
    tagger: ObjectTagger = SemanticTagger(instance_categories)
    if any(getattr(levels, c) is not None for c in ("scorer", "rooms", "tagger", "doorframes")):
        detector = EpisodeKeyedDetector(detector, draws)  # the agent's reset reaches the shared draws
    if levels.scorer is not None:
        scorer = NoisyScorer(SemanticScorer(instance_categories), levels.scorer, draws)
    if levels.rooms is not None:
        rooms = NoisyRoomClassifier(SemanticRoomClassifier(instance_categories), levels.rooms, draws)
    if levels.tagger is not None:
        tagger = NoisyTagger(SemanticTagger(instance_categories), levels.tagger, draws)
    return EmbeddedPerception(detector, scorer, rooms, tagger, DoorframeNoiser(levels.doorframes, draws))
