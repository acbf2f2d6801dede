"""Noise models of the embedded perception components, the `perception.noise` block and its presets.

The embedded backends (agent/embedded_perception.py) read the simulator's ground truth, so
every figure they give is an upper bound. Each component here has its own seeded noise model,
off by default:

- `detector`: `DetectorNoise` (misses, also rising with distance, small size and occlusion;
  hallucinated boxes; persistent false positives, a wrong object taken for the target all
  episode long; confusion; Grounding-DINO/SAM's role);
- `scorer`: `ScorerNoise` (Gaussian score noise, a per-episode bias toward distractor categories;
  BLIP-2's role);
- `rooms`: `RoomNoise` (room-type confusion, lower confidence; Places365's role);
- `tagger`: `TaggerNoise` (missed and spurious tags; RAM's role);
- `doorframes`: `DoorframeNoise` (missed and false doorframes: the slow-thinking trigger).

`PerceptionNoise.preset` picks the levels of every component at once (`none`, `realistic`);
a component's own block replaces its preset level. The `realistic` levels and where each
comes from are in `REALISTIC`'s models' descriptions below; a level no published figure
supports says that it is a guess. `NoiseDraws` makes every draw a function of (seed, episode
key, step, what is drawn), so a run is repeatable and independent of call order.
"""

from __future__ import annotations

import math
from typing import Literal

from aerrnav.agent.detector_noise import DetectorNoise
from aerrnav.agent.noise_draws import NoiseDraws as NoiseDraws  # re-exported: the wrappers' draws
from pydantic import BaseModel, ConfigDict, Field, model_validator
from pydantic.fields import FieldInfo


class _Noise(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


def _ordered(pair: tuple[float, float], name: str) -> None:
    if not 0.0 <= pair[0] <= pair[1] <= 1.0:
        raise ValueError(f"{name} must be (low, high) with 0 <= low <= high <= 1, got {pair}")


class ScorerNoise(_Noise):
    """Noise of the image-text scorer (BLIP-2 ITM's role): per-frame Gaussian noise, and distractors.

    A distractor is a category that the scorer, for this episode and target, wrongly finds
    relevant: in view, it scores `distractor_relevance` × its pixel weight (as a category of
    that relevance would), so the value map is pulled toward the same wrong objects episode-long.
    """

    sigma: float = Field(
        default=0.1, ge=0, le=1,
        description="Std of the Gaussian added to every score (score units; clipped to [0, 1]). A guess: BLIP-2's "
                    "ITM score noise on indoor views is not published; VLFM-style value maps smooth it over frames.",
    )
    distractor_share: float = Field(
        default=0.15, ge=0, le=1,
        description="Share of the categories that are distractors of a target in an episode (drawn per episode "
                    "and target). A guess.",
    )
    distractor_relevance: float = Field(
        default=0.5, ge=0, le=1,
        description="Relevance a distractor gets (score units; a sink scores 0.48 for a toilet in the embedded "
                    "scorer). A guess.",
    )


class RoomNoise(_Noise):
    """Noise of the room classifier (Places365's role): confusion between room types, lower confidence."""

    confusion_probability: float = Field(
        default=0.3, ge=0, le=1,
        description="P(the answer is replaced by another room type, uniformly drawn) per call. Places365 "
                    "ResNet-50's top-1 error is 44.8% over 365 classes (top-5 14.7%; the Places365 release); "
                    "over the few house room types it is lower, 0.3 is a guess within that bound.",
    )
    confidence_scale: float = Field(
        default=0.8, gt=0, le=1,
        description="A kept answer's posterior is multiplied by this (classifiers over few classes are less sure "
                    "than a perfect one). A guess.",
    )
    confused_score_range: tuple[float, float] = Field(
        default=(0.2, 0.6), description="Score of a confused answer, uniform (a wrong answer is seldom confident).",
    )

    @model_validator(mode="after")
    def _ranges(self) -> RoomNoise:
        _ordered(self.confused_score_range, "confused_score_range")
        return self


class TaggerNoise(_Noise):
    """Noise of the object tagger (RAM's role): missed tags and spurious tags."""

    miss_probability: float = Field(
        default=0.2, ge=0, le=1,
        description="P(a category in view is not tagged) per call and category. RAM reports mAP ≈ 86 on "
                    "OpenImages' common tags (Zhang et al. 2023); its recall at the default threshold on indoor "
                    "views is not published, so 0.2 is a guess.",
    )
    spurious_rate: float = Field(
        default=0.3, ge=0, le=10,
        description="Mean number of spurious tags per call (Poisson), drawn from the priors' categories not in "
                    "view. A guess.",
    )


class DoorframeNoise(_Noise):
    """Noise of the doorframe split that triggers slow thinking: missed and false doorframes."""

    miss_probability: float = Field(
        default=0.2, ge=0, le=1,
        description="P(a doorframe in view is not found) per frame and doorframe. A guess: no published figure "
                    "for door detection in HM3D views; the geometric door detector misses doors seen edge-on.",
    )
    false_rate: float = Field(
        default=0.05, ge=0, le=1,
        description="P(one false doorframe) per frame (a wardrobe or a window read as a door). A guess.",
    )
    false_width_frac: tuple[float, float] = Field(
        default=(0.1, 0.3), description="Width of a false doorframe's band as a fraction of the image width, uniform.",
    )

    @model_validator(mode="after")
    def _ranges(self) -> DoorframeNoise:
        _ordered(self.false_width_frac, "false_width_frac")
        if self.false_width_frac[0] <= 0:
            raise ValueError("false_width_frac must be > 0")
        return self


NoisePreset = Literal["none", "realistic"]

# The realistic detector: Grounding-DINO Swin-T has 48.4 AP zero-shot on COCO and ≈27 AP on LVIS
# minival (Liu et al. 2023); HM3D's categories are COCO-like but its views are cluttered and
# often far, so recall per frame at a 0.35 box threshold is taken as ≈0.7 (a guess between the
# two) and a hallucination as ≈5% of frames per queried category (a guess; VLFM and TriHelper
# name false positives as a main failure of zero-shot ObjectNav on HM3D).
# What the misses depend on (added to the 0.3 above; measured figures in the 0.3 already hold
# some of it, so the realistic detector is on the pessimistic side):
# - size: COCO's small objects (< 32² px) get about a third of the AP of large ones (DETR R50:
#   AP_S 20.5 vs AP_L 61.1, Carion et al. 2020); an extra 0.5 miss at no area, falling to 0 at
#   32² px of a 640×480 image, is a guess from that ratio (AP is not recall);
# - distance: +0.1 per metre beyond 3 m (+0.2 at the sensor's 5 m) is a guess (no published
#   figure for HM3D views; far objects are also small, so the two terms overlap);
# - occlusion: +0.3 × the occluded share of the outline is a guess (detectors' recall falls
#   with occlusion in every benchmark that grades it, e.g. CityPersons' heavy-occlusion subset;
#   no figure for indoor objects);
# - persistent false positives: 1% of the object instances taken for a target all episode
#   long is a guess (the failure VLFM and TriHelper describe: the same wrong object again).
REALISTIC_DETECTOR = DetectorNoise(miss_probability=0.3, false_positive_rate=0.05, far_miss_per_m=0.1,
                                   small_miss_probability=0.5, occluded_miss_probability=0.3,
                                   persistent_false_share=0.01)

COMPONENTS = ("detector", "scorer", "rooms", "tagger", "doorframes")


class PerceptionNoise(_Noise):
    """The `perception.noise` block: a preset, and per component a noise block replacing its level.

    Example: `{preset: realistic, rooms: {confusion_probability: 0.5}}`; `{scorer: {}}` turns on
    the scorer alone at its default levels. Only the embedded backends can be made noisy.
    """

    preset: NoisePreset = Field(
        default="none", description="none: perfect components; realistic: every component noisy at the levels "
                                    "documented on each noise model (and REALISTIC_DETECTOR).",
    )
    detector: DetectorNoise | None = Field(default=None, description="Detector noise; None: the preset's.")
    scorer: ScorerNoise | None = Field(default=None, description="Image-text scorer noise; None: the preset's.")
    rooms: RoomNoise | None = Field(default=None, description="Room classifier noise; None: the preset's.")
    tagger: TaggerNoise | None = Field(default=None, description="Object tagger noise; None: the preset's.")
    doorframes: DoorframeNoise | None = Field(default=None, description="Doorframe noise; None: the preset's.")

    @property
    def active(self) -> bool:
        """Whether any component is noisy."""
        return self.preset != "none" or any(getattr(self, c) is not None for c in COMPONENTS)

    def resolved(self) -> PerceptionNoise:
        """Every component's noise spelled out (None: perfect), the preset applied."""
        base = REALISTIC if self.preset == "realistic" else PerceptionNoise()
        return PerceptionNoise(
            preset=self.preset, **{c: getattr(self, c) if getattr(self, c) is not None else getattr(base, c)
                                   for c in COMPONENTS},
        )


REALISTIC = PerceptionNoise(detector=REALISTIC_DETECTOR, scorer=ScorerNoise(), rooms=RoomNoise(),
                            tagger=TaggerNoise(), doorframes=DoorframeNoise())


# The fields `scaled_noise` multiplies: rates and probabilities (a level such as a score range or
# a distance is kept). RoomNoise.confidence_scale moves away from 1 instead.
SCALED_FIELDS: dict[type[BaseModel], tuple[str, ...]] = {
    DetectorNoise: ("miss_probability", "false_positive_rate", "far_miss_per_m", "small_miss_probability",
                    "occluded_miss_probability", "persistent_false_share"),
    ScorerNoise: ("sigma", "distractor_share"),
    RoomNoise: ("confusion_probability",),
    TaggerNoise: ("miss_probability", "spurious_rate"),
    DoorframeNoise: ("miss_probability", "false_rate"),
}


def _upper_bound(field: FieldInfo) -> float:
    return min((float(m.le) for m in field.metadata if getattr(m, "le", None) is not None), default=math.inf)


def scaled_noise(noise: BaseModel, factor: float) -> BaseModel:
    """A component's noise with its rates × `factor` (`SCALED_FIELDS`, each clipped to its bound; a
    confusion row summing above 1 is renormalised; `confidence_scale` → 1 − (1 − c) × factor). 0 gives
    no noise, 1 the same noise; for noise sweeps."""
    if factor < 0:
        raise ValueError(f"noise scale must be >= 0, got {factor}")
    fields = type(noise).model_fields
    update: dict[str, object] = {
        name: min(getattr(noise, name) * factor, _upper_bound(fields[name])) for name in SCALED_FIELDS[type(noise)]
    }
    if isinstance(noise, DetectorNoise):
        rows = {true: {k: p * factor for k, p in row.items()} for true, row in noise.confusion.items()}
        update["confusion"] = {true: {k: p / max(1.0, sum(row.values())) for k, p in row.items()}
                               for true, row in rows.items()}
    if isinstance(noise, RoomNoise):
        update["confidence_scale"] = min(1.0, max(1e-3, 1.0 - (1.0 - noise.confidence_scale) * factor))
    return type(noise).model_validate(noise.model_dump() | update)


def scaled_preset(noise: PerceptionNoise, factor: float) -> PerceptionNoise:
    """`noise` resolved, every component's noise scaled by `factor` (`scaled_noise`); preset none, so
    the block stands alone."""
    levels = noise.resolved()
    return PerceptionNoise(**{c: None if getattr(levels, c) is None else scaled_noise(getattr(levels, c), factor)
                              for c in COMPONENTS})
