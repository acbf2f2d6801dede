"""The OpenAI-compatible reasoner backend (agent/openai_reasoner.py) against a real HTTP server on
127.0.0.1 that speaks the chat-completions protocol, scripted per test: answers, garbage,
out-of-range choices, HTTP 5xx/429, a server that hangs, one that rejects JSON mode; the
API key never leaves the bearer header; images arrive as data URLs; the answer cache; one
AERR batch run and the CLI on it."""

from __future__ import annotations

import base64
import json
import logging
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from aerrnav.agent.batch import RESULTS_FILE, read_results, run_batch
from aerrnav.agent.cli import app
from aerrnav.agent.commonsense_reasoner import CommonsenseReasoner
from aerrnav.agent.config import ConfigError, ReasonerBackendConfig, RunConfig, load_config
from aerrnav.agent.factory import make_reasoner
from aerrnav.agent.openai_reasoner import OpenAIReasoner
from aerrnav.agent.reasoner import KeypointSummary, RegionDescription, Situation
from aerrnav.datasets.env import Action
from aerrnav.datasets.episode import EpisodeSet
from aerrnav.datasets.episode_gen import EpisodeGenConfig, generate_episodes
from aerrnav.datasets.habitat_io import save_episode_set
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.metrics import EpisodeResult
from aerrnav.datasets.scene import save_scene
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
from typer.testing import CliRunner

SECRET = "sk-test-0123456789-very-secret"
KEY_ENV = "AERR_TEST_REASONER_KEY"

# A reply: ("answer", text) | ("status", code) | ("hang", seconds) | ("no_json_mode", text): 400 when
# the request asks for response_format, else the text.
Reply = tuple[str, Any]


def valid_answer(body: dict[str, Any]) -> str:
    """A well-formed answer to whichever question the request asks."""
    user = body["messages"][-1]["content"]
    prompt = user if isinstance(user, str) else user[0]["text"]
    if '"index"' in prompt:
        return json.dumps({"index": 0, "rationale": "first"})
    if '"ids"' in prompt:
        return json.dumps({"ids": [], "rationale": "none"})
    return json.dumps({"actions": ["TURN_LEFT"], "rationale": "look"})


@dataclass
class ChatServer:
    """A scripted chat-completions server: the script's replies in order, then `default`."""

    script: list[Reply] = field(default_factory=list)
    default: Callable[[dict[str, Any]], Reply] = lambda body: ("answer", valid_answer(body))
    requests: list[dict[str, Any]] = field(default_factory=list)
    release: threading.Event = field(default_factory=threading.Event)
    url: str = ""

    def reply(self, body: dict[str, Any]) -> Reply:
        return self.script.pop(0) if self.script else self.default(body)


def _handler(server: ChatServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: Any) -> None:  # quiet
            pass

        def _send(self, code: int, payload: dict[str, Any]) -> None:
            data = json.dumps(payload).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_POST(self) -> None:
            body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            server.requests.append({"path": self.path, "headers": {k.lower(): v for k, v in self.headers.items()},
                                    "body": body})
            kind, value = server.reply(body)
            if kind == "hang":
                server.release.wait(value)
                return
            if kind == "status":
                self._send(value, {"error": {"message": f"scripted {value}", "type": "server_error"}})
                return
            if kind == "no_json_mode" and "response_format" in body:
                self._send(400, {"error": {"message": "response_format is not supported", "type": "invalid"}})
                return
            self._send(200, {
                "id": f"chatcmpl-{len(server.requests)}", "object": "chat.completion", "created": int(time.time()),
                "model": body["model"],
                "choices": [{"index": 0, "message": {"role": "assistant", "content": value}, "finish_reason": "stop"}],
                "usage": {"prompt_tokens": 100, "completion_tokens": 10, "total_tokens": 110},
            })  # fmt: skip

    return Handler


@pytest.fixture
def chat(monkeypatch: pytest.MonkeyPatch) -> Iterator[ChatServer]:
    monkeypatch.setenv(KEY_ENV, SECRET)
    server = ChatServer()
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _handler(server))
    httpd.daemon_threads = True
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    server.url = f"http://127.0.0.1:{httpd.server_address[1]}/v1"
    yield server
    server.release.set()
    httpd.shutdown()
    httpd.server_close()


def config(server: ChatServer, **overrides: Any) -> ReasonerBackendConfig:
    values: dict[str, Any] = {"backend": "openai", "base_url": server.url, "model": "test-model",
                              "api_key_env": KEY_ENV, "timeout_s": 0.5, "max_retries": 2, "retry_backoff_s": 0.01}
    return ReasonerBackendConfig(**(values | overrides))


REGIONS = [RegionDescription("kitchen", ("fridge",), "door"), RegionDescription("bedroom", ("bed",), "side")]
KEYPOINTS = [KeypointSummary(3, "bedroom", ("bed",), 0), KeypointSummary(5, "hallway", (), 0)]
SITUATION = Situation(("forward", "left"), 0.5, 1.0)


def test_good_answers_are_parsed_and_counted(chat: ChatServer) -> None:
    chat.script = [("answer", '{"index": 1, "rationale": "beds are in bedrooms"}'),
                   ("answer", 'Sure: {"ids": [5, 3], "rationale": "r"}'),
                   ("answer", '{"actions": ["TURN_LEFT", "MOVE_FORWARD"]}')]
    reasoner = OpenAIReasoner(config(chat))
    assert reasoner.choose_waypoint("bed", REGIONS) == (1, "beds are in bedrooms")
    assert reasoner.choose_keypoints("bed", KEYPOINTS, "verify_target")[0] == [5, 3]
    assert reasoner.fine_grained_actions(SITUATION) == [Action.TURN_LEFT, Action.MOVE_FORWARD]
    assert reasoner.stats.totals() == {"calls": 3, "fallbacks": 0, "prompt_tokens": 300, "completion_tokens": 30,
                                       "cache_hits": 0, "retries": 0}
    first = chat.requests[0]
    assert first["path"] == "/v1/chat/completions"
    assert first["headers"]["authorization"] == f"Bearer {SECRET}"
    body = first["body"]
    assert body["model"] == "test-model" and body["response_format"] == {"type": "json_object"}
    assert [m["role"] for m in body["messages"]] == ["system", "user"] and "JSON" in body["messages"][0]["content"]
    assert "bedroom with bed" in body["messages"][1]["content"]  # no images: plain text content


def test_garbage_and_out_of_range_answers_fall_back(chat: ChatServer) -> None:
    chat.script = [("answer", "I think the kitchen."), ("answer", '{"index": 7}'), ("answer", '{"ids": [99]}'),
                   ("answer", '{"actions": ["STOP"]}'), ("answer", '{"actions": ["FLY"]}')]
    reasoner = OpenAIReasoner(config(chat))
    assert reasoner.choose_waypoint("bed", REGIONS) == (0, "fallback: first candidate")
    assert reasoner.choose_waypoint("bed", REGIONS)[0] == 0
    assert reasoner.choose_keypoints("bed", KEYPOINTS, "find_stairs")[0] == [3, 5]
    assert reasoner.fine_grained_actions(SITUATION) == [Action.MOVE_FORWARD]
    assert reasoner.fine_grained_actions(SITUATION) == [Action.MOVE_FORWARD]
    totals = reasoner.stats.totals()
    assert totals["calls"] == 5 and totals["fallbacks"] == 5 and totals["retries"] == 0
    assert totals["prompt_tokens"] == 500  # garbage answers still cost tokens
    assert any("out of range" in e for e in reasoner.stats.recent_errors)


def test_a_server_error_is_retried_with_backoff(chat: ChatServer) -> None:
    chat.script = [("status", 500), ("status", 503), ("answer", '{"index": 1}')]
    reasoner = OpenAIReasoner(config(chat, max_retries=3, retry_backoff_s=0.05))
    t0 = time.perf_counter()
    assert reasoner.choose_waypoint("bed", REGIONS)[0] == 1
    assert time.perf_counter() - t0 >= 0.05 + 0.1  # waits 0.05 s, then 0.1 s
    assert len(chat.requests) == 3
    totals = reasoner.stats.totals()
    assert totals["fallbacks"] == 0 and totals["retries"] == 2 and totals["prompt_tokens"] == 100


@pytest.mark.parametrize("status", [500, 429])
def test_a_server_that_keeps_failing_falls_back(chat: ChatServer, status: int) -> None:
    chat.default = lambda body: ("status", status)
    reasoner = OpenAIReasoner(config(chat, max_retries=2))
    assert reasoner.choose_waypoint("bed", REGIONS)[0] == 0
    assert len(chat.requests) == 3
    assert reasoner.stats.totals()["fallbacks"] == 1 and reasoner.stats.totals()["retries"] == 2
    assert f"HTTP {status}" in reasoner.stats.recent_errors[-1]
    assert "ReasonerBackendError" in reasoner.stats.recent_errors[-1]


def test_a_client_error_is_not_retried(chat: ChatServer) -> None:
    chat.default = lambda body: ("status", 404)
    reasoner = OpenAIReasoner(config(chat, max_retries=3))
    assert reasoner.fine_grained_actions(SITUATION) == [Action.MOVE_FORWARD]
    assert len(chat.requests) == 1 and reasoner.stats.totals()["fallbacks"] == 1


def test_a_hanging_server_times_out_and_falls_back(chat: ChatServer) -> None:
    chat.default = lambda body: ("hang", 10.0)
    reasoner = OpenAIReasoner(config(chat, timeout_s=0.3, max_retries=1))
    t0 = time.perf_counter()
    assert reasoner.choose_keypoints("bed", KEYPOINTS, "verify_target") == ([], "fallback: nothing to verify")
    assert time.perf_counter() - t0 < 3.0
    assert len(chat.requests) == 2 and reasoner.stats.totals()["fallbacks"] == 1
    assert "Timeout" in reasoner.stats.recent_errors[-1]


def test_no_server_at_all_falls_back(chat: ChatServer) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    reasoner = OpenAIReasoner(config(chat, base_url=f"http://127.0.0.1:{port}/v1", max_retries=1))
    assert reasoner.choose_waypoint("bed", REGIONS)[0] == 0
    assert "APIConnectionError" in reasoner.stats.recent_errors[-1]


def test_a_server_without_json_mode_gets_plain_requests(chat: ChatServer, caplog: pytest.LogCaptureFixture) -> None:
    chat.default = lambda body: ("no_json_mode", '{"index": 1}')
    reasoner = OpenAIReasoner(config(chat))
    with caplog.at_level(logging.WARNING):
        assert reasoner.choose_waypoint("bed", REGIONS)[0] == 1
        assert reasoner.choose_waypoint("bed", REGIONS)[0] == 1
    assert ["response_format" in r["body"] for r in chat.requests] == [True, False, False]
    assert reasoner.stats.totals()["fallbacks"] == 0
    assert sum("response_format" in r.getMessage() for r in caplog.records) == 1


def _decode(url: str) -> np.ndarray:
    head, data = url.split(",", 1)
    assert head == "data:image/png;base64"
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)
    return bgr[..., ::-1]


def test_images_arrive_as_data_urls(chat: ChatServer) -> None:
    rng = np.random.default_rng(0)
    crops = [rng.integers(0, 256, (6, 4, 3), dtype=np.uint8) for _ in range(2)]
    thumb = rng.integers(0, 256, (3, 5, 3), dtype=np.uint8)
    view = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    reasoner = OpenAIReasoner(config(chat))
    reasoner.choose_waypoint("bed", [RegionDescription("kitchen", rgb=crops[0]), RegionDescription("hall", rgb=crops[1])])
    reasoner.choose_keypoints("bed", [KeypointSummary(3, "bedroom", (), 0, rgb=thumb), KEYPOINTS[1]], "verify_target")
    reasoner.fine_grained_actions(Situation(("forward",), rgb=view))
    waypoint, keypoint, actions = (r["body"]["messages"][1]["content"] for r in chat.requests)
    assert waypoint[0]["type"] == "text" and "Which region" in waypoint[0]["text"]
    assert [p["text"] for p in waypoint if p["type"] == "text"][1:] == ["Image of region 0:", "Image of region 1:"]
    urls = [p["image_url"]["url"] for p in waypoint if p["type"] == "image_url"]
    assert all(np.array_equal(_decode(u), c) for u, c in zip(urls, crops, strict=True))
    assert [p.get("text") for p in keypoint][1] == "Image of keypoint 3:" and len(keypoint) == 3  # 5 has none
    assert np.array_equal(_decode(keypoint[2]["image_url"]["url"]), thumb)
    assert np.array_equal(_decode(actions[2]["image_url"]["url"]), view)
    without = OpenAIReasoner(config(chat, images=False))
    without.fine_grained_actions(Situation(("forward",), rgb=view))
    assert isinstance(chat.requests[-1]["body"]["messages"][1]["content"], str)


def test_the_rule_backend_ignores_images() -> None:
    view = np.full((8, 8, 3), 200, np.uint8)
    plain, pictured = CommonsenseReasoner(), CommonsenseReasoner()
    assert plain.choose_waypoint("bed", REGIONS) == pictured.choose_waypoint(
        "bed", [RegionDescription(r.room_type, r.objects, r.direction, rgb=view) for r in REGIONS])
    assert plain.fine_grained_actions(SITUATION) == pictured.fine_grained_actions(
        Situation(SITUATION.free_directions, SITUATION.goal_bearing_rad, SITUATION.goal_distance_m, rgb=view))
    assert isinstance(make_reasoner(ReasonerBackendConfig()), CommonsenseReasoner)
    assert isinstance(make_reasoner(None), CommonsenseReasoner)


def test_the_cache_answers_a_repeated_question_without_the_server(chat: ChatServer, tmp_path: Path) -> None:
    chat.script = [("answer", '{"index": 1, "rationale": "cached"}')]
    view = np.zeros((4, 4, 3), np.uint8)
    regions = [RegionDescription("kitchen", rgb=view), REGIONS[1]]
    first = OpenAIReasoner(config(chat, cache_dir=tmp_path / "cache"))
    assert first.choose_waypoint("bed", regions) == (1, "cached")
    assert len(chat.requests) == 1 and first.stats.totals()["cache_hits"] == 0
    entries = list((tmp_path / "cache").rglob("*.json"))
    assert len(entries) == 1 and "sha256:" in entries[0].read_text() and "base64" not in entries[0].read_text()
    again = OpenAIReasoner(config(chat, cache_dir=tmp_path / "cache"))  # a re-run: a fresh reasoner
    assert again.choose_waypoint("bed", regions) == (1, "cached")
    assert len(chat.requests) == 1
    assert again.stats.totals() | {} == {"calls": 1, "fallbacks": 0, "prompt_tokens": 0, "completion_tokens": 0,
                                         "cache_hits": 1, "retries": 0}
    other_image = [RegionDescription("kitchen", rgb=view + 1), REGIONS[1]]
    again.choose_waypoint("bed", other_image)
    other_model = OpenAIReasoner(config(chat, cache_dir=tmp_path / "cache", model="another"))
    other_model.choose_waypoint("bed", regions)
    assert len(chat.requests) == 3  # a different image or model is a different question


def test_the_key_is_in_no_log_record_or_error(chat: ChatServer, caplog: pytest.LogCaptureFixture) -> None:
    chat.script = [("status", 500), ("answer", "garbage"), ("status", 401)]
    reasoner = OpenAIReasoner(config(chat, max_retries=1))
    with caplog.at_level(logging.DEBUG):
        for _ in range(3):
            reasoner.choose_waypoint("bed", REGIONS)
    assert caplog.records and SECRET not in caplog.text
    assert SECRET not in json.dumps(reasoner.stats.as_dict())
    assert all(r["headers"]["authorization"] == f"Bearer {SECRET}" for r in chat.requests)


def test_an_unset_key_variable_sends_no_key(chat: ChatServer, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(KEY_ENV)
    OpenAIReasoner(config(chat)).choose_waypoint("bed", REGIONS)
    assert SECRET not in chat.requests[-1]["headers"]["authorization"]


def test_the_reasoner_section_validates(tmp_path: Path) -> None:
    run = RunConfig(agent="aerr", reasoner={"backend": "openai", "base_url": "http://localhost:8000/v1"})
    assert run.reasoner.backend == "openai" and run.reasoner.api_key_env == "OPENAI_API_KEY"
    assert RunConfig().reasoner.backend == "rule"
    for bad in ("reasoner:\n  backend: gpt\n", "reasoner:\n  api_key: sk-123\n", "reasoner:\n  timeout_s: 0\n"):
        path = tmp_path / "bad.yaml"
        path.write_text(bad)
        with pytest.raises(ConfigError, match="reasoner"):
            load_config(RunConfig, path)
    path.write_text(f"reasoner:\n  backend: openai\n  cache_dir: {tmp_path / 'c'}\n")
    assert load_config(RunConfig, path).reasoner.cache_dir == tmp_path / "c"


def test_the_row_keeps_its_reasoner_counts_through_json() -> None:
    row = EpisodeResult.error_row("e", "s.ply", "bed", "scene_missing", 3.0, 0.1)
    assert row.reasoner is None and EpisodeResult.from_dict(row.to_dict()).reasoner is None
    counted = EpisodeResult(**(row.to_dict() | {"reasoner": {"calls": 2, "fallbacks": 1}}))
    back = EpisodeResult.from_dict(json.loads(json.dumps(counted.to_dict())))
    assert back.reasoner == {"calls": 2, "fallbacks": 1} and back.to_dict().keys() == counted.to_dict().keys()
    assert isinstance(hash(back), int)  # the dict is left out of the hash


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Any]]:
    d = tmp_path_factory.mktemp("scenes")
    scene = generate_house(3, HouseConfig(n_floors=(1, 1)))
    path = save_scene(scene, d)
    sim = EmbeddedSim(scene, SimConfig(width_px=80, height_px=60))
    return d, generate_episodes(sim, EpisodeGenConfig(episodes_per_scene=1), 0, path.name)


def _no_secret_in(folder: Path) -> None:
    for path in folder.rglob("*"):
        if path.is_file():
            assert SECRET.encode() not in path.read_bytes(), path


def test_an_aerr_batch_run_on_the_server(chat: ChatServer, world: tuple[Path, list[Any]], tmp_path: Path) -> None:
    scenes_dir, episodes = world
    chat.script = [("answer", "no idea")]  # the first question gets garbage, the rest valid answers
    run = RunConfig(agent="aerr", sim=SimConfig(width_px=80, height_px=60, max_steps=60),
                    reasoner=config(chat, cache_dir=tmp_path / "cache").model_dump())
    summary = run_batch(episodes, scenes_dir, tmp_path / "a", run, show_progress=False)
    assert summary["episodes"] == 1 and not summary.get("errors")
    (row,) = read_results(tmp_path / "a" / RESULTS_FILE)
    assert row.error is None and row.reasoner is not None
    assert row.reasoner["calls"] == len(chat.requests) >= 1
    assert row.reasoner["fallbacks"] == 1 and row.reasoner["prompt_tokens"] == 100 * len(chat.requests)
    user = chat.requests[0]["body"]["messages"][1]["content"]  # the call site sent its images
    assert any(part["type"] == "image_url" for part in user)
    assert "backend: openai" in (tmp_path / "a" / "config.yaml").read_text()
    _no_secret_in(tmp_path / "a")
    asked = len(chat.requests)
    run_batch(episodes, scenes_dir, tmp_path / "b", run, show_progress=False)  # a re-run: identical and free
    (again,) = read_results(tmp_path / "b" / RESULTS_FILE)
    assert len(chat.requests) == asked and again.reasoner is not None
    assert again.reasoner["cache_hits"] == row.reasoner["calls"] and again.reasoner["prompt_tokens"] == 0
    assert again.steps == row.steps and again.path_length_m == row.path_length_m and again.success == row.success


def test_the_cli_runs_aerr_on_the_server(chat: ChatServer, world: tuple[Path, list[Any]], tmp_path: Path) -> None:
    scenes_dir, episodes = world
    split = tmp_path / "split" / "val.json.gz"
    categories = {c: i for i, c in enumerate(sorted({e.object_category for e in episodes}))}
    save_episode_set(EpisodeSet(episodes, categories, categories), split)
    yaml_path = tmp_path / "run.yaml"
    yaml_path.write_text("sim: {width_px: 80, height_px: 60, max_steps: 30}\n"
                         f"reasoner: {{backend: openai, base_url: '{chat.url}', model: m, api_key_env: {KEY_ENV}, "
                         "timeout_s: 0.5, max_retries: 0}\n")
    out = tmp_path / "run"
    args = ["run", "--agent", "aerr", "--episodes", str(split), "--scenes", str(scenes_dir), "--out", str(out),
            "--config", str(yaml_path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    (row,) = read_results(out / RESULTS_FILE)
    assert row.reasoner is not None and row.reasoner["calls"] == len(chat.requests)
    _no_secret_in(out)
    yaml_path.write_text("reasoner: {backend: openai, retries: 3}\n")
    bad = CliRunner().invoke(app, [*args[:-1], str(yaml_path)])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    lines = [line for line in bad.output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "reasoner" in lines[0], bad.output
