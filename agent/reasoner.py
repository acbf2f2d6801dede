"""The reasoner (the paper's MLLM role): questions, prompts, answer parsing and validation.

The reasoner answers three questions (choose a waypoint among image regions, choose
keypoints to revisit, give fine-grained actions). Every answer, from whatever backend,
passes through `GuardedReasoner`: it is parsed and validated, and a malformed or
out-of-range answer is replaced by a documented fallback, logged and counted in
`ReasonerStats`. The embedded backend is `CommonsenseReasoner`
(`agent/commonsense_reasoner.py`); a real MLLM backend implements
`RawReasoner.answer(question, prompt) -> str` and is wrapped the same way
(`agent/openai_reasoner.py`). Questions may carry images (uint8 RGB arrays: region crops,
keypoint thumbnails, the current view) for a multimodal backend; the embedded one ignores
them. Parsing lives in `agent/reasoner_answers.py`.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
from aerrnav.agent.perception import ReasonerAnswerError, ReasonerBackendError
from aerrnav.agent.priors import UNKNOWN_ROOM
from aerrnav.agent.reasoner_answers import parse_actions_answer, parse_keypoint_answer, parse_waypoint_answer
from aerrnav.datasets.env import Action
from aerrnav.planning.keypoints import KeypointGraph
from numpy.typing import NDArray

log = logging.getLogger(__name__)

Image = NDArray[np.uint8]  # (H, W, 3) uint8 RGB

KeypointPurpose = Literal["verify_target", "find_stairs"]
# Directions of `Situation.free_directions`, as bearings relative to the heading (rad, left positive).
DIRECTION_BEARINGS: dict[str, float] = {
    "forward": 0.0,
    "left": math.pi / 2,
    "right": -math.pi / 2,
    "back": math.pi,
}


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
    the region leads to, if the caller matched one; rgb: the region's crop of the view, if any.
    """

    room_type: str
    objects: tuple[str, ...] = ()
    direction: str = ""
    frontier_id: int | None = None
    rgb: Image | None = field(default=None, compare=False, repr=False)

    def text(self) -> str:
        where = f" ({self.direction})" if self.direction else ""
        return describe_view(self.room_type, self.objects) + where


@dataclass(frozen=True)
class KeypointSummary:
    """What the reasoner sees of a keypoint: its room type, objects, floor, description and thumbnail."""

    id: int
    room_type: str
    objects: tuple[str, ...]
    floor: int
    description: str = ""
    rgb: Image | None = field(default=None, compare=False, repr=False)

    def text(self) -> str:
        extra = f"; {self.description}" if self.description else ""
        return f"floor {self.floor}: {describe_view(self.room_type, self.objects)}{extra}"


def keypoint_summaries(graph: KeypointGraph, floor_id: int | None = None) -> list[KeypointSummary]:
    """Summaries of the graph's keypoints (of one floor when given), by id."""
    keypoints = graph.keypoints() if floor_id is None else graph.keypoints_on(floor_id)
    return [
        KeypointSummary(k.id, graph.room_type(k.room_id), tuple(k.objects), k.floor_id, k.description, k.rgb)
        for k in keypoints
    ]


@dataclass(frozen=True)
class Situation:
    """What fine-grained action generation knows about the robot's surroundings.

    free_directions: the subset of "forward", "left", "right", "back" with free space next
    to the robot; goal_bearing_rad: direction of the goal relative to the heading (left
    positive), None if unknown; goal_distance_m: distance to it (m), None if unknown;
    max_actions: most actions in one answer; turn_angle_rad, forward_step_m: action sizes;
    rgb: the current view, if any.
    """

    free_directions: tuple[str, ...]
    goal_bearing_rad: float | None = None
    goal_distance_m: float | None = None
    max_actions: int = 4
    turn_angle_rad: float = math.radians(30.0)
    forward_step_m: float = 0.25
    description: str = ""
    rgb: Image | None = field(default=None, compare=False, repr=False)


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


BACKEND_COUNTS = ("prompt_tokens", "completion_tokens", "cache_hits", "retries")


@dataclass
class ReasonerStats:
    """Counters of reasoner calls and fallbacks per question kind, the latest errors, and what a
    backend counts in `usage` (`BACKEND_COUNTS`: tokens from the server's usage, cache hits, retries)."""

    calls: Counter[str] = field(default_factory=Counter)
    fallbacks: Counter[str] = field(default_factory=Counter)
    recent_errors: deque[str] = field(default_factory=lambda: deque(maxlen=20))
    usage: Counter[str] = field(default_factory=Counter)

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
            "usage": dict(self.usage),
        }

    def totals(self) -> dict[str, int]:
        """calls, fallbacks and the `BACKEND_COUNTS`, summed over question kinds."""
        return {"calls": self.total_calls, "fallbacks": self.total_fallbacks,
                **{name: int(self.usage[name]) for name in BACKEND_COUNTS}}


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
