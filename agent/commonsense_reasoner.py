"""The embedded commonsense reasoner: an offline, deterministic stand-in for the paper's MLLM.

`PriorAnswerer` answers the reasoner's questions from co-occurrence priors
(`agent/priors.py`) and text matching; `CommonsenseReasoner` puts it behind the same
validation as a real MLLM (`GuardedReasoner`, `agent/reasoner.py`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from aerrnav.agent.perception import canonical_category
from aerrnav.agent.priors import (
    DEFAULT_PRIORS,
    STAIR_CATEGORIES,
    STRUCTURE_CATEGORIES,
    UNKNOWN_ROOM,
    CooccurrencePriors,
    normalize_text,
    text_similarity,
)
from aerrnav.agent.reasoner import (
    DIRECTION_BEARINGS,
    GuardedReasoner,
    KeypointQuestion,
    KeypointSummary,
    Question,
    ReasonerStats,
    Situation,
    WaypointQuestion,
)
from pydantic import BaseModel, ConfigDict, Field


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
