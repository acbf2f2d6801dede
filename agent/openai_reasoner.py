"""The reasoner on an OpenAI-compatible chat-completions server (OpenAI, vLLM, Ollama, ...).

`OpenAIAnswerer` implements `RawReasoner.answer(question, prompt) -> str`: a system message
asking for JSON, and the user message with `render_prompt`'s text and the question's images
(region crops, keypoint thumbnails or the current view) as data URLs in OpenAI's content-parts
format. It asks for `response_format` json_object unless the server rejects it. Timeouts,
connection errors, HTTP 429 and 5xx are retried with exponential backoff, then raised as
`ReasonerBackendError`, like any other failed request: `GuardedReasoner` (`OpenAIReasoner`)
turns them, and garbage answers, into counted fallbacks. Tokens (the response's usage), cache
hits and retries are counted in `ReasonerStats.usage`.

The API key is read from the environment variable `api_key_env` names; it is sent as the
bearer header and nowhere else (errors quoting it are redacted). With `cache_dir`, answers
are stored under the sha256 of the model, sampling settings and full messages (images by
their hash): a hit returns the stored answer without a request.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from aerrnav.agent.config import ReasonerBackendConfig
from aerrnav.agent.perception import ReasonerAnswerError, ReasonerBackendError
from aerrnav.agent.reasoner import (
    ActionQuestion,
    GuardedReasoner,
    Image,
    KeypointQuestion,
    Question,
    ReasonerStats,
    WaypointQuestion,
)

log = logging.getLogger(__name__)

SYSTEM_PROMPT = (
    "You are the reasoning module of a robot that searches buildings for objects. Answer every question "
    "with a single JSON object in exactly the form the question asks for, and nothing else."
)
NO_KEY = "EMPTY"  # what is sent when the key's variable is unset (vLLM's and Ollama's convention)


def question_images(question: Question) -> list[tuple[str, Image]]:
    """The question's images with what each shows: regions, keypoints (by id) or the current view."""
    if isinstance(question, WaypointQuestion):
        return [(f"region {i}", c.rgb) for i, c in enumerate(question.candidates) if c.rgb is not None]
    if isinstance(question, KeypointQuestion):
        return [(f"keypoint {k.id}", k.rgb) for k in question.keypoints if k.rgb is not None]
    assert isinstance(question, ActionQuestion)
    rgb = question.situation.rgb
    return [] if rgb is None else [("the current view", rgb)]


def image_data_url(rgb: Image, image_format: str = "png") -> str:
    """A (H, W, 3) uint8 RGB image as a base64 data URL (PNG or JPEG)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.size == 0:
        raise ValueError(f"expected a non-empty (H, W, 3) uint8 image, got {rgb.dtype} {rgb.shape}")
    ok, encoded = cv2.imencode(f".{image_format}", np.ascontiguousarray(rgb[..., ::-1]))  # OpenCV writes BGR
    if not ok:
        raise ValueError(f"the image could not be encoded as {image_format}")
    mime = "image/png" if image_format == "png" else "image/jpeg"
    return f"data:{mime};base64,{base64.b64encode(encoded.tobytes()).decode('ascii')}"


def chat_messages(question: Question, prompt: str, config: ReasonerBackendConfig) -> list[dict[str, Any]]:
    """System and user messages; the user content is plain text, or text and image parts."""
    images = question_images(question) if config.images else []
    user: str | list[dict[str, Any]] = prompt
    if images:
        parts: list[dict[str, Any]] = [{"type": "text", "text": prompt}]
        for label, rgb in images:
            parts.append({"type": "text", "text": f"Image of {label}:"})
            parts.append({"type": "image_url", "image_url": {"url": image_data_url(rgb, config.image_format)}})
        user = parts
    return [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": user}]


def _hashed_part(part: dict[str, Any]) -> dict[str, Any]:
    if part["type"] != "image_url":
        return part
    return {"type": "image_url", "image_url": {"url": "sha256:" + hashlib.sha256(part["image_url"]["url"].encode()).hexdigest()}}


def hashed_images(messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The messages with every image URL replaced by its sha256 (what the cache key and file hold)."""
    return [{**m, "content": [_hashed_part(p) for p in m["content"]] if isinstance(m["content"], list) else m["content"]}
            for m in messages]


class AnswerCache:
    """Answers on disk, one JSON file per request key (`<dir>/<key[:2]>/<key>.json`), written atomically."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory

    @staticmethod
    def key(request: dict[str, Any]) -> str:
        return hashlib.sha256(json.dumps(request, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    def _path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def get(self, key: str) -> str | None:
        path = self._path(key)
        try:
            answer = json.loads(path.read_text())["answer"]
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError) as err:
            log.warning("%s: unreadable cache entry ignored (%s)", path, err)
            return None
        return answer if isinstance(answer, str) else None

    def put(self, key: str, request: dict[str, Any], answer: str, usage: dict[str, int]) -> None:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"request": request, "answer": answer, "usage": usage}))
        os.replace(tmp, path)


class OpenAIAnswerer:
    """`RawReasoner` on a chat-completions server; counts go to `usage` (`reasoner.BACKEND_COUNTS`)."""

    def __init__(self, config: ReasonerBackendConfig, usage: Counter[str] | None = None) -> None:
        try:
            import openai
        except ImportError as err:
            raise ReasonerBackendError("the openai reasoner needs the 'reasoner' extra: "
                                       "pip install 'aerr-nav[reasoner]'") from err
        self.config, self.usage = config, usage if usage is not None else Counter()
        self._openai = openai
        self._key = os.environ.get(config.api_key_env) or ""
        if not self._key:
            log.info("%s is not set: the reasoner sends no API key", config.api_key_env)
        self.client = openai.OpenAI(api_key=self._key or NO_KEY, base_url=config.base_url, timeout=config.timeout_s,
                                    max_retries=0)  # retries are ours, so that they are counted
        self.cache = AnswerCache(config.cache_dir) if config.cache_dir is not None else None
        self.json_mode = config.json_mode

    def answer(self, question: Question, prompt: str) -> str:
        c = self.config
        messages = chat_messages(question, prompt, c)
        request = {"model": c.model, "temperature": c.temperature, "max_tokens": c.max_tokens,
                   "messages": hashed_images(messages)}
        key = AnswerCache.key(request) if self.cache is not None else ""
        if self.cache is not None and (cached := self.cache.get(key)) is not None:
            self.usage["cache_hits"] += 1
            return cached
        text, usage = self._complete(messages)
        for name, value in usage.items():
            self.usage[name] += value
        if self.cache is not None:
            self.cache.put(key, request, text, usage)
        return text

    def _complete(self, messages: list[dict[str, Any]]) -> tuple[str, dict[str, int]]:
        """The answer and its token usage, retrying what may pass on a second try."""
        openai, c = self._openai, self.config
        retryable = (openai.APIConnectionError, openai.RateLimitError, openai.InternalServerError)  # timeouts too
        failure = ""
        for attempt in range(c.max_retries + 1):
            if attempt:
                self.usage["retries"] += 1
                time.sleep(c.retry_backoff_s * 2 ** (attempt - 1))
            try:
                return self._request(messages)
            except retryable as err:
                failure = self._describe(err)
                log.info("reasoner request failed (%s), attempt %d of %d", failure, attempt + 1, c.max_retries + 1)
            except openai.APIStatusError as err:  # 4xx other than 429: a retry would fail the same way
                raise ReasonerBackendError(self._describe(err)) from err
            except openai.OpenAIError as err:  # e.g. a response that is no chat completion
                raise ReasonerBackendError(self._describe(err)) from err
        raise ReasonerBackendError(f"{c.max_retries + 1} attempts failed, the last with {failure}")

    def _request(self, messages: list[dict[str, Any]]) -> tuple[str, dict[str, int]]:
        openai, c = self._openai, self.config
        create = self.client.chat.completions.create
        kwargs: dict[str, Any] = {"model": c.model, "messages": messages, "temperature": c.temperature,
                                  "max_tokens": c.max_tokens}
        if self.json_mode:
            try:
                return _content(create(**kwargs, response_format={"type": "json_object"}))
            except (openai.BadRequestError, openai.UnprocessableEntityError) as err:
                rejected = self._describe(err)
            answer = _content(create(**kwargs))  # raises on its own if the request was bad for another reason
            log.warning("the server rejected response_format json_object (%s): plain requests from now on", rejected)
            self.json_mode = False
            return answer
        return _content(create(**kwargs))

    def _describe(self, err: Exception) -> str:
        """The error's type, HTTP status and message, with the API key (should a server echo it) cut out."""
        status = getattr(err, "status_code", None)
        text = f"{type(err).__name__}{f' (HTTP {status})' if status else ''}: {str(err)[:200]}"
        return text.replace(self._key, "***") if self._key else text


def _content(response: Any) -> tuple[str, dict[str, int]]:
    """The first choice's text and the usage's token counts (0 where the server reports none)."""
    choices = getattr(response, "choices", None)
    if not choices or choices[0].message is None or not isinstance(choices[0].message.content, str):
        raise ReasonerAnswerError("the server's response has no answer text")
    usage = getattr(response, "usage", None)
    counts = {name: int(getattr(usage, name, 0) or 0) for name in ("prompt_tokens", "completion_tokens")}
    return choices[0].message.content, counts


class OpenAIReasoner(GuardedReasoner):
    """The `Reasoner` on a chat-completions server: `OpenAIAnswerer` behind `GuardedReasoner`'s validation."""

    def __init__(self, config: ReasonerBackendConfig, stats: ReasonerStats | None = None) -> None:
        stats = stats if stats is not None else ReasonerStats()
        super().__init__(OpenAIAnswerer(config, stats.usage), stats)
