"""Embedded perception and reasoning backends (agent/perception.py, agent/embedded_perception.py,
agent/doorframes.py, agent/reasoner.py, agent/commonsense_reasoner.py, agent/priors.py)."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from aerrnav.agent.commonsense_reasoner import CommonsenseReasoner
from aerrnav.agent.detector_noise import DetectorNoise
from aerrnav.agent.doorframes import split_by_doorframes
from aerrnav.agent.embedded_perception import (
    SemanticDetector,
    SemanticRoomClassifier,
    SemanticScorer,
    SemanticTagger,
)
from aerrnav.agent.perception import Detection, PerceptionError, ReasonerBackendError
from aerrnav.agent.priors import DEFAULT_PRIORS, MODEL_OBJECTS, related_objects, text_similarity
from aerrnav.agent.reasoner import (
    GuardedReasoner,
    KeypointSummary,
    Question,
    RegionDescription,
    Situation,
    keypoint_summaries,
    parse_actions_answer,
    parse_keypoint_answer,
    parse_waypoint_answer,
)
from aerrnav.datasets.env import Action, Observation, Pose
from aerrnav.datasets.furniture import BUILDERS
from aerrnav.datasets.furniture_placement import ROOM_PRIORS
from aerrnav.planning.keypoints import KeypointGraph

H, W = 60, 80
K = np.array([[40.0, 0, (W - 1) / 2], [0, 40.0, (H - 1) / 2], [0, 0, 1]])
CATEGORIES = {1: "wall", 2: "floor", 3: "toilet", 4: "sink", 5: "towel", 6: "bed", 7: "picture", 8: "chair",
              9: "door_frame", 10: "door_frame", 11: "sofa", 12: "stairs"}  # fmt: skip


def observation(semantic: np.ndarray, step: int = 0) -> Observation:
    h, w = semantic.shape
    return Observation(
        rgb=np.zeros((h, w, 3), np.uint8),
        depth_m=np.ones((h, w), np.float32),
        K=K.copy(),
        T_world_cam=np.eye(4),
        pose=Pose((0.0, 0.0, 0.0), 0.0),
        step=step,
        semantic_ids=semantic.astype(np.int32),
    )


def frame(*blobs: tuple[int, int, int, int, int]) -> np.ndarray:
    """Wall everywhere, then (id, row0, row1, col0, col1) rectangles."""
    semantic = np.ones((H, W), np.int32)
    semantic[45:] = 2
    for instance_id, r0, r1, c0, c1 in blobs:
        semantic[r0:r1, c0:c1] = instance_id
    return semantic


BATHROOM = frame((3, 30, 45, 10, 22), (4, 25, 40, 40, 52), (5, 10, 30, 60, 66))
BEDROOM = frame((6, 30, 48, 10, 50), (7, 8, 20, 55, 70))
BATHROOM_WITHOUT_TOILET = frame((4, 25, 40, 40, 52), (5, 10, 30, 60, 66))


# ---------------------------------------------------------------- detector
def test_perfect_detector_reports_every_queried_instance() -> None:
    detector = SemanticDetector(CATEGORIES, DetectorNoise.perfect())
    semantic = frame((3, 30, 45, 10, 22), (8, 10, 20, 40, 60), (8, 0, 3, 0, 3))  # tiny chair: 9 px
    found = detector.detect(observation(semantic), ["toilet", "Chair", "bed"])
    assert {(d.category, d.instance_id) for d in found} == {("toilet", 3), ("chair", 8)}
    toilet = next(d for d in found if d.category == "toilet")
    assert toilet.bbox_xyxy == (10, 30, 22, 45) and toilet.pixel_count == 180
    assert toilet.mask is not None and int(toilet.mask.sum()) == 180
    chair = next(d for d in found if d.category == "chair")
    assert chair.pixel_count == 200 + 9  # one instance: both blobs, above min_pixels together
    small = SemanticDetector(CATEGORIES, DetectorNoise.perfect().model_copy(update={"min_pixels": 190}))
    assert [d.category for d in small.detect(observation(semantic), ["toilet", "chair"])] == ["chair"]


def test_detector_needs_a_semantic_image() -> None:
    obs = observation(BATHROOM)
    obs.semantic_ids = None
    with pytest.raises(PerceptionError):
        SemanticDetector(CATEGORIES).detect(obs, ["toilet"])


def test_confusion_rows_are_validated() -> None:
    with pytest.raises(ValueError):
        DetectorNoise(confusion={"chair": {"sofa": 0.7, "seating": 0.5}})


def test_noise_rates_match_the_config() -> None:
    noise = DetectorNoise(
        miss_probability=0.2, false_positive_rate=0.1, confusion={"chair": {"sofa": 0.25}}, min_pixels=20
    )
    detector = SemanticDetector(CATEGORIES, noise, seed=7)
    semantic = frame((3, 30, 45, 10, 22), (8, 10, 20, 40, 60))
    n = 1000
    toilet_seen = chair_as_chair = chair_as_sofa = 0
    false_positives = {"toilet": 0, "bed": 0}
    for step in range(n):
        detections = detector.detect(observation(semantic, step), ["toilet", "chair", "sofa", "bed"])
        toilet_seen += any(d.instance_id == 3 for d in detections)
        chair_as_chair += any(d.instance_id == 8 and d.category == "chair" for d in detections)
        chair_as_sofa += any(d.instance_id == 8 and d.category == "sofa" for d in detections)
        for category in false_positives:
            false_positives[category] += any(
                d.instance_id is None and d.category == category for d in detections
            )
        assert all(d.score >= 0.3 and d.pixel_count >= 20 for d in detections)

    def close(measured: float, expected: float) -> bool:  # 4 standard errors of a binomial rate
        return abs(measured - expected) <= 4 * math.sqrt(expected * (1 - expected) / n)

    assert close(1 - toilet_seen / n, 0.2)
    chair_detected = chair_as_chair + chair_as_sofa
    assert close(chair_detected / n, 0.8)
    assert abs(chair_as_sofa / chair_detected - 0.25) <= 4 * math.sqrt(0.25 * 0.75 / chair_detected)
    for count in false_positives.values():
        assert close(count / n, 0.1)


def test_same_seed_same_detections() -> None:
    noise = DetectorNoise(miss_probability=0.3, false_positive_rate=0.3, confusion={"chair": {"sofa": 0.3}})

    def run(seed: int, order: list[str]) -> list[tuple[object, ...]]:
        detector = SemanticDetector(CATEGORIES, noise, seed=seed)
        out: list[tuple[object, ...]] = []
        for step in range(40):
            detections = detector.detect(
                observation(frame((3, 30, 45, 10, 22), (8, 10, 20, 40, 60)), step), order
            )
            out.extend(
                sorted((step, d.category, d.instance_id or 0, d.score, d.bbox_xyxy) for d in detections)
            )
        return out

    first = run(3, ["toilet", "chair", "sofa"])
    assert first == run(3, ["toilet", "chair", "sofa"])
    assert first == run(3, ["sofa", "toilet", "chair"])  # draws are keyed, not sequential
    assert first != run(4, ["toilet", "chair", "sofa"])
    detector = SemanticDetector(CATEGORIES, noise, seed=3)

    def scores(episode: int) -> list[float]:
        detector.reset(episode)
        out = []
        for step in range(20):
            detections = detector.detect(observation(frame((3, 30, 45, 10, 22)), step), ["toilet"])
            assert all(isinstance(d, Detection) for d in detections)
            out.append(sum(d.score for d in detections))
        return out

    assert scores(0) == scores(0) != scores(1)  # episodes draw differently, each repeatably


# ---------------------------------------------------------------- scorer, classifier, tagger
def test_scorer_ranks_a_bathroom_above_a_bedroom_for_toilet() -> None:
    scorer = SemanticScorer(CATEGORIES)
    bath = scorer.score(observation(BATHROOM), "toilet")
    bath_context = scorer.score(observation(BATHROOM_WITHOUT_TOILET), "Seems like there is a toilet ahead.")
    bed = scorer.score(observation(BEDROOM), "toilet")
    assert bath == pytest.approx(1.0)
    assert 0.3 < bath_context < 1.0  # a sink and a towel suggest a toilet
    assert bed == 0.0
    assert scorer.score(observation(BEDROOM), "bed") == pytest.approx(1.0)
    assert scorer.score(observation(BATHROOM), "quantum flux") == 0.0
    assert scorer.score(observation(BATHROOM_WITHOUT_TOILET), "bathroom") > scorer.score(
        observation(BEDROOM), "bathroom"
    )


def test_scorer_weights_by_pixel_share() -> None:
    scorer = SemanticScorer(CATEGORIES)
    big = scorer.score(observation(frame((3, 20, 50, 10, 40))), "toilet")
    tiny = scorer.score(observation(frame((3, 20, 23, 10, 13))), "toilet")  # 9 px of 4800
    assert big == pytest.approx(1.0) and 0 < tiny < 0.2


def test_room_classifier_from_objects_only() -> None:
    classifier = SemanticRoomClassifier(CATEGORIES)
    assert classifier.classify(observation(BATHROOM))[0] == "bathroom"
    room, score = classifier.classify(observation(BEDROOM))
    assert room == "bedroom" and 0.5 < score <= 1.0
    assert classifier.classify(observation(frame())) == ("unknown", 0.0)
    left = np.zeros((H, W), bool)
    left[:, :30] = True  # only the toilet is in the left third
    assert classifier.classify(observation(BATHROOM), left)[0] == "bathroom"
    assert (
        classifier.classify(observation(frame((6, 30, 48, 0, 30), (4, 25, 40, 40, 52))), left)[0] == "bedroom"
    )


def test_tagger_sorts_by_pixels_and_skips_walls() -> None:
    tagger = SemanticTagger(CATEGORIES)
    assert tagger.tags(observation(BATHROOM)) == ["sink", "toilet", "towel"]
    semantic = frame((9, 0, 4, 10, 30), (12, 35, 45, 50, 80))
    assert tagger.tags(observation(semantic)) == ["stairs", "door_frame"]


# ---------------------------------------------------------------- doorframe split
def test_split_by_doorframes_cuts_at_the_lintels() -> None:
    semantic = frame((9, 0, 5, 10, 21), (10, 0, 4, 40, 53), (3, 30, 45, 44, 50))
    regions = split_by_doorframes(observation(semantic), CATEGORIES)
    assert [(r.col_start, r.col_end, r.kind, r.door_instance_id) for r in regions] == [
        (0, 10, "side", None), (10, 21, "door", 9), (21, 40, "side", None), (40, 53, "door", 10),
        (53, 80, "side", None),
    ]  # fmt: skip
    assert regions[0].bearing_rad > 0 > regions[-1].bearing_rad  # left of the image is left of the heading
    hfov = 2 * math.atan((W / 2) / K[0, 0])
    assert sum(r.span_rad for r in regions) == pytest.approx(hfov, abs=1e-6)
    mask = regions[3].mask((H, W))
    assert mask[:, 40:53].all() and mask.sum() == 13 * H
    assert SemanticTagger(CATEGORIES).tags(observation(semantic), mask) == ["toilet", "door_frame"]


def test_split_without_doors_and_with_slivers() -> None:
    assert [
        (r.col_start, r.col_end, r.kind) for r in split_by_doorframes(observation(BEDROOM), CATEGORIES)
    ] == [(0, W, "view")]
    # overlapping frames merge; a 2-column side sliver at the right edge joins the door band
    semantic = frame((9, 0, 5, 30, 60), (10, 2, 6, 50, 78))
    regions = split_by_doorframes(observation(semantic), CATEGORIES)
    assert [(r.col_start, r.col_end, r.kind) for r in regions] == [(0, 30, "side"), (30, 80, "door")]
    assert regions[1].door_instance_id == 9  # the frame with more pixels names the band
    # a frame narrower than min_region_frac (4 columns here) only cuts the image
    regions = split_by_doorframes(observation(frame((9, 0, 3, 30, 32))), CATEGORIES)
    assert [(r.col_start, r.col_end, r.kind) for r in regions] == [(0, 31, "side"), (31, 80, "side")]
    # a frame below min_door_pixels is ignored
    assert len(split_by_doorframes(observation(frame((9, 0, 1, 10, 12))), CATEGORIES)) == 1


# ---------------------------------------------------------------- priors
def test_priors_follow_the_world_table() -> None:
    for entries in ROOM_PRIORS.values():
        for model, _, _ in entries:
            assert model in MODEL_OBJECTS or model in BUILDERS
    assert DEFAULT_PRIORS.p_object_given_room("toilet", "bathroom") == 1.0
    assert DEFAULT_PRIORS.p_object_given_room("table", "dining_room") == 1.0  # from the dining set
    assert DEFAULT_PRIORS.p_object_given_object("toilet", "sink") > DEFAULT_PRIORS.p_object_given_object(
        "toilet", "bed"
    )
    assert related_objects("toilet")[0] == "bathtub"
    assert DEFAULT_PRIORS.resolve("a potted plant") == "plant"
    assert DEFAULT_PRIORS.resolve("couch") == "sofa"
    assert DEFAULT_PRIORS.resolve("tv_monitor") == "tv_monitor"
    assert DEFAULT_PRIORS.resolve("zzz") is None
    assert text_similarity("toilets", "toilet") > 0.6 and text_similarity("", "bed") == 0.0


# ---------------------------------------------------------------- reasoner
def test_reasoner_picks_the_bathroom_like_region_for_toilet() -> None:
    reasoner = CommonsenseReasoner()
    candidates = [
        RegionDescription("bedroom", ("bed", "picture"), "left door"),
        RegionDescription("unknown", ("sink", "towel"), "right door"),
        RegionDescription("kitchen", ("counter", "stool"), "ahead"),
    ]
    index, rationale = reasoner.choose_waypoint("toilet", candidates)
    assert index == 1 and "sink" in rationale
    # the paper's Fig. 2 (b): a bed is unlikely in a bathroom, so the hallway is chosen
    hall = [
        RegionDescription("bathroom", ("sink",)),
        RegionDescription("hallway", ("picture",)),
        RegionDescription("dining_room", ("table", "chair")),
    ]
    assert reasoner.choose_waypoint("bed", hall)[0] == 1
    assert reasoner.stats.total_fallbacks == 0 and reasoner.stats.calls["waypoint"] == 2
    assert reasoner.last_exchange is not None and "JSON" in reasoner.last_exchange.prompt


def keypoints() -> list[KeypointSummary]:
    return [
        KeypointSummary(0, "bedroom", ("bed", "plant"), 0),
        KeypointSummary(1, "hallway", ("picture",), 0),
        KeypointSummary(2, "unknown", ("railing", "stairs"), 0),
        KeypointSummary(3, "bathroom", ("sink", "towel"), 0),
    ]


def test_reasoner_keypoints_for_stairs_and_verification() -> None:
    reasoner = CommonsenseReasoner()
    ids, _ = reasoner.choose_keypoints("toilet", keypoints(), "find_stairs")
    assert ids[0] == 2 and ids[1] == 1 and sorted(ids) == [0, 1, 2, 3]
    ids, _ = reasoner.choose_keypoints("toilet", keypoints(), "verify_target")
    assert ids == [3]
    ids, _ = reasoner.choose_keypoints("tv_monitor", keypoints()[1:3], "verify_target")
    assert ids == []
    assert reasoner.stats.total_fallbacks == 0
    summary = KeypointSummary(9, "unknown", (), 1, "a staircase going up")
    assert reasoner.choose_keypoints("bed", [keypoints()[0], summary], "find_stairs")[0] == [9, 0]


def test_keypoint_summaries_from_the_graph() -> None:
    graph = KeypointGraph()
    graph.add_room(4, 0, "bathroom", 0.8)
    graph.add_entrance(0, (0.0, 0.0), 0.0, step=0, room_id=4, objects=("sink",))
    graph.add_open_view(1, (5.0, 5.0), 0.0, 12.0, step=9, objects=("stairs",))
    summaries = keypoint_summaries(graph)
    assert [(s.id, s.room_type, s.objects, s.floor) for s in summaries] == [
        (0, "bathroom", ("sink",), 0),
        (1, "unknown", ("stairs",), 1),
    ]
    assert [s.id for s in keypoint_summaries(graph, 1)] == [1]


@pytest.mark.parametrize(
    ("situation", "expected"),
    [
        (
            Situation(("forward", "left"), math.radians(60), 0.5),
            [Action.TURN_LEFT, Action.TURN_LEFT, Action.MOVE_FORWARD, Action.MOVE_FORWARD],
        ),
        (Situation(("forward",), math.radians(-10), 1.0), [Action.MOVE_FORWARD] * 4),
        (Situation(("right",), 0.0, 0.3), [Action.TURN_RIGHT] * 3 + [Action.MOVE_FORWARD]),
        (Situation((), None, None, max_actions=3), [Action.TURN_LEFT] * 3),
    ],
)
def test_fine_grained_actions(situation: Situation, expected: list[Action]) -> None:
    reasoner = CommonsenseReasoner()
    assert reasoner.fine_grained_actions(situation) == expected
    assert reasoner.stats.total_fallbacks == 0


class Garbage:
    """A backend that answers with a fixed string, or fails."""

    def __init__(self, text: str | None) -> None:
        self.text = text

    def answer(self, question: Question, prompt: str) -> str:
        del question, prompt
        if self.text is None:
            raise ReasonerBackendError("server down")
        return self.text


@pytest.mark.parametrize(
    "text",
    [
        None,
        "",
        "I think the left one",
        "{not json}",
        '{"index": 7}',
        '{"index": true}',
        '{"ids": [99]}',
        '{"actions": ["STOP"]}',
        '{"actions": ["FLY"]}',
        "[1, 2]",
    ],
)
def test_garbage_answers_fall_back_and_are_counted(text: str | None) -> None:
    reasoner = GuardedReasoner(Garbage(text))
    candidates = [RegionDescription("bedroom"), RegionDescription("bathroom")]
    assert reasoner.choose_waypoint("toilet", candidates) == (0, "fallback: first candidate")
    assert reasoner.choose_keypoints("toilet", keypoints(), "verify_target")[0] == []
    assert reasoner.choose_keypoints("toilet", keypoints(), "find_stairs")[0] == [0, 1, 2, 3]
    assert reasoner.fine_grained_actions(Situation(("left",), -0.5)) == [Action.TURN_RIGHT]
    assert reasoner.fine_grained_actions(Situation(("forward",))) == [Action.MOVE_FORWARD]
    stats = reasoner.stats
    assert stats.total_calls == 5 and stats.total_fallbacks == 5
    assert stats.fallbacks == {"waypoint": 1, "verify_target": 1, "find_stairs": 1, "actions": 2}
    assert len(stats.recent_errors) == 5 and json.dumps(stats.as_dict())
    assert reasoner.last_exchange is not None and reasoner.last_exchange.fallback


def test_answer_parsers_accept_wrapped_json() -> None:
    assert parse_waypoint_answer('Sure! ```json\n{"index": 2, "rationale": "bath"}\n```', 3) == (2, "bath")
    assert parse_waypoint_answer(" 1 ", 3) == (1, "")
    assert parse_keypoint_answer('{"ids": [3, "1", 3]}', [1, 2, 3]) == ([3, 1], "")
    assert parse_actions_answer('{"actions": ["turn_left", 1]}', 4) == (
        [Action.TURN_LEFT, Action.MOVE_FORWARD],
        "",
    )
    with pytest.raises(ValueError):
        parse_actions_answer('{"actions": ["TURN_LEFT"] }', 0)


# ---------------------------------------------------------------- on the embedded simulator
@pytest.fixture(scope="module")
def house_views() -> tuple[dict[int, str], dict[str, list[Observation]]]:
    """Instance categories of a one-storey house, and a full turn of frames in its bathroom and a bedroom."""
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    scene = generate_house(3, HouseConfig(n_floors=(1, 1)))
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120))
    graph = sim.navgraph
    on_floor = np.flatnonzero(np.abs(graph.node_xyz[:, 2] - scene.floors[0].z_m) < 0.05)
    views: dict[str, list[Observation]] = {"bathroom": [], "bedroom": []}
    for room_type in ("bathroom", "bedroom"):
        room = next(r for r in scene.rooms if r.room_type == room_type and r.floor == 0)
        centre = np.mean(np.array(room.polygon_xy), axis=0)
        start = graph.node_xyz[
            on_floor[np.argmin(np.linalg.norm(graph.node_xyz[on_floor, :2] - centre, axis=1))]
        ]
        obs = sim.reset(Episode("t", scene.name, tuple(start), 0.0, "toilet", (), 0.0, 0.0))
        for _ in range(12):  # a full turn
            views[room_type].append(obs)
            obs = sim.step(Action.TURN_LEFT)
    return {i: info.category for i, info in scene.instances.items()}, views


def test_scorer_on_rendered_rooms(house_views: tuple[dict[int, str], dict[str, list[Observation]]]) -> None:
    categories, views = house_views
    scorer = SemanticScorer(categories)
    bath = np.mean([scorer.score(o, "toilet") for o in views["bathroom"]])
    bed = np.mean([scorer.score(o, "toilet") for o in views["bedroom"]])
    assert bath > bed + 0.2
    classifier = SemanticRoomClassifier(categories)
    votes = [classifier.classify(o)[0] for o in views["bathroom"]]
    assert votes.count("bathroom") >= 4
    for obs in views["bathroom"] + views["bedroom"]:
        regions = split_by_doorframes(obs, categories)
        assert regions[0].col_start == 0 and regions[-1].col_end == obs.rgb.shape[1]
        assert all(a.col_end == b.col_start for a, b in itertools.pairwise(regions))
