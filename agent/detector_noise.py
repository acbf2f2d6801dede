"""`DetectorNoise`: the seeded noise of the embedded detector (`SemanticDetector`), and the pure
helpers of its misses that depend on what is seen (distance, size, occlusion)."""

from __future__ import annotations

import itertools

import numpy as np
from aerrnav.agent.perception import canonical_category
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator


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
    # Misses that depend on what is seen (each an extra chance of a miss, drawn apart from
    # `miss_probability`'s; all off by default). The instance's distance is the median valid depth
    # under its mask; an instance with no valid depth gets no distance term.
    far_range_m: float = Field(
        default=3.0, ge=0, description="Beyond this distance (median depth under the mask) misses rise (m).",
    )
    far_miss_per_m: float = Field(
        default=0.0, ge=0, le=1,
        description="Extra P(miss) per metre beyond `far_range_m` (1/m; capped at 1). 0: off.",
    )
    small_area_frac: float = Field(
        default=32 * 32 / (640 * 480), gt=0, le=1,
        description="Masks smaller than this share of the image are small (fraction; the default is COCO's "
                    "'small', 32² px, in the protocol's 640×480 image).",
    )
    small_miss_probability: float = Field(
        default=0.0, ge=0, le=1,
        description="Extra P(miss) of a mask of no area, falling linearly to 0 at `small_area_frac`. 0: off.",
    )
    occlusion_margin_m: float = Field(
        default=0.3, ge=0,
        description="A pixel just outside the mask occludes it when its depth is this much nearer than the "
                    "instance's (m).",
    )
    occluded_miss_probability: float = Field(
        default=0.0, ge=0, le=1,
        description="Extra P(miss) × the occluded share of the mask's outline (outline pixels in front of it, and "
                    "mask pixels on the image border: cut by the frame). 0: off.",
    )
    # A persistent false positive: a fixed wrong object taken for the target all episode long.
    persistent_false_share: float = Field(
        default=0.0, ge=0, le=1,
        description="Share of the object instances (not wall, floor, ceiling, door frames, stairs or railings) "
                    "the detector takes for a queried category for a whole episode (drawn per episode, category "
                    "and instance): reported as that category every frame they are detected. 0: off.",
    )
    persistent_score_range: tuple[float, float] = Field(
        default=(0.4, 0.7), description="Score of a persistent false positive, uniform per frame.",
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

    @property
    def seen_dependent(self) -> bool:
        """Whether any miss depends on distance, size or occlusion."""
        return self.far_miss_per_m > 0 or self.small_miss_probability > 0 or self.occluded_miss_probability > 0

    @classmethod
    def perfect(cls) -> DetectorNoise:
        """No misses, no hallucinations, no confusion."""
        return cls(miss_probability=0.0, false_positive_rate=0.0, confusion={})


def occluded_share(mask: NDArray[np.bool_], depth_m: NDArray[np.floating], margin_m: float) -> float:
    """Share of a mask's outline that hides part of it (pure): the 8-neighbours outside the mask whose
    valid depth is `margin_m` nearer than the mask's median valid depth, and the mask's pixels on the
    image border (the frame cuts it), over the outline and those border pixels; 0 for an empty mask."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return 0.0
    h, w = mask.shape
    r0, r1, c0, c1 = max(0, rows.min() - 1), min(h, rows.max() + 2), max(0, cols.min() - 1), min(w, cols.max() + 2)
    crop = mask[r0:r1, c0:c1]
    padded, (ch, cw) = np.pad(crop, 1), crop.shape
    grown = np.zeros_like(crop)
    for dr, dc in itertools.product(range(3), repeat=2):  # 8-neighbour dilation
        grown |= padded[dr : dr + ch, dc : dc + cw]
    outline = grown & ~crop
    depth = depth_m[r0:r1, c0:c1]
    inside = depth[crop]
    inside = inside[inside > 0]
    border = int(mask[0].sum() + mask[-1].sum() + mask[1:-1, 0].sum() + mask[1:-1, -1].sum())
    n = int(outline.sum()) + border
    if n == 0:
        return 0.0
    if inside.size == 0:
        return border / n
    around = depth[outline]
    in_front = int(((around > 0) & (around < float(np.median(inside)) - margin_m)).sum())
    return (in_front + border) / n


def seen_miss_probability(
    mask: NDArray[np.bool_], depth_m: NDArray[np.floating], noise: DetectorNoise
) -> float:
    """The extra P(miss) of an instance for its distance, size and occlusion (pure; `DetectorNoise`'s
    far_*, small_* and occluded_* terms, independent: 1 − Π(1 − p))."""
    area_frac = float(mask.sum()) / mask.size
    p_small = noise.small_miss_probability * max(0.0, 1.0 - area_frac / noise.small_area_frac)
    depth = depth_m[mask]
    depth = depth[depth > 0]
    p_far = 0.0
    if depth.size and noise.far_miss_per_m > 0:
        p_far = min(1.0, noise.far_miss_per_m * max(0.0, float(np.median(depth)) - noise.far_range_m))
    p_occ = 0.0
    if noise.occluded_miss_probability > 0:
        p_occ = noise.occluded_miss_probability * occluded_share(mask, depth_m, noise.occlusion_margin_m)
    return 1.0 - (1.0 - p_small) * (1.0 - p_far) * (1.0 - p_occ)
