"""Parsing and validating the reasoner's answers: JSON text in, a typed answer out, or
`ReasonerAnswerError` (which `GuardedReasoner` turns into a counted fallback)."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

from aerrnav.agent.perception import ReasonerAnswerError
from aerrnav.datasets.env import Action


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
