"""Object–room and object–object co-occurrence priors, and the small text matcher they need.

These tables stand in for the commonsense of the paper's MLLM and for the context prompts
of its value map (Sec. 3.2: "bathtub or sink when the target is toilet"). They are
derived from the world's own furnishing table, `datasets/furniture_placement.py`
`ROOM_PRIORS` (room type -> [(model, probability, max count)]), so that the world and
the priors agree:

- P(c | r), the probability that a room of type r holds at least one object of category
  c, is the noisy-or of the placement probabilities of every model in r that yields c.
  Composite models are expanded with `MODEL_OBJECTS` (a dining set is a table and
  chairs, a TV stands on a cabinet, a sofa carries cushions 60 % of the time — the rate
  in `datasets/furniture.py` `sofa`). Placement can fail in a crowded room, so these are
  upper bounds.
- P(r) is uniform over the room types (a documented simplification: the generator has
  one bathroom per storey and several bedrooms).
- P(r | c) follows by Bayes; P(t | c) = Σ_r P(r | c) P(t | r) is the object–object
  co-occurrence ("seeing c, how likely is t nearby"), with P(t | t) = 1.

Because the priors are read off the generator, the embedded reasoner and scorer are
*optimistic* compared with a real MLLM or BLIP-2: they know exactly which objects the
procedural rooms can hold (a bathtub is only ever in a bathroom here). Results obtained
with them are an upper bound on what the reasoning modules contribute.

The text matcher (`normalize_text`, `text_similarity`, `CooccurrencePriors.resolve`) maps
free-form labels ("potted plant", "Seems like there is a couch ahead.") onto the table's
categories and room types with token matching and a character-trigram cosine written
here; no language model is involved.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from aerrnav.datasets.furniture_placement import ROOM_PRIORS

# Scene categories that are building structure, not furnishing; they carry no room evidence.
STRUCTURE_CATEGORIES: frozenset[str] = frozenset(
    {"wall", "floor", "ceiling", "door_frame", "stairs", "railing"}
)
# Categories that show a staircase (the generator labels steps "stairs" and banisters "railing").
STAIR_CATEGORIES: frozenset[str] = frozenset({"stairs", "railing"})
UNKNOWN_ROOM = "unknown"

# Composite models of ROOM_PRIORS -> the object categories they add, with the probability
# that each is present when the model is placed (datasets/furniture.py, furniture_placement._group).
MODEL_OBJECTS: dict[str, tuple[tuple[str, float], ...]] = {
    "dining_set": (("table", 1.0), ("chair", 1.0)),
    "desk_set": (("table", 1.0), ("chair", 1.0)),
    "coffee_table": (("table", 1.0),),
    "desk": (("table", 1.0),),
    "sofa": (("sofa", 1.0), ("cushion", 0.6)),
    "tv_monitor": (("tv_monitor", 1.0), ("cabinet", 1.0)),
    "clothes": (("clothes", 1.0), ("cabinet", 1.0)),
}

# Free-form words -> canonical category or room type (lower case, spaces between words).
ALIASES: dict[str, str] = {
    "couch": "sofa", "settee": "sofa", "tv": "tv_monitor", "television": "tv_monitor", "monitor": "tv_monitor",
    "screen": "tv_monitor", "potted plant": "plant", "houseplant": "plant", "flower": "plant", "bath": "bathtub",
    "tub": "bathtub", "dresser": "chest_of_drawers", "drawers": "chest_of_drawers", "wardrobe": "cabinet",
    "cupboard": "cabinet", "desk": "table", "armchair": "seating", "bench": "seating", "washbasin": "sink",
    "basin": "sink", "staircase": "stairs", "stairway": "stairs", "stair": "stairs", "steps": "stairs",
    "banister": "railing", "restroom": "bathroom", "washroom": "bathroom", "toilet room": "bathroom",
    "lounge": "living_room", "family room": "living_room", "study": "office", "corridor": "hallway",
    "hall": "hallway", "laundry room": "laundry", "utility room": "laundry", "dining area": "dining_room",
    "bed room": "bedroom", "bath room": "bathroom", "exercise room": "gym", "treadmill": "gym_equipment",
}  # fmt: skip


def normalize_text(text: str) -> str:
    """Lower case, underscores/dashes/punctuation to single spaces ("TV_monitor!" -> "tv monitor")."""
    return " ".join(re.sub(r"[^a-z0-9]+", " ", text.lower()).split())


def _trigrams(text: str) -> Counter[str]:
    padded = f"  {text} "
    return Counter(padded[i : i + 3] for i in range(len(padded) - 2))


def text_similarity(a: str, b: str) -> float:
    """Similarity of two labels in [0, 1]: max of token Jaccard and character-trigram cosine."""
    na, nb = normalize_text(a), normalize_text(b)
    if not na or not nb:
        return 0.0
    if na == nb:
        return 1.0
    ta, tb = set(na.split()), set(nb.split())
    jaccard = len(ta & tb) / len(ta | tb)
    ga, gb = _trigrams(na), _trigrams(nb)
    dot = sum(n * gb[g] for g, n in ga.items())
    cosine = dot / math.sqrt(sum(n * n for n in ga.values()) * sum(n * n for n in gb.values()))
    return max(jaccard, cosine)


def _object_given_room_from_placement(
    room_priors: Mapping[str, list[tuple[str, float, int]]],
) -> dict[str, dict[str, float]]:
    table: dict[str, dict[str, float]] = {}
    for room_type, entries in room_priors.items():
        absent: dict[str, float] = {}
        for model, probability, _max_count in entries:
            for category, share in MODEL_OBJECTS.get(model, ((model, 1.0),)):
                absent[category] = absent.get(category, 1.0) * (1.0 - probability * share)
        table[room_type] = {c: 1.0 - a for c, a in sorted(absent.items())}
    return table


@dataclass(frozen=True, eq=False)
class CooccurrencePriors:
    """P(category | room type) with a room prior; everything else is derived from it.

    object_given_room: room type -> {category: P(at least one present | room)} in [0, 1].
    room_weights: room type -> unnormalised prior P(room); missing types weigh 0.
    """

    object_given_room: Mapping[str, Mapping[str, float]]
    room_weights: Mapping[str, float]
    aliases: Mapping[str, str] = field(default_factory=lambda: dict(ALIASES))
    _vocab: dict[str, str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_vocab", self.vocabulary())

    @property
    def room_types(self) -> tuple[str, ...]:
        return tuple(self.object_given_room)

    @property
    def categories(self) -> tuple[str, ...]:
        """Every object category the table knows, sorted."""
        return tuple(sorted({c for row in self.object_given_room.values() for c in row}))

    def p_room(self, room_type: str) -> float:
        total = sum(self.room_weights.get(r, 0.0) for r in self.room_types)
        return self.room_weights.get(room_type, 0.0) / total if total > 0 else 0.0

    def p_object_given_room(self, category: str, room_type: str) -> float:
        """P(category present | room type); 0 for an unknown room type or category."""
        return float(self.object_given_room.get(room_type, {}).get(category, 0.0))

    def p_room_given_object(self, room_type: str, category: str) -> float:
        """P(room type | category seen) by Bayes over the room prior; 0 when no room holds it."""
        evidence = sum(self.p_object_given_room(category, r) * self.p_room(r) for r in self.room_types)
        if evidence <= 0:
            return 0.0
        return self.p_object_given_room(category, room_type) * self.p_room(room_type) / evidence

    def p_object_given_object(self, target: str, seen: str) -> float:
        """Co-occurrence: P(target in the same room | seen) = Σ_r P(r | seen) P(target | r); 1 if equal."""
        if target == seen:
            return 1.0
        return sum(
            self.p_room_given_object(r, seen) * self.p_object_given_room(target, r) for r in self.room_types
        )

    def marginal(self, target: str) -> float:
        """P(target in a room drawn from the room prior): the value of a room of unknown type."""
        return sum(self.p_room(r) * self.p_object_given_room(target, r) for r in self.room_types)

    def room_posterior(
        self, category_weights: Mapping[str, float], floor_eps: float = 0.05
    ) -> dict[str, float]:
        """Presence-only naive Bayes: log P(r) + Σ_c w_c log max(P(c | r), floor_eps), normalised.

        `category_weights` holds the evidence weight (0..1) of each category seen; unknown
        categories are ignored. No evidence returns the room prior.
        """
        logs: dict[str, float] = {}
        for r in self.room_types:
            prior = self.p_room(r)
            if prior <= 0:
                continue
            score = math.log(prior)
            for category, weight in category_weights.items():
                if category in self.categories:
                    score += weight * math.log(max(self.p_object_given_room(category, r), floor_eps))
            logs[r] = score
        if not logs:
            return {}
        top = max(logs.values())
        exp = {r: math.exp(v - top) for r, v in logs.items()}
        total = sum(exp.values())
        return {r: v / total for r, v in exp.items()}

    def vocabulary(self) -> dict[str, str]:
        """Phrase (normalised) -> canonical category or room type, aliases included."""
        vocab = {
            normalize_text(name): name for name in (*self.categories, *self.room_types, *STRUCTURE_CATEGORIES)
        }
        vocab.update({normalize_text(k): v for k, v in self.aliases.items()})
        return vocab

    def resolve(self, text: str, min_similarity: float = 0.5) -> str | None:
        """The canonical category or room type that `text` names, or None.

        First the longest vocabulary phrase found as whole words in the text ("Seems like
        there is a toilet ahead." -> "toilet"); otherwise the most similar phrase by
        `text_similarity` if at least `min_similarity` ("toilets" -> "toilet").
        """
        norm = normalize_text(text)
        if not norm:
            return None
        vocab = self._vocab
        padded = f" {norm} "
        found = [phrase for phrase in vocab if f" {phrase} " in padded]
        if found:
            return vocab[max(found, key=lambda p: (len(p), p))]
        best = max(sorted(vocab), key=lambda p: text_similarity(norm, p))
        return vocab[best] if text_similarity(norm, best) >= min_similarity else None


def priors_from_placement(
    room_priors: Mapping[str, list[tuple[str, float, int]]] = ROOM_PRIORS,
    room_weights: Mapping[str, float] | None = None,
) -> CooccurrencePriors:
    """Build the priors from a furnishing table shaped like `ROOM_PRIORS` (uniform room prior by default)."""
    table = _object_given_room_from_placement(room_priors)
    weights = dict(room_weights) if room_weights is not None else dict.fromkeys(table, 1.0)
    return CooccurrencePriors(table, weights)


DEFAULT_PRIORS: CooccurrencePriors = priors_from_placement()


def related_objects(
    target: str, priors: CooccurrencePriors = DEFAULT_PRIORS, top_k: int = 3, exclude: Iterable[str] = ()
) -> list[str]:
    """The `top_k` categories whose sight best predicts `target` (the value map's context prompts)."""
    skip = {target, *exclude}
    ranked = sorted(
        (c for c in priors.categories if c not in skip),
        key=lambda c: (-priors.p_object_given_object(target, c), c),
    )
    return [c for c in ranked[:top_k] if priors.p_object_given_object(target, c) > 0]
