"""Perception protocols, the detection type, the error types and category canonicalisation.

The paper's models — an open-vocabulary detector (Grounding-DINO/SAM), BLIP-2 image–text
similarity, Places365 room types and RAM object tags — are reached through four protocols
here: `Detector`, `ImageTextScorer`, `RoomClassifier` and `ObjectTagger`. The MLLM is reached
through `Reasoner` (`agent/reasoner.py`). The embedded offline backends live in
`agent/embedded_perception.py` (detector, scorer, room classifier, tagger) and
`agent/commonsense_reasoner.py` (reasoner); `split_by_doorframes` is in `agent/doorframes.py`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from aerrnav.agent.priors import normalize_text
from aerrnav.datasets.env import Observation
from numpy.typing import NDArray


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
